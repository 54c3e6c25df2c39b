"""Benchmark of the robot self-filter on rendered frames where the truth of every pixel is known.

    .venv/bin/python bench/bench_self_filter.py [--frames 20] [--seed 0]

Frames: random collision-free right-arm poses around NEUTRAL with the gripper in view of the
Kinect, holding a YCB stand-in (hammer, spoon, gelatin box, potted meat can in turn) between the
fingers, rendered at 512 x 424 with Kinect-like noise. Reported: robot pixels removed, object
pixels kept, other pixels wrongly removed, and the time of one filter pass (forward kinematics of
the primitives, building the ray casting scene, rendering, masking), as frames per second.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from tqdm import tqdm

import yumi_description as yd
from dmg_perception.camera import Camera
from dmg_perception.scene import NOTHING, OBJECT, ROBOT, render_frame
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import pose, ycb_shape

HELD = {  # object, per-finger opening, tcp_T_object
    "hammer": (0.0145, pose((0.05, 0, 0))),
    "spoon": (0.0065, pose((0.03, 0, 0), np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]))),
    "gelatin_box": (0.0150, pose((0, 0, 0.02), np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]))),
    "potted_meat_can": (0.0288, pose((0, 0, 0.03), np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]))),
}


def frames(n: int, seed: int):
    """n rendered frames: (q, shapes, camera_T_world, rendered frame, object name)."""
    model, cm, _ = yd.load_models()
    data = model.createData()
    camera = Camera.from_yaml(yd.config_path("kinect"))
    rng = np.random.default_rng(seed)
    names = list(HELD)
    out = []
    while len(out) < n:
        name = names[len(out) % len(names)]
        finger, tcp_T_obj = HELD[name]
        r = np.array(yd.NEUTRAL["right"]) + rng.normal(scale=0.6, size=7)
        q = np.clip(
            yd.configuration(model, right=r, left=yd.NEUTRAL["left"], finger=finger),
            model.lowerPositionLimit,
            model.upperPositionLimit,
        )
        world_T_tcp = yd.frame_pose(model, data, q, "gripper_r_tcp")
        if yd.in_self_collision(q) or not (0.2 < world_T_tcp[0, 3] < 0.6 and 0.9 < world_T_tcp[2, 3] < 1.3):
            continue
        camera_T_world = np.linalg.inv(yd.frame_pose(model, data, q, yd.CAMERA_FRAME))
        shapes = yd.link_shapes(model, cm, q, skip_links=yd.CAMERA_LINKS)
        frame = render_frame(
            camera, camera_T_world, shapes, [(ycb_shape(name).mesh(), world_T_tcp @ tcp_T_obj)], rng=rng
        )
        if (frame.labels == OBJECT).sum() < 300:
            continue
        out.append((model, cm, q, camera, camera_T_world, frame, name))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    fr = frames(a.frames, a.seed)
    sf = SelfFilter(fr[0][3])
    single = SelfFilter(
        fr[0][3], gripper_margin=0.05, gripper_padding=0.01
    )  # one 5 cm margin, as realtime_urdf_filter
    stats = {name: [] for name in HELD}
    kept_single = {name: [] for name in HELD}
    times = []
    for model, cm, q, _camera, camera_T_world, frame, name in tqdm(fr, desc="self-filter", unit="frame"):
        for _ in range(3):
            t0 = time.perf_counter()
            shapes = yd.link_shapes(model, cm, q, skip_links=yd.CAMERA_LINKS)
            res = sf.apply(frame.depth, shapes, camera_T_world)
            times.append(time.perf_counter() - t0)
        lab = frame.labels
        kept_single[name].append(
            1 - single.apply(frame.depth, shapes, camera_T_world).mask[lab == OBJECT].mean()
        )
        stats[name].append(
            (
                res.mask[lab == ROBOT].mean(),
                1 - res.mask[lab == OBJECT].mean(),
                res.mask[lab == NOTHING].mean(),
            )
        )
    print(f"{len(fr)} frames of {fr[0][3].width} x {fr[0][3].height}, seed {a.seed}\n")
    print(
        "| held object | frames | robot pixels removed | object pixels kept | min kept | kept, one 5 cm margin |"
    )
    print("|---|---|---|---|---|---|")
    for name, v in stats.items():
        if not v:
            continue  # fewer frames than held objects
        v = np.array(v)
        print(
            f"| {name} | {len(v)} | {100 * v[:, 0].mean():.2f} % | {100 * v[:, 1].mean():.2f} % | "
            f"{100 * v[:, 1].min():.2f} % | {100 * np.mean(kept_single[name]):.2f} % |"
        )
    t = np.array(times)
    print(f"\nfilter pass (FK + scene + render + mask): median {1000 * np.median(t):.1f} ms, "
          f"95th percentile {1000 * np.percentile(t, 95):.1f} ms -> {1 / np.median(t):.0f} frames/s")  # fmt: skip


if __name__ == "__main__":
    main()

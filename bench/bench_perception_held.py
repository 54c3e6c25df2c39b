"""The whole perception pipeline on rendered frames of the YuMi holding a held-out object.

    nice .venv/bin/python bench/bench_perception_held.py [--per-class 6] [--seed 1] [--classes hammer,spoon]

Each frame: the right arm in view (yumi_description.RIGHT_ARM_IN_VIEW), the fingers closed on a
random held-out family member (hammers by the handle, spoons by the handle, 0 to 8 cm from the
grasp centre along it), Kinect depth rendered with noise; then depth to points, the robot
self-filter, segmentation into the gripper frame (Pv) and completion (Po), as perception_node does.
Reported per class: points in Pv, Chamfer distance to the true surface (200 000 samples) of Pv
alone, of Po with the encoder alone and of Po with the full completion, and the time of the frame
steps (filter + segmentation) and of completion.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from tqdm import tqdm

import yumi_description as yd
from dmg_perception.camera import Camera
from dmg_perception.completion import ShapeCompleter
from dmg_perception.geometry import chamfer
from dmg_perception.pipeline import process_frame
from dmg_perception.scene import render_frame
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import pose, random_shape

# half the width of what the fingers close on, per family (the handle)
HELD_HALF_WIDTH = {
    "hammer": lambda p: p["handle_radius"],
    "spoon": lambda p: p["handle_width"] / 2,
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--per-class", type=int, default=6)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--classes", default="hammer,spoon")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--weights", help="shape prior weights (default: the shipped ones)")
    p.add_argument("--seed-radius", type=float, help="segmentation's seed radius, m (default: Segmenter's)")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    model, cm, _ = yd.load_models()
    data = model.createData()
    completer = ShapeCompleter(weights=a.weights)
    completer.warm_up()
    segmenter = Segmenter() if a.seed_radius is None else Segmenter(seed_radius=a.seed_radius)
    camera = Camera.from_yaml(yd.config_path("kinect"))
    self_filter = SelfFilter(camera, 0.05, 0.006, 0.01)
    rng = np.random.default_rng(a.seed)
    classes = a.classes.split(",")
    unknown = [c for c in classes if c not in HELD_HALF_WIDTH]
    if unknown:
        p.error(f"no grasp defined for {unknown}; known: {', '.join(HELD_HALF_WIDTH)}")
    rows = {c: [] for c in classes}
    for c, _ in tqdm([(c, i) for c in classes for i in range(a.per_class)], desc="frames", mininterval=2):
        shape = random_shape(c, rng)
        q = yd.configuration(
            model,
            right=yd.RIGHT_ARM_IN_VIEW,
            left=yd.NEUTRAL["left"],
            finger=HELD_HALF_WIDTH[c](shape.params),
        )
        world_T_camera = yd.frame_pose(model, data, q, yd.CAMERA_FRAME)
        world_T_tcp = yd.frame_pose(model, data, q, "gripper_r_tcp")
        shapes = yd.link_shapes(model, cm, q, skip_links=yd.CAMERA_LINKS)
        tcp_T_object = pose((rng.uniform(0.0, 0.08), 0.0, 0.0))
        frame = render_frame(
            camera,
            np.linalg.inv(world_T_camera),
            shapes,
            [(shape.mesh(), world_T_tcp @ tcp_T_object)],
            rng=rng,
        )
        t0 = time.perf_counter()
        r = process_frame(
            frame.depth, "32FC1", camera, world_T_camera, world_T_tcp, shapes, self_filter, segmenter
        )
        t_frame = time.perf_counter() - t0
        if r.Pv is None:
            print(f"{c}: no Pv ({r.message})")
            continue
        truth = shape.sample_surface(200000, rng)[0] @ tcp_T_object[:3, :3].T + tcp_T_object[:3, 3]
        encoder = completer.complete(r.Pv, c, iterations=0)
        full = completer.complete(r.Pv, c)
        rows[c].append(
            [
                len(r.Pv),
                chamfer(r.Pv, truth),
                chamfer(encoder.Po, truth),
                chamfer(full.Po, truth),
                t_frame,
                full.seconds,
            ]
        )
    print(
        f"rendered frames per class: {a.per_class}, seed {a.seed}, segmentation seed radius {segmenter.seed_radius} m\n"
    )
    print(
        "| class | frames | points in Pv | Pv alone | Po, encoder only | Po, full | filter + segmentation | completion |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for c in classes:
        if not rows[c]:
            continue
        m = np.mean(rows[c], axis=0)
        print(
            f"| {c} | {len(rows[c])} | {m[0]:.0f} | {1000 * m[1]:.2f} mm | {1000 * m[2]:.2f} mm | {1000 * m[3]:.2f} mm "
            f"| {1000 * m[4]:.0f} ms | {m[5]:.2f} s |"
        )


if __name__ == "__main__":
    main()

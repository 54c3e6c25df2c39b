"""Fused views against single frames on a bag of the robot holding the hammer still.

    nice .venv/bin/python bench/bench_fusion.py --bag out/bags/hammer_40 [--windows 5,10,30] [--every 3]

For each depth frame of the bag, Pv as perception_node segments it, fused with the frames before
it by fusion.ViewFusion for each window size. Reported per window: the distance of the points to
the true surface (median and 90th percentile, over the frames where the window is full), the
points per cloud, the fusion's time per frame; then every `--every` frames both the single view
and the view fused over the first window are completed (with the grasp's contacts, as the node
does), and the symmetric Chamfer distance between successive completions is reported (what
perception_node's stable_tol compares).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from dmg_perception.camera import Camera
from dmg_perception.cloud_msg import image_to_depth
from dmg_perception.completion import ShapeCompleter
from dmg_perception.fusion import ViewFusion
from dmg_perception.geometry import chamfer, nn_distances
from dmg_perception.pipeline import RobotView, process_frame
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import pose, ycb_shape

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bag_plans import frames  # noqa: E402  (the bag's frames, read once)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bag", default="out/bags/hammer_40")
    p.add_argument("--truth", default="hammer")
    p.add_argument("--grasp-x", type=float, default=-0.05, help="as given to dmg-record-sim")
    p.add_argument("--windows", default="5,10,30")
    p.add_argument("--every", type=int, default=3, help="complete every N frames (0: no completions)")
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    windows = [int(w) for w in a.windows.split(",")]
    T = pose((-a.grasp_x, 0.0, 0.0))
    S, _ = ycb_shape(a.truth).sample_surface(200000, rng=0)
    truth = S @ T[:3, :3].T + T[:3, 3]
    robot, segmenter, self_filter = RobotView(skip_links=("table",)), Segmenter(), None
    fusions = {w: ViewFusion(w) for w in windows}
    d = {w: [] for w in [1, *windows]}
    n = {w: [] for w in [1, *windows]}
    t = {w: [] for w in windows}
    completer = ShapeCompleter() if a.every else None
    if completer:
        completer.warm_up()
    change, last = {"single": [], f"fused {windows[0]}": []}, {}
    for i, (image, js, info) in enumerate(frames(Path(a.bag))):
        camera = Camera.from_k(info.width, info.height, list(info.k))
        if self_filter is None or self_filter.camera != camera:
            self_filter = SelfFilter(camera)
        raw, encoding = image_to_depth(image)
        q = robot.configuration(js.name, js.position)
        world_T_camera, world_T_gripper, shapes = robot.poses(q)
        r = process_frame(
            raw, encoding, camera, world_T_camera, world_T_gripper, shapes, self_filter, segmenter
        )
        if r.Pv is None:
            continue
        d[1].append(nn_distances(r.Pv, truth))
        n[1].append(len(r.Pv))
        for w, f in fusions.items():
            t0 = time.perf_counter()
            f.add(r.Pv, np.linalg.inv(world_T_gripper) @ world_T_camera, camera, q)
            F = f.fused()
            t[w].append(time.perf_counter() - t0)
            if f.full:
                d[w].append(nn_distances(F, truth))
                n[w].append(len(F))
        if completer and i % a.every == 0 and fusions[windows[0]].full:
            pads = robot.finger_pads(q)
            for key, P in (("single", r.Pv), (f"fused {windows[0]}", fusions[windows[0]].fused())):
                c = completer.complete(P, "hammer", pads=pads)
                if key in last:
                    change[key].append(chamfer(last[key], c.Po))
                last[key] = c.Po
    print(f"bag {a.bag}: distance of the points to the true {a.truth} (per frame, then over the frames)")
    print("| views | frames | points | median (mm) | 90th percentile (mm) | fusion time p50 / max (ms) |")
    print("|---|---|---|---|---|---|")
    for w in [1, *windows]:
        if not d[w]:
            continue
        med = 1000 * np.array([np.median(x) for x in d[w]])
        p90 = 1000 * np.array([np.percentile(x, 90) for x in d[w]])
        tt = f"{1000 * np.median(t[w]):.0f} / {1000 * max(t[w]):.0f}" if w in t else "-"
        print(
            f"| {w} | {len(d[w])} | {np.median(n[w]):.0f} | {med.min():.2f} to {med.max():.2f} | "
            f"{p90.min():.2f} to {p90.max():.2f} | {tt} |"
        )
    for key, v in change.items():
        if v:
            print(
                f"successive completions ({key}, every {a.every} frames): Chamfer {1000 * min(v):.2f} to "
                f"{1000 * max(v):.2f} mm, median {1000 * np.median(v):.2f} mm"
            )


if __name__ == "__main__":
    main()

"""The whole perception pipeline on rendered frames of the YuMi holding a held-out object.

    nice .venv/bin/python bench/bench_perception_held.py [--per-class 6] [--seed 1] [--classes hammer,spoon]

Each frame: dmg_executor's HeldObjectSim, the right arm in view, the fingers closed on a random
held-out family member held by its handle 0 to 8 cm from its origin, Kinect depth rendered with noise; then depth to points, the robot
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
from dmg_executor.sim import HeldObjectSim
from dmg_perception.camera import Camera
from dmg_perception.completion import ShapeCompleter
from dmg_perception.exceptions import WeightsError
from dmg_perception.geometry import chamfer
from dmg_perception.pipeline import process_frame
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import pose, random_shape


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
    try:
        completer = ShapeCompleter(weights=a.weights)
    except WeightsError as e:
        p.error(str(e))
    completer.warm_up()
    segmenter = Segmenter() if a.seed_radius is None else Segmenter(seed_radius=a.seed_radius)
    self_filter = SelfFilter(Camera.from_yaml(yd.config_path("kinect")))
    rng = np.random.default_rng(a.seed)
    classes = a.classes.split(",")
    rows = {c: [] for c in classes}
    for c, _ in tqdm([(c, i) for c in classes for i in range(a.per_class)], desc="frames", mininterval=2):
        shape = random_shape(c, rng)
        tcp_T_object = pose((rng.uniform(0.0, 0.08), 0.0, 0.0))
        try:  # the fingers close on the object's width along the grasp line
            sim = HeldObjectSim(shape, tcp_T_object)
        except ValueError as e:
            print(f"{c}: not held ({e})")
            continue
        depth = sim.depth(rng)
        shapes = yd.link_shapes(sim.model, sim.collision_model, sim.q, skip_links=yd.CAMERA_LINKS)
        t0 = time.perf_counter()
        r = process_frame(
            depth, "32FC1", sim.camera, sim.world_T_camera, sim.world_T_tcp, shapes, self_filter, segmenter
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

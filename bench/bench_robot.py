#!/usr/bin/env python3
"""Median time of one YuMi forward kinematics + self-collision check (coal via Pinocchio).

Run: nice .venv/bin/python bench/bench_robot.py [--n 2000] [--seed 0]
Samples configurations uniformly within the joint limits (about a third of them collide) and times,
per configuration: framesForwardKinematics plus a full collision check that stops at the first
colliding pair (CollisionChecker.in_collision, which also updates the geometry placements).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin
from tqdm import tqdm

import yumi_description as yd


def main() -> None:
    """Time FK + collision on random configurations; print medians."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000, help="configurations")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model, geom, _ = yd.load_models()
    checker = yd.CollisionChecker(model, geom)
    data = model.createData()
    rng = np.random.default_rng(args.seed)
    qs = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(args.n, model.nq))
    qs[0] = yd.neutral_configuration(model)
    fk, total, colliding = [], [], 0
    for q in tqdm(qs, desc="FK + collision"):
        t0 = time.perf_counter()
        pin.framesForwardKinematics(model, data, q)
        t1 = time.perf_counter()
        colliding += checker.in_collision(q)
        t2 = time.perf_counter()
        fk.append(t1 - t0)
        total.append(t2 - t0)
    free = [t for t, q in zip(total, qs, strict=True) if not checker.in_collision(q)]
    print(
        f"pairs checked: {len(checker.geom_model.collisionPairs)}, configurations: {args.n}, colliding: {colliding}"
    )
    print(f"median FK (framesForwardKinematics): {1e3 * np.median(fk):.4f} ms")
    print(f"median FK + collision check: {1e3 * np.median(total):.4f} ms")
    print(f"median FK + collision check, collision-free configurations only: {1e3 * np.median(free):.4f} ms")


if __name__ == "__main__":
    main()

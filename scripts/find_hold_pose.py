"""Search the holding pose for pushing: where the pusher (left arm) reaches around the held object best.

    nice .venv/bin/python scripts/find_hold_pose.py [--seed 0] [--robot yumi|baxter]

For holding-tcp poses on a grid in front of the YuMi (three approach directions, grasp line up or
level), the right arm's IK (from RIGHT_ARM_IN_VIEW, walking there) and, for pusher contacts spread
around a 10 cm object in front of the holding fingertips (push directions towards its centre, every
approach hint of the executor, both pusher faces), the left arm's IK from its previous solution;
a contact counts when some orientation is reached collision-free (robot and table). Prints the pose
with the most contacts reached (ties: the largest smallest margin of the holder's joints to their
limits), with its joint values (sim.HOLD_ARMS).

With --robot baxter (or another robot of dmg_executor's config/), the same search on that robot:
its holder and pusher, its pusher's finger depth, and the grid, the approach frames and the start
of its config's `search` (the result goes into the config's `hold`).
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

import yumi_description as yd
from dmg_executor.arms import DualArm
from dmg_executor.collision import SceneChecker
from dmg_executor.exceptions import ExecutorError
from dmg_executor.executor import DOWN
from dmg_executor.ik import DualArmIK
from dmg_executor.push import FINGER_DEPTH, PushSettings, pose, pusher_orientations

# The YuMi's search: the grid, the holding tcp's approach (z) and grasp line (y) directions, the start
YUMI_SEARCH = {
    "x": (0.32, 0.40, 0.48),
    "y": (-0.20, -0.12, -0.04),
    "z": (0.95, 1.05),
    "frames": {
        "z left, y up": ([0, 1, 0], [0, 0, 1]),
        "z forward, y up": ([1, 0, 0], [0, 0, 1]),
        "z forward, y left": ([1, 0, 0], [0, 1, 0]),
        "z left-forward, y up": ([0.7071, 0.7071, 0], [0, 0, 1]),
    },
    "start": {"right": yd.RIGHT_ARM_IN_VIEW, "left": yd.NEUTRAL["left"]},
    "pusher_start": [0.40, 0.15, 1.15],  # the pusher's tcp walks here first, pointing down
}


def walk(ik, arms, q, side, T1, n=25):
    T0 = arms.tcp_pose(q, side)
    sl = Slerp([0, 1], Rotation.from_matrix([T0[:3, :3], T1[:3, :3]]))
    for s in np.linspace(0, 1, n)[1:]:
        q = ik.solve(q, {side: pose(T0[:3, 3] + s * (T1[:3, 3] - T0[:3, 3]), sl(s).as_matrix())})
    return q


def score(ik, arms, cc, qh, T_hold, rng, pusher="left", finger_depth=FINGER_DEPTH) -> int:
    centre = T_hold[:3, 3] + 0.05 * T_hold[:3, 2]
    ok = 0
    for _k in range(16):
        v = rng.normal(size=3)
        v -= (v @ T_hold[:3, 1]) * T_hold[:3, 1]  # pushes in the holder's x-z plane
        d = -v / np.linalg.norm(v)
        c = centre - 0.04 * d
        for R, side in pusher_orientations(d, DOWN):
            target = pose(c - 0.03 * d - R @ np.array([0, side * finger_depth, -0.015]), R)
            try:
                q = ik.solve(qh, {pusher: target})
            except ExecutorError:
                continue
            if not cc.in_collision(q):
                ok += 1
                break
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--robot", default="yumi", help="yumi, or a robot of dmg_executor's config/ (baxter)")
    args = ap.parse_args()
    arms = DualArm.from_robot(args.robot)
    holder, pusher = arms.robot.holder, arms.robot.pusher
    search = YUMI_SEARCH if arms.robot.is_yumi else arms.robot.search
    finger_depth = PushSettings.for_robot(arms, holder, pusher).finger_depth
    ik = DualArmIK(arms)
    cc = SceneChecker(arms, holder=holder)  # its pairs and the table (on the YuMi: yd.CollisionChecker's)
    q_start = arms.configuration(right=search["start"]["right"], left=search["start"]["left"])
    q_start = walk(
        ik,
        arms,
        q_start,
        pusher,
        pose(np.array(search["pusher_start"], float), np.c_[[1, 0, 0], [0, -1, 0], [0, 0, -1]]),
    )
    best = None
    for (x, y, z), (name, (zz, yy)) in itertools.product(
        itertools.product(search["x"], search["y"], search["z"]), search["frames"].items()
    ):
        zz, yy = np.array(zz, float), np.array(yy, float)
        T = pose(np.array([x, y, z]), np.c_[np.cross(yy, zz), yy, zz])
        try:
            qh = walk(ik, arms, q_start, holder, T)
        except ExecutorError:
            continue
        if cc.in_collision(qh):
            continue
        margin = float(np.min(np.minimum(qh - arms.lower, arms.upper - qh)[arms.arm(holder).q_idx]))
        s = score(ik, arms, cc, qh, T, np.random.default_rng(args.seed), pusher, finger_depth)
        print(
            f"({x:.2f}, {y:.2f}, {z:.2f}) {name}: {s}/16 contacts, holder margin {margin:.2f} rad", flush=True
        )
        if best is None or (s, margin) > best[:2]:
            best = (s, margin, (x, y, z), name, qh)
    s, margin, p, name, qh = best
    print(f"best: {p} {name}: {s}/16, holder margin {margin:.2f} rad")
    print("right", np.round(arms.arm_q(qh, "right"), 4).tolist())
    print("left", np.round(arms.arm_q(qh, "left"), 4).tolist())


if __name__ == "__main__":
    main()

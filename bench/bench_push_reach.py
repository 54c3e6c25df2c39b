"""The planner's pusher-reach model against the executor's collision check: can the robot push what is planned?

    nice .venv/bin/python bench/bench_push_reach.py --n 15 --seeds 0,5 [--objects gelatin_box,potted_meat_can,hammer]
        [--start-only] [--json]

Each task of Table I's generator (exact YCB stand-ins, the holder at the pushing pose, as
bench_executor.py) is planned by the online DMG (full-shape parameters, shortest path); every plan is
then planned push by push by the executor (IK per waypoint, coal collision checks of the real gripper
meshes, 32 contacts and pusher orientations a push). The executor is the judge the planner's model
(GripperModel.pusher_can_push, a band beside the holding fingers) stands in for. A refusal counts as
"pusher against the holder" when its reason names a part of each gripper or the push point is out of
the holding gripper's reach ("select contact"), else as "other" (IK, the arms, the table).
--start-only makes both the planner and the executor test the push point at the push's start only
(the model before December 2026), to measure what the whole-push test changed. The last line is one
JSON object with --json.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from tqdm import tqdm

from dmg_executor.arms import DualArm
from dmg_executor.exceptions import PushPlanningError
from dmg_executor.executor import Executor
from dmg_executor.scenario import push_tasks
from dmg_executor.sim import HOLD_ARMS
from dmg_planner.gripper import PUSHER_MARGIN, GripperModel
from dmg_planner.planner import new_dmg, plan


def start_only() -> None:
    """The push point tested at the push's start only (the reach model before the whole-push test)."""
    GripperModel.pusher_can_push_at = lambda self, cx, cz, tx, tz, nx, nz, margin=PUSHER_MARGIN: (
        self.pusher_can_reach_at(*np.broadcast_arrays(np.asarray(cx, float), np.asarray(cz, float)), margin)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=15, help="tasks per object and seed")
    ap.add_argument("--seeds", default="0,5")
    ap.add_argument("--objects", default="gelatin_box,potted_meat_can,hammer")
    ap.add_argument("--start-only", action="store_true", help="the push point tested at its start only")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.start_only:
        start_only()
    arms = DualArm.from_config()
    ex = Executor(arms)
    q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    rows = {}
    for name in args.objects.split(","):
        c = rows[name] = dict(tasks=0, plans=0, executable=0, refused_holder=0, refused_other=0)
        tasks = [pt for seed in map(int, args.seeds.split(",")) for pt in push_tasks(name, args.n, seed)]
        for pt in tqdm(tasks, desc=name, leave=False):
            T = pt.task
            cloud = T.cloud()
            c["tasks"] += 1
            res = plan(new_dmg(cloud), T.Gi, T.Gd, "shortest")
            if not res.success:
                continue
            c["plans"] += 1
            try:
                ex.plan(q0, res.motions, T.Gi, cloud)
                c["executable"] += 1
            except PushPlanningError as e:
                holder = e.phase == "select contact" or ("gripper_l" in e.reason and "gripper_r" in e.reason)
                c["refused_holder" if holder else "refused_other"] += 1
    total = {k: sum(r[k] for r in rows.values()) for k in next(iter(rows.values()))}
    print(
        "| object | tasks | plans | the executor plans them | refused: pusher against the holder | refused: other |"
    )
    print("|---|---|---|---|---|---|")
    for name, r in [*rows.items(), ("all", total)]:
        print(
            f"| {name} | {r['tasks']} | {r['plans']} | {r['executable']} | {r['refused_holder']} | {r['refused_other']} |"
        )
    out = dict(rows, all=total, start_only=bool(args.start_only), seeds=args.seeds, n=args.n)
    print(json.dumps(out) if args.json else out)


if __name__ == "__main__":
    main()

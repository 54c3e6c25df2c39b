"""The same executor on another robot: Baxter (example-robot-data's URDF) beside the YuMi, in the same sim.

    nice .venv/bin/python bench/bench_baxter.py --tasks 14 --seed 0 --objects gelatin_box,hammer
        [--robots yumi,baxter] [--exact] [--json]

Per robot (DualArm.from_robot: the YuMi of yumi_description, Baxter from dmg_executor's
config/baxter.yaml), the tasks of bench_executor.py (dmg_planner.tasks on YCB stand-ins, exact shape)
for that robot's holding gripper, planned by the online DMG with that gripper, every push planned by
the same Executor (push synthesis, pink IK, coal collisions, toppra) from the robot's holding pose
and run on PushSim (slip model on unless --exact), errors from the sim's truth: bench_executor's
run_task and report, per robot. Added here: the IK success rate, the share of the executor's IK
solves (one tcp target each: waypoints, transit ends, every contact and pusher orientation it tries
in turn) that reached the target within 1 mm and 1 degree. The YuMi's figures are those of
bench_executor.py with the same --tasks / --seed / --objects. Baxter's paddles open 57 mm: no
grasp of the potted meat can (57.6 mm at its thinnest) fits, and its tasks are left out with a note.
The last line is one JSON object with --json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_executor import TimedIK, report, run_task  # noqa: E402

from dmg_executor.arms import DualArm  # noqa: E402
from dmg_executor.exceptions import NoIKSolution  # noqa: E402
from dmg_executor.executor import Executor  # noqa: E402
from dmg_executor.push import PushSettings  # noqa: E402
from dmg_executor.scenario import push_tasks  # noqa: E402
from dmg_executor.world import SlipModel  # noqa: E402
from dmg_planner.gripper import GripperModel  # noqa: E402
from dmg_planner.params import DMGParams  # noqa: E402


class CountingIK(TimedIK):
    """TimedIK that also counts the solves that reached their target (no NoIKSolution)."""

    solved: int = 0
    failed: int = 0

    def solve(self, *args, **kwargs):
        try:
            q = super().solve(*args, **kwargs)
        except NoIKSolution:
            self.failed += 1
            raise
        self.solved += 1
        return q


def robot_executor(name: str) -> tuple[Executor, CountingIK, GripperModel | None]:
    """The robot's Executor (its holder, pusher and gripper numbers), its IK, its holder's GripperModel
    for the planner (None: the YuMi's, the planner's default)."""
    arms = DualArm.from_robot(name)
    r = arms.robot
    ik = CountingIK(arms)
    ik.times = []
    settings = None if r.is_yumi else PushSettings.for_robot(arms, r.holder, r.pusher)
    ex = Executor(arms, ik=ik, settings=settings, holder=r.holder, pusher=r.pusher)
    gripper = None
    if not r.is_yumi:
        gripper = GripperModel.from_config(palm_margin=DMGParams().palm_margin, config=arms.gripper(r.holder))
    return ex, ik, gripper


def run_robot(name: str, args) -> dict:
    """bench_executor's tasks on one robot; its report's figures and the IK success rate."""
    ex, ik, gripper = robot_executor(name)
    q0 = ex.arms.configuration(**ex.arms.robot.hold_arms())
    names = args.objects.split(",")
    per = [args.tasks // len(names) + (i < args.tasks % len(names)) for i in range(len(names))]
    tasks = []
    for o, n in zip(names, per, strict=True):
        try:
            tasks += push_tasks(o, n, args.seed, gripper=gripper)
        except RuntimeError as e:  # dmg_planner.tasks: no grasp of the object fits the gripper
            print(f"{name}: {o}: {e} (its gripper takes none of its grasps)")
    rows, push_ms = [], []
    for k, pt in enumerate(tqdm(tasks, desc=name)):
        slip = SlipModel.exact() if args.exact else SlipModel(seed=args.seed * 1000 + k)
        run_task(ex, pt, q0, slip, rows, push_ms, gripper=gripper)
    print(f"\n## {name}\n")
    out = report(rows, push_ms, ik.times, args)
    n_ik = ik.solved + ik.failed
    return {"robot": name, **out, "ik_success": ik.solved / n_ik if n_ik else None}


def _fmt(value, scale: float, spec: str) -> str:
    return "-" if value is None else format(scale * value, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", type=int, default=20, help="tasks per robot, spread over the objects")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--robots", default="yumi,baxter")
    ap.add_argument("--objects", default="gelatin_box,potted_meat_can,hammer")
    ap.add_argument("--exact", action="store_true", help="zero-noise sim (no slip)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    results = [run_robot(name, args) for name in args.robots.split(",")]
    print(
        "\n| robot | tasks | executed | held | IK success | IK ms p50 | push ms p50 | err_p (cm) | err_o % | violations |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(
            f"| {r['robot']} | {r['tasks']} | {r['executed']} | {r['held']} | {_fmt(r['ik_success'], 100, '.1f')} % | "
            f"{r['ik_ms_p50']:.2f} | {_fmt(r['push_ms_p50'], 1, '.0f')} | {_fmt(r['err_p_cm'], 1, '.2f')} | "
            f"{_fmt(r['err_o_pct'], 1, '.1f')} | {r['violations']} |"
        )
    if args.json:
        print(json.dumps(results))


if __name__ == "__main__":
    main()

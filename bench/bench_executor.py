"""Executor benchmark: plans executed open loop on the simulated YuMi, errors from the sim's truth.

    nice .venv/bin/python bench/bench_executor.py --tasks 20 --seed 0 [--objects gelatin_box,potted_meat_can,hammer]
        [--exact] [--json]

Each task (dmg_planner.tasks on a YCB stand-in, exact shape, as Table I) is planned by the online DMG
on the task's cloud (shortest path, full-shape parameters), then every push is planned by the executor
(IK per waypoint, coal collision checks, toppra) and run on `PushSim` (the holding gripper at the
pushing pose, the object moved only by the pusher's pads; slip model on unless --exact). Reported:
err_p / err_o % of the grasp reached, from the sim's truth, against the planner's kinematic prediction
(its replay); tasks ending with the object held; tasks whose pushes could not be planned (with the
motion and phase); IK time per waypoint; time to plan one whole push (all phases, both arms); limit
and collision violations found by sampling every trajectory at 1 kHz (check_trajectory, independent
of how the trajectories were made). The last line is one JSON object with --json.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from tqdm import tqdm

from dmg_executor.arms import DualArm
from dmg_executor.exceptions import ExecutorError, PushPlanningError
from dmg_executor.executor import Executor
from dmg_executor.ik import DualArmIK
from dmg_executor.push import O_T_tcp, PushSettings
from dmg_executor.scenario import push_tasks
from dmg_executor.sim import HOLD_ARMS, PushSim
from dmg_executor.trajectory import check_trajectory
from dmg_executor.world import SlipModel, WorldError
from dmg_planner.geometry import err_o_percent, err_p
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan
from dmg_planner.replay import replay


class TimedIK(DualArmIK):
    """DualArmIK that records the time of every solve (one waypoint each)."""

    times: list

    def solve(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return super().solve(*args, **kwargs)
        finally:
            self.times.append(time.perf_counter() - t0)


def run_task(ex: Executor, pt, q0, slip, rows: list, push_ms: list, gripper=None) -> None:
    """One task planned, its pushes planned and run; gripper: the holder's GripperModel (None: the YuMi's)."""
    T = pt.task
    cloud = T.cloud()
    p = DMGParams()
    fitted = None if gripper is None else gripper.fitted_to(cloud, p.contact_tol, p.f_certain)
    dmg = new_dmg(cloud, gripper=fitted)
    res = plan(dmg, T.Gi, T.Gd, "shortest")
    if not res.success:
        rows.append(dict(name=pt.name, status="no plan"))
        return
    t0 = time.perf_counter()
    try:
        ep = ex.plan(q0, res.motions, T.Gi, cloud)
    except PushPlanningError as e:
        rows.append(dict(name=pt.name, status="push not planned", why=f"{e.phase}: {e.reason}"[:90]))
        return
    n_push = len(ep.pushes)
    push_ms.append(1000 * (time.perf_counter() - t0) / n_push)
    violations = 0
    ex.checker.set_object(cloud.points, ex.holder)
    for ph in ep.phases:
        ex.checker.set_object_pose(np.linalg.inv(O_T_tcp(ph.grasp)))
        violations += len(
            check_trajectory(
                ph.trajectory,
                ex.arms,
                ex.checker,
                rate=1000.0,
                allowed=ph.allowed,
                object_pose=ph.object_pose,
            )
        )
    try:
        sim = PushSim(ex.arms, pt.shape, q0, pt.H_T_mesh, slip=slip, holder=ex.holder, pusher=ex.pusher)
    except WorldError as e:  # the pads close on the object away from the task's contacts
        rows.append(dict(name=pt.name, status="not held at Gi", why=str(e)[:90]))
        return
    ex.run(sim, ep)
    G = sim.grasp()
    rr = replay(cloud, dmg.gripper, T.Gi, T.Gd, res.motions)
    rows.append(dict(
        name=pt.name, status="executed", held=sim.held, motions=len(res.motions), violations=violations,
        err_p_cm=100 * err_p(G.g1, G.g2, T.Gd.g1, T.Gd.g2), err_o_pct=err_o_percent(G.q_wxyz, T.Gd.q_wxyz),
        kin_err_p_cm=rr.err_p_cm, kin_err_o_pct=rr.err_o_percent, sim_s=sim.t,
    ))  # fmt: skip


def settings_from(cls, ap: argparse.ArgumentParser, flag: str, pairs: list[str]):
    """cls (a settings dataclass: PushSettings, LoopSettings) with the fields of `flag` NAME=VALUE
    pairs, each of its field's own type; a bad name or value is the parser's error."""

    def value(k: str, v: str):
        kind = type(getattr(cls, k))
        if kind is bool:  # (bool("false") is True)
            if v.lower() not in ("1", "true", "yes", "0", "false", "no"):
                raise ValueError(f"{k}={v!r}: true or false expected")
            return v.lower() in ("1", "true", "yes")
        return kind(v)

    try:
        return cls(**{k: value(k, v) for k, _, v in (x.partition("=") for x in pairs)})
    except (AttributeError, TypeError, ValueError, ExecutorError) as e:
        ap.error(f"{flag}: {e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", type=int, default=20, help="tasks in all, spread over the objects")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--objects", default="gelatin_box,potted_meat_can,hammer")
    ap.add_argument("--exact", action="store_true", help="zero-noise sim (no slip)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--push", action="append", default=[], metavar="NAME=VALUE", help="a PushSettings field")
    args = ap.parse_args()
    names = args.objects.split(",")
    arms = DualArm.from_config()
    ik = TimedIK(arms)
    ik.times = []
    ex = Executor(arms, ik=ik, settings=settings_from(PushSettings, ap, "--push", args.push))
    q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    per = [args.tasks // len(names) + (i < args.tasks % len(names)) for i in range(len(names))]
    tasks = [pt for name, n in zip(names, per, strict=True) for pt in push_tasks(name, n, args.seed)]
    rows, push_ms = [], []
    for k, pt in enumerate(tqdm(tasks, desc="tasks")):
        slip = SlipModel.exact() if args.exact else SlipModel(seed=args.seed * 1000 + k)
        run_task(ex, pt, q0, slip, rows, push_ms)
    report(rows, push_ms, ik.times, args)


def report(rows, push_ms, ik_times, args) -> None:
    ex = [r for r in rows if r["status"] == "executed"]
    print(
        "| object | task | status | held | motions | err_p (cm) | err_o % | kinematic err_p (cm) | kinematic err_o % | violations |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for i, r in enumerate(rows):
        if r["status"] == "executed":
            print(
                f"| {r['name']} | {i} | executed | {r['held']} | {r['motions']} | {r['err_p_cm']:.2f} | {r['err_o_pct']:.1f} | "
                f"{r['kin_err_p_cm']:.2f} | {r['kin_err_o_pct']:.1f} | {r['violations']} |"
            )
        else:
            print(f"| {r['name']} | {i} | {r['status']} {r.get('why', '')} | | | | | | | |")
    ik_ms = 1000 * np.array(ik_times) if ik_times else np.array([np.nan])
    held = [r for r in ex if r["held"]]
    out = dict(
        tasks=len(rows), executed=len(ex), held=len(held),
        err_p_cm=float(np.mean([r["err_p_cm"] for r in held])) if held else None,
        err_o_pct=float(np.mean([r["err_o_pct"] for r in held])) if held else None,
        kin_err_p_cm=float(np.mean([r["kin_err_p_cm"] for r in ex])) if ex else None,
        kin_err_o_pct=float(np.mean([r["kin_err_o_pct"] for r in ex])) if ex else None,
        violations=int(sum(r["violations"] for r in ex)),
        ik_ms_p50=float(np.percentile(ik_ms, 50)), ik_ms_p95=float(np.percentile(ik_ms, 95)), ik_solves=len(ik_times),
        push_ms_p50=float(np.median(push_ms)) if push_ms else None, exact=bool(args.exact), seed=args.seed,
    )  # fmt: skip
    print(json.dumps(out) if args.json else out)
    return out


if __name__ == "__main__":
    main()

"""Closed loop against open loop: plans executed on the simulated YuMi with slip, errors from the sim's truth.

    nice .venv/bin/python bench/bench_closed_loop.py --tasks 21 --seed 0 [--objects gelatin_box,potted_meat_can,hammer]
        [--exact] [--blur PX] [--json] [--verbose] [--only 2,7] [--loop NAME=VALUE]

Each task (dmg_planner.tasks on a YCB stand-in, exact shape: Table I's generator, as bench_executor.py)
is planned by the online DMG on the task's cloud and executed twice from the same start with the same
slip seed: open loop (every push planned at once, run through) and closed loop (feedback.run_closed_loop:
after each motion the AprilTag, rendered on the true mesh in the sim's colour image with noise, and
forward kinematics give the grasp reached; re-plan on the same graph when it is off the plan, a
corrective plan at the end). The tag is glued where the camera sees the object at the start
(sim.TagView; 3 cm, or 20 mm where that finds no room); a task with no room for either runs open
loop only. Success: the object still held and
the grasp within the target (err_p <= 0.3 cm and err_o <= 3 %, from the sim's truth). The last line
is one JSON object with --json.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from bench_executor import settings_from
from tqdm import tqdm

from dmg_executor.arms import DualArm
from dmg_executor.exceptions import ExecutorError, PushPlanningError, TagNotVisible
from dmg_executor.executor import Executor
from dmg_executor.feedback import LoopSettings, TagGrasp, grasp_errors, replanner, run_closed_loop
from dmg_executor.scenario import push_tasks
from dmg_executor.sim import HOLD_ARMS, PushSim, TagView
from dmg_executor.tag import DEFAULT_REFINE, REFINEMENTS, TagError
from dmg_executor.world import SlipModel, WorldError
from dmg_planner.planner import new_dmg, plan

TARGET_P_CM, TARGET_O_PCT = 0.3, 3.0


def run_task(ex, pt, q0, slip_seed, args) -> dict:
    T = pt.task
    cloud = T.cloud()
    dmg = new_dmg(cloud)
    res = plan(dmg, T.Gi, T.Gd, "shortest")
    row = dict(name=pt.name, motions=len(res.motions))
    if not res.success:
        return {**row, "status": "no plan"}
    slip = (lambda: SlipModel.exact()) if args.exact else (lambda: SlipModel(seed=slip_seed))
    try:
        ep = ex.plan(q0, res.motions, T.Gi, cloud)
    except PushPlanningError as e:
        return {**row, "status": "push not planned", "why": f"{e.phase}: {e.reason}"[:80]}
    try:
        sim = PushSim(ex.arms, pt.shape, q0, pt.H_T_mesh, slip=slip())
    except WorldError as e:
        return {**row, "status": "not held at Gi", "why": str(e)[:80]}
    ex.run(sim, ep)
    row["open"] = outcome(sim, T.Gd, replans=0, motions=len(res.motions))

    sim = PushSim(ex.arms, pt.shape, q0, pt.H_T_mesh, slip=slip())
    try:
        view = TagView(sim, blur=args.blur, clear_of=[T.Gd])
    except TagError:
        try:  # a smaller tag where a 3 cm one finds no room (the hammer's head: the demo's 20 mm)
            view = TagView(sim, size=0.020, blur=args.blur, clear_of=[T.Gd])
        except TagError as e:
            return {**row, "status": "no tag", "why": str(e)[:80]}
    rng = np.random.default_rng(slip_seed)
    eye = TagGrasp(
        ex, view.camera, lambda q: view.world_T_camera(), view.tag.id, view.tag.size, refine=args.tag_refine
    )
    try:
        eye.anchor(view.image(rng), sim.q)
    except TagNotVisible as e:
        return {**row, "status": "tag not seen at the start", "why": str(e)[:80]}
    t_sense = []

    def sense():
        t0 = time.perf_counter()
        image = view.image(rng)
        t1 = time.perf_counter()
        try:
            return eye.measure(image, sim.q)
        finally:
            t_sense.append(time.perf_counter() - t1)
            row.setdefault("render_s", []).append(t1 - t0)

    try:
        loop = run_closed_loop(
            ex, sim, res.motions, T.Gi, T.Gd, cloud, sense, replanner(dmg), args.loop_settings
        )
    except ExecutorError as e:
        return {**row, "status": "closed loop failed", "why": str(e)[:80]}
    tag_p, tag_o = grasp_errors(loop.reached, T.Gd)
    row["message"] = loop.message
    row["closed"] = {
        **outcome(sim, T.Gd, loop.replans, loop.motions_done),
        "corrections": loop.corrections,
        "err_p_cm_tag": 100 * tag_p,
        "err_o_pct_tag": tag_o,
        "detect_ms": [1000 * t for t in t_sense],
    }
    return {**row, "status": "executed"}


def outcome(sim, Gd, replans: int, motions: int) -> dict:
    p, o = grasp_errors(sim.grasp(), Gd)
    ok = sim.held and 100 * p <= TARGET_P_CM and o <= TARGET_O_PCT
    return dict(
        held=bool(sim.held), err_p_cm=100 * p, err_o_pct=o, success=bool(ok), replans=replans, motions=motions
    )


def summary(rows: list[dict], key: str) -> dict:
    runs = [r[key] for r in rows if key in r]
    held = [x for x in runs if x["held"]]
    mean = lambda k: float(np.mean([x[k] for x in held])) if held else None  # noqa: E731
    return dict(
        runs=len(runs), held=len(held), success=sum(x["success"] for x in runs),
        err_p_cm=mean("err_p_cm"), err_o_pct=mean("err_o_pct"),
        motions_per_task=float(np.mean([x["motions"] for x in runs])) if runs else None,
        replans_per_task=float(np.mean([x["replans"] for x in runs])) if runs else None,
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", type=int, default=21, help="tasks in all, spread over the objects")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--objects", default="gelatin_box,potted_meat_can,hammer")
    ap.add_argument("--exact", action="store_true", help="zero-noise sim (no slip)")
    ap.add_argument("--blur", type=float, default=0.0, help="Gaussian blur of the colour images [px]")
    ap.add_argument(
        "--tag-refine", default=DEFAULT_REFINE, choices=list(REFINEMENTS), help="the tag's corners"
    )
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--verbose", action="store_true", help="print what the closed loop said per task")
    ap.add_argument(
        "--only", default="", help="only these task indices, e.g. 2,7 (the table's 'task' column)"
    )
    ap.add_argument("--loop", action="append", default=[], metavar="NAME=VALUE", help="a LoopSettings field")
    args = ap.parse_args()
    args.loop_settings = settings_from(LoopSettings, ap, "--loop", args.loop)
    names = args.objects.split(",")
    arms = DualArm.from_config()
    ex = Executor(arms)
    q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    per = [args.tasks // len(names) + (i < args.tasks % len(names)) for i in range(len(names))]
    tasks = [pt for name, n in zip(names, per, strict=True) for pt in push_tasks(name, n, args.seed)]
    only = {int(k) for k in args.only.split(",") if k}
    chosen = [(k, pt) for k, pt in enumerate(tasks) if not only or k in only]
    rows = []
    for k, pt in tqdm(chosen, desc="tasks"):
        rows.append({**run_task(ex, pt, q0, args.seed * 1000 + k, args), "index": k})
    print(
        "| object | task | status | open: held, err_p cm, err_o % | closed: held, err_p cm, err_o % (tag: cm, %) | motions | replans | corrections |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        o, c = r.get("open"), r.get("closed")
        fo = f"{o['held']}, {o['err_p_cm']:.2f}, {o['err_o_pct']:.2f}" if o else ""
        fc = (
            f"{c['held']}, {c['err_p_cm']:.2f}, {c['err_o_pct']:.2f} ({c['err_p_cm_tag']:.2f}, {c['err_o_pct_tag']:.2f})"
            if c else ""
        )  # fmt: skip
        extra = f"{c['motions']} | {c['replans']} | {c['corrections']}" if c else " | | "
        print(f"| {r['name']} | {r['index']} | {r['status']} {r.get('why', '')} | {fo} | {fc} | {extra} |")
        if args.verbose and r.get("message"):
            print("   ", r["message"])
    detect = [t for r in rows if "closed" in r for t in r["closed"]["detect_ms"]]
    render = [t for r in rows for t in r.get("render_s", [])]
    out = dict(
        tasks=len(rows), open=summary(rows, "open"), closed=summary(rows, "closed"),
        detect_ms_p50=float(np.median(detect)) if detect else None,
        render_s_p50=float(np.median(render)) if render else None,
        exact=bool(args.exact), blur=args.blur, seed=args.seed,
    )  # fmt: skip
    print(json.dumps(out) if args.json else out)


if __name__ == "__main__":
    main()

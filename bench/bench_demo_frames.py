"""The demo's mission in one process, on every recorded frame: complete, plan, execute with the tag in the loop.

    dmg-record-sim --out out/bags/hammer_40 --frames 40 --seed 7      # once (bench/bag_plans_all.sh records it)
    nice .venv/bin/python bench/bench_demo_frames.py --bag out/bags/hammer_40 [--first N] [--open-loop] [--json]

What `make demo` does across processes, without DDS and its timing: for each depth frame of the bag,
perception_node's completion of the held hammer (bench_bag_plans.completed_frames), planner_node's plan of
the demo's task (slide 3 cm along the handle, turn 20 degrees; partial-shape parameters, most certain
path) on a fresh graph, then executor_node's closed loop (feedback.run_closed_loop: the 20 mm AprilTag on
the hammer's head rendered in the colour image with noise, replans and corrections on the same graph
with the plan's own criterion) in a PushSim with slip (seed = frame index) holding the true hammer as
sim_node does. Success as in the demo: the hammer still held and the grasp within 0.3 cm and 3 % of
the desired one by the sim's truth. Each frame is one demo run with a different cloud and slip, and the
same frames give the same outcomes, so settings can be compared frame by frame.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from bench_bag_plans import completed_frames
from bench_closed_loop import outcome
from bench_executor import settings_from
from tqdm import tqdm

from dmg_executor.arms import DualArm
from dmg_executor.exceptions import ExecutorError, TagNotVisible
from dmg_executor.executor import Executor
from dmg_executor.feedback import LoopSettings, TagGrasp, grasp_errors, replanner, run_closed_loop
from dmg_executor.push import PushSettings
from dmg_executor.sim import HOLD_ARMS, PushSim, TagView
from dmg_executor.tag import DEFAULT_REFINE, REFINEMENTS
from dmg_executor.world import SlipModel
from dmg_perception.shapes import held_pose, ycb_shape

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from demo import CRITERION, TAG_SIZE  # noqa: E402  (the demo's settings)


def execute(
    ex,
    q0,
    H_T_mesh,
    cloud,
    dmg,
    first,
    Gi,
    Gd,
    seed: int,
    closed: bool,
    loop_settings=None,
    tag_refine=DEFAULT_REFINE,
) -> dict:
    """One demo run from a plan: the true hammer held at H_T_mesh, slip seed `seed`."""
    sim = PushSim(ex.arms, ycb_shape("hammer"), q0, H_T_mesh, slip=SlipModel(seed=seed))
    rng = np.random.default_rng(seed)
    view = TagView(sim, size=TAG_SIZE)
    eye = TagGrasp(
        ex, view.camera, lambda q: view.world_T_camera(), view.tag.id, view.tag.size, refine=tag_refine
    )
    try:
        eye.anchor(view.image(rng), sim.q)
    except TagNotVisible as e:
        return {"status": "tag not seen at the start", "why": str(e)}

    tag_errors = []  # (err_p [m], err_o [%]) of every tag measurement against the sim's truth

    def sense():
        if not closed:
            raise TagNotVisible("open loop")
        G = eye.measure(view.image(rng), sim.q)
        tag_errors.append(grasp_errors(G, sim.grasp()))
        return G

    try:
        loop = run_closed_loop(
            ex, sim, first, Gi, Gd, cloud, sense, replanner(dmg, CRITERION), loop_settings or LoopSettings()
        )
    except ExecutorError as e:
        return {"status": "push not planned", "why": str(e)}
    row = outcome(sim, Gd, loop.replans, loop.motions_done)  # bench_closed_loop's: the demo's 0.3 cm, 3 %
    status = "success" if row["success"] else ("dropped" if not row["held"] else "off target")
    return dict(status=status, **row, corrections=loop.corrections, why=loop.message, tag_errors=tag_errors)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bag", default=str(ROOT / "out" / "bags" / "hammer_40"))
    p.add_argument("--grasp-x", type=float, default=-0.05, help="as given to dmg-record-sim (the demo's)")
    p.add_argument("--first", type=int, help="only the bag's first N frames")
    p.add_argument("--frames", help="only these frame indices, e.g. 6,30 (with --verbose: why each ended)")
    p.add_argument("--open-loop", action="store_true", help="no tag measurements (every motion as planned)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument(
        "--tag-refine", default=DEFAULT_REFINE, choices=list(REFINEMENTS), help="the tag's corners"
    )
    p.add_argument("--json", action="store_true")
    p.add_argument("--verbose", action="store_true", help="the loop's message per frame")
    p.add_argument(
        "--loop",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a LoopSettings field (executor_node's parameter)",
    )
    p.add_argument("--push", action="append", default=[], metavar="NAME=VALUE", help="a PushSettings field")
    a = p.parse_args()
    loop_settings = settings_from(LoopSettings, p, "--loop", a.loop)
    arms = DualArm.from_config()
    ex = Executor(arms, settings=settings_from(PushSettings, p, "--push", a.push))
    q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    H_T_mesh = held_pose(a.grasp_x)
    rows = []
    only = None if a.frames is None else {int(k) for k in a.frames.split(",")}
    frames = completed_frames(Path(a.bag), first=a.first, threads=a.threads, only=only)
    for k, fr in enumerate(tqdm(frames, desc="frames", mininterval=2)):
        if fr is None:
            continue
        if fr.result is None or not fr.result.success:
            rows.append({"frame": k, "status": "no plan", "why": fr.message})
            continue
        out = execute(
            ex,
            q0,
            H_T_mesh,
            fr.cloud,
            fr.dmg,
            fr.result.motions,
            fr.Gi,
            fr.Gd,
            k,
            not a.open_loop,
            loop_settings,
            a.tag_refine,
        )
        rows.append({"frame": k, **out})
        if a.verbose:
            tqdm.write(
                f"{k}: {out['status']} {out.get('err_p_cm', float('nan')):.2f} cm  {out.get('why', '')[:2000]}"
            )
    counts = Counter(r["status"] for r in rows)
    held = [r for r in rows if r.get("held")]
    summary = dict(
        bag=a.bag, frames=len(rows), closed=not a.open_loop, loop=a.loop, success=counts["success"],
        statuses=dict(counts), err_p_cm_median=float(np.median([r["err_p_cm"] for r in held])) if held else None,
        err_o_pct_median=float(np.median([r["err_o_pct"] for r in held])) if held else None,
        motions_median=float(np.median([r["motions"] for r in held])) if held else None,
    )  # fmt: skip
    tag = np.array([e for r in rows for e in r.get("tag_errors", [])]).reshape(-1, 2)
    if len(tag):
        summary["tag_measurements"] = len(tag)
        summary["tag_err_p_mm_p50_p90_max"] = [
            float(x) for x in 1000 * np.percentile(tag[:, 0], [50, 90, 100])
        ]
        summary["tag_err_o_pct_p50_p90_max"] = [float(x) for x in np.percentile(tag[:, 1], [50, 90, 100])]
        summary["tag_measurements_over_5mm"] = int(np.sum(tag[:, 0] > 0.005))
    print("| frame | status | err_p cm | err_o % | motions | replans | corrections |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        if "err_p_cm" in r:
            print(
                f"| {r['frame']} | {r['status']} | {r['err_p_cm']:.2f} | {r['err_o_pct']:.2f} | {r['motions']} | {r['replans']} | {r['corrections']} |"
            )
        else:
            print(f"| {r['frame']} | {r['status']}: {r.get('why', '')[:100]} | | | | | |")
    print(json.dumps(summary) if a.json else summary)


if __name__ == "__main__":
    main()

"""The first slide of the demo's plan on recorded frames, pushed in the zero-noise sim with the pad laid
flat on the cloud everywhere against the shipped rule (square to the push where the cloud is
reconstructed, PushSettings.flat_min_f): how far the true hammer turns and how far the slide falls short.

    nice .venv/bin/python bench/bench_pad_face.py [--bag out/bags/hammer_40] [--frames 2,4,5,10,14,15,18]

Per frame: the cloud's normal at the push point against the push direction, and for each setting the
grasp reached by the sim's truth against the planned one (along the handle x, the approach z, the turn
about the grasp line). The truth is the true hammer mesh pushed by the pads (world.HeldObject), not the
planner's replay.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from bench_bag_plans import completed_frames

from dmg_executor.arms import DualArm
from dmg_executor.exceptions import ExecutorError
from dmg_executor.executor import Executor
from dmg_executor.push import PushSettings, grasp_after
from dmg_executor.sim import HOLD_ARMS, PushSim
from dmg_executor.world import SlipModel
from dmg_perception.shapes import held_pose, ycb_shape
from dmg_planner.geometry import angle_about, unit, wrap_pi

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = {"flat everywhere (flat_min_f 0)": 0.0, "shipped (flat_min_f 0.9)": PushSettings().flat_min_f}


def offset(G, ref) -> tuple[float, float, float]:
    """(x, z [mm], turn [deg]) of G against ref, in ref's holding tcp frame."""
    c = ((G.g1 + G.g2) / 2 - (ref.g1 + ref.g2) / 2) @ ref.R
    turn = np.degrees(wrap_pi(angle_about(ref.line, ref.R[:, 2], G.R[:, 2])))
    return 1000 * c[0], 1000 * c[2], float(turn)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", default=str(ROOT / "out" / "bags" / "hammer_40"))
    ap.add_argument("--frames", default="2,4,5,10,14,15,18", help="frame indices, comma-separated")
    ap.add_argument("--grasp-x", type=float, default=-0.05, help="as given to dmg-record-sim (the demo's)")
    a = ap.parse_args()
    wanted = sorted(int(k) for k in a.frames.split(","))
    arms = DualArm.from_config()
    q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    executors = {name: Executor(arms, settings=PushSettings(flat_min_f=f)) for name, f in SETTINGS.items()}
    print(
        "| frame | cloud normal vs push | " + " | ".join(f"{n}: x, z mm, turn deg" for n in SETTINGS) + " |"
    )
    print("|---|---|" + "---|" * len(SETTINGS))
    for k, fr in enumerate(completed_frames(Path(a.bag), first=wanted[-1] + 1, threads=1)):
        if k not in wanted:
            continue
        if fr.result is None or not fr.result.success or fr.result.motions[0].type != "translation":
            print(f"| {k} | (no plan starting with a translation) |" + " |" * len(SETTINGS), flush=True)
            continue
        m = fr.result.motions[0]
        d = unit(np.asarray(m.push_direction, float))
        n = fr.cloud.normals[fr.cloud.nearest(np.asarray(m.push_point)[None])[1][0]]
        cells = [f"{np.degrees(np.arccos(np.clip(-n @ d, -1, 1))):.1f} deg"]
        for ex in executors.values():
            sim = PushSim(arms, ycb_shape("hammer"), q0, held_pose(a.grasp_x), slip=SlipModel.exact())
            try:
                ex.run(sim, ex.plan(sim.q, [m], fr.Gi, fr.cloud))
            except ExecutorError as e:
                cells.append(f"not planned: {str(e)[:60]}")
                continue
            x, z, turn = offset(sim.grasp(), grasp_after(fr.Gi, m))
            cells.append(f"{x:+.1f}, {z:+.1f}, {turn:+.1f}")
        print(f"| {k} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    sys.exit(main())

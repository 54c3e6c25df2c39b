"""Fig. 3 of the paper: time per task, offline DMG (build + plan) against the online DMG.

    nice .venv/bin/python bench/bench_planner_fig3.py [--repeats 5 --points 20000 --seed 0]

Tasks 1, 2, 3 are the first three tasks of the task generator (seed) on the gelatin box and the
potted meat can (full shapes, 20k points). Per task and repeat:
  offline         build the whole 2018-style DMG (bench's own numpy implementation) and plan on it;
  offline plan only  the planning part of it (Dijkstra with the push checks), without the build;
  online scratch  a fresh online DMG for the task alone;
  online 1-2-3    one online DMG kept across tasks 1, 2, 3 (time of each request);
  online 1-2-1    the same, the third request being task 1 again.
Times include the cloud's KD-tree and ray grid (built per fresh graph). Medians over repeats.
Writes the table to stdout and a log-scale plot to docs/fig3_planner.png.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dmg_perception.shapes import ycb_shape
from dmg_planner.cloud import ObjectCloud
from dmg_planner.gripper import GripperModel
from dmg_planner.offline import OfflineDMG
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan
from dmg_planner.tasks import make_tasks

OUT = Path(__file__).resolve().parents[1] / "docs" / "fig3_planner.png"


def common_frame(tasks):
    """Tasks 2 and 3 re-expressed in task 1's object frame (one object, one frame, as the node keeps it)."""
    from dmg_planner.geometry import matrix_to_quat
    from dmg_planner.grasp import Grasp

    ref = tasks[0]
    out = []
    for T in tasks:
        # shape frame -> T's object frame is x_T = (x_s - o_T) R_T; into ref: x_ref = (x_T R_T^T + o_T - o_ref) R_ref
        def conv(G, T=T):
            def p(x):
                return (x @ T.shape_rot.T + T.shape_o - ref.shape_o) @ ref.shape_rot

            R = ref.shape_rot.T @ T.shape_rot @ G.R
            return Grasp(p(G.g1), p(G.g2), matrix_to_quat(R))

        out.append((conv(T.Gi), conv(T.Gd)))
    return out


def measure(name: str, args, gripper):
    P, N = ycb_shape(name).sample_surface(args.points, rng=args.seed + 1)
    tasks = make_tasks(P, N, 3, args.seed, gripper)
    pts, nrm = tasks[0].points, tasks[0].normals
    grasps = common_frame(tasks)
    keys = ("offline", "offline plan only", "online scratch", "online 1-2-3", "online 1-2-1")
    rows = {k: [[] for _ in range(3)] for k in keys}
    ok = {k: [True] * 3 for k in rows}
    for _ in tqdm(range(args.repeats), desc=f"{name}: repeats", unit="repeat"):
        for i, (Gi, Gd) in enumerate(grasps):
            t0 = time.perf_counter()
            off = OfflineDMG.build(ObjectCloud(pts, nrm), gripper, DMGParams())
            r = off.plan_offline(Gi, Gd)
            rows["offline"][i].append(time.perf_counter() - t0)
            rows["offline plan only"][i].append(r.stats["time_s"])
            ok["offline"][i] &= r.success
            ok["offline plan only"][i] &= r.success
            t0 = time.perf_counter()
            r = plan(new_dmg(ObjectCloud(pts, nrm), DMGParams(), gripper), Gi, Gd, t0=t0)
            rows["online scratch"][i].append(r.stats["time_s"])
            ok["online scratch"][i] &= r.success
        for key, order in (("online 1-2-3", (0, 1, 2)), ("online 1-2-1", (0, 1, 0))):
            t0 = time.perf_counter()
            dmg = new_dmg(ObjectCloud(pts, nrm), DMGParams(), gripper)
            for slot, i in enumerate(order):
                r = plan(dmg, *grasps[i], t0=t0 if slot == 0 else None)
                rows[key][slot].append(r.stats["time_s"])
                ok[key][slot] &= r.success
    return {k: [float(np.median(v)) for v in vs] for k, vs in rows.items()}, ok


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    gripper = GripperModel.from_config()
    results = {}
    print("| object | method | task 1 (ms) | task 2 (ms) | task 3 (ms) |")
    print("|---|---|---|---|---|")
    for name in ("gelatin_box", "potted_meat_can"):
        med, ok = measure(name, args, gripper)
        results[name] = med
        for k, v in med.items():
            cells = [
                f"{1000 * t:.1f}" + ("" if good else " (no plan)") for t, good in zip(v, ok[k], strict=True)
            ]
            if k == "online 1-2-1":
                cells[2] += " [task 1]"
            print(f"| {name} | {k} | " + " | ".join(cells) + " |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, (name, med) in zip(axes, results.items(), strict=True):
        x = np.arange(3)
        for j, (k, v) in enumerate(med.items()):
            ax.bar(x + (j - 2) * 0.16, np.array(v) * 1000, 0.16, label=k)
        ax.set_yscale("log")
        ax.set_xticks(x, ["task 1", "task 2", "task 3\n(1-2-1: task 1)"])
        ax.set_title(name)
        ax.grid(axis="y", which="both", alpha=0.3)
    axes[0].set_ylabel("time per task [ms] (log)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT, dpi=110)
    print(f"\nplot: {OUT.relative_to(OUT.parents[1])}")


if __name__ == "__main__":
    main()

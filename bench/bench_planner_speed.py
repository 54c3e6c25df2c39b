"""Planner speed: warm plans from scratch, replanning on a kept graph, and a cold dmg-plan.

    nice .venv/bin/python bench/bench_planner_speed.py warm [--n 15 --peer-n 10 --points 20000 --seed 0]
    nice .venv/bin/python bench/bench_planner_speed.py cold [--runs 10]
    nice .venv/bin/python bench/bench_planner_speed.py replan [--repeats 7]

warm: in one process, after one plan to warm it up (as in planner_node), every task planned from
scratch on a fresh graph: Table I's tasks (the YCB stand-ins, bench_planner.py table1) and the peer
shapes' tasks (bench_planner.py peers), full-shape parameters, shortest criterion. The time is
stats["time_s"] with t0 taken before the cloud's structures (KD-tree, ray grid, collision points:
ObjectCloud), as planner_node takes it for a request that brings a cloud; stats["split_s"] divides
it into cloud, growth, search and motions (medians); CPU is the thread's CPU time of the same span
(time.thread_time: less disturbed by other jobs than the wall clock). Then, for each solved Table I task, the same
task again on the graph the first plan grew (replanning on a stored graph, as the node does when a
request brings no cloud: on a working copy of the stored graph).

replan: only the replans of warm (Table I's solved tasks), each repeated --repeats times on a new
working copy; per task the least time is kept (another job's bursts count less than in warm's
single pass), and their p50 printed. Two versions compare best in turns, in the same hour.

cold: dmg-plan run as a new process, wall clock from the start to the exit, on a 20 000-point box
of 90 x 58 x 30 mm (binary PLY with normals), grasp across the 30 mm side, a 4.5 cm slide.

The load average of the machine is printed with the figures (other jobs share its two cores).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dmg_perception.shapes import load_mesh, make_box, sample_mesh, ycb_shape
from dmg_planner.cloud import ObjectCloud
from dmg_planner.exceptions import PlannerError
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan, plan_reusing, working_copy
from dmg_planner.tasks import make_tasks

ROOT = Path(__file__).resolve().parents[1]
PEERS = Path("/work/shared/peer-shapes/dmg2018")
SPLIT = ("cloud", "growth", "search", "motions")
BOX_GI = {"g1": [-0.02, 0.01, -0.015], "g2": [-0.02, 0.01, 0.015], "q_wxyz": [0.7071068, 0.7071068, 0, 0]}
BOX_GD = {"g1": [0.025, 0.01, -0.015], "g2": [0.025, 0.01, 0.015], "q_wxyz": [0.7071068, 0.7071068, 0, 0]}


def load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def scratch(T, gripper) -> dict:
    """One task from scratch, the cloud's structures included; its stats (and the graph and the result)."""
    c0, t0 = time.thread_time(), time.perf_counter()
    dmg = new_dmg(ObjectCloud(T.points, T.normals, T.f), DMGParams(), gripper)
    r = plan(dmg, T.Gi, T.Gd, t0=t0)
    return dict(r.stats, success=r.success, dmg=dmg, result=r, cpu_s=time.thread_time() - c0)


def row(name: str, runs: list[dict]) -> str:
    t = np.array([r["time_s"] for r in runs]) * 1000
    sp = " / ".join(f"{1000 * np.median([r['split_s'][p] for r in runs]):.1f}" for p in SPLIT)
    solved = sum(r["success"] for r in runs)
    its = np.median([r["iterations"] for r in runs])
    cpu = 1000 * np.median([r["cpu_s"] for r in runs])
    return (
        f"| {name} | {len(runs)} | {solved} | {its:.0f} | {np.percentile(t, 50):.1f} | "
        f"{np.percentile(t, 95):.1f} | {cpu:.1f} | {sp} |"
    )


def benchmark_tasks(args, gripper) -> list[tuple[str, list]]:
    """(object name, tasks) of the warm benchmark: Table I's objects, then the peer shapes."""
    objects = []
    for name in ("gelatin_box", "potted_meat_can", "hammer"):
        P, N = ycb_shape(name).sample_surface(args.points, rng=args.seed + 1)
        objects.append((name, make_tasks(P, N, args.n, args.seed, gripper)))
    for stl in sorted(PEERS.glob("*.stl"), key=lambda p: (len(p.stem), p.stem)) if PEERS.is_dir() else []:
        P, N = sample_mesh(load_mesh(stl), args.points, rng=args.seed)
        try:
            objects.append((f"peer {stl.stem}", make_tasks(P, N, args.peer_n, args.seed, gripper)))
        except RuntimeError:  # no graspable face pair within the gripper's opening
            continue
    return objects


def warm(args, gripper):
    objects = benchmark_tasks(args, gripper)
    scratch(objects[0][1][0], gripper)  # warm-up: imports, caches, first allocations
    print(load())
    print()
    print(
        "| object | tasks | solved | iterations p50 | time p50 (ms) | time p95 (ms) | CPU p50 (ms) "
        "| cloud / growth / search / motions p50 (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    replans, everything = [], []
    for name, tasks in objects:
        runs = []
        for T in tqdm(tasks, desc=name, leave=False):
            try:
                r = scratch(T, gripper)
            except PlannerError as e:  # a generated grasp the planner refuses: counted, not timed
                print(f"  ({name}: {e})", file=sys.stderr)
                continue
            runs.append(r)
            if r["success"] and not name.startswith("peer"):
                t0 = time.perf_counter()
                again, _ = plan_reusing(working_copy(r["dmg"]), T.Gi, T.Gd, t0=t0)  # as planner_node
                replans.append((again.stats["time_s"], again.success, again.stats["expansions"]))
            del r["dmg"], r["result"]
        everything += runs
        print(row(name, runs))
    print(row("all", everything))
    print(row("all solved", [r for r in everything if r["success"]]))
    print(row("all without a plan", [r for r in everything if not r["success"]]))
    t = np.array([r[0] for r in replans]) * 1000
    print()
    print(
        f"Replanning a solved Table I task on the graph its first plan grew (working copy, no cloud): "
        f"{len(t)} tasks, {sum(r[1] for r in replans)} solved, {sum(r[2] == 0 for r in replans)} without "
        f"expansions; p50 {np.percentile(t, 50):.2f} ms, p95 {np.percentile(t, 95):.2f} ms, max {t.max():.2f} ms"
    )
    print(load())


def replan(args, gripper):
    args.peer_n = 0  # Table I's objects only (the peer shapes are not replanned in warm either)
    solved = []
    for name, tasks in benchmark_tasks(args, gripper):
        for T in tqdm(tasks, desc=f"{name}: first plans", leave=False):
            try:
                r = scratch(T, gripper)
            except PlannerError:
                continue
            if r["success"]:
                solved.append((T, r["dmg"]))
    best = []
    for T, dmg in tqdm(solved, desc="replans"):
        times = []
        for _ in range(args.repeats):
            again, _ = plan_reusing(working_copy(dmg), T.Gi, T.Gd, t0=time.perf_counter())
            times.append(again.stats["time_s"])
        best.append(min(times))
    t = np.array(best) * 1000
    print(
        f"Replanning {len(t)} solved Table I tasks on their graphs (working copy, no cloud), the least of "
        f"{args.repeats} per task: p50 {np.percentile(t, 50):.2f} ms, p95 {np.percentile(t, 95):.2f} ms, "
        f"max {t.max():.2f} ms"
    )
    print(load())


def cold(args, gripper):
    with tempfile.TemporaryDirectory(prefix="dmg_cold_") as tmp:
        tmp = Path(tmp)
        P, N = make_box(0.090, 0.058, 0.030).sample_surface(20000, rng=args.seed)
        A = np.hstack([P, N]).astype("<f4")  # centred at 0, like the grasps
        head = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(A)}\n"
        head += "".join(f"property float {k}\n" for k in ("x", "y", "z", "nx", "ny", "nz")) + "end_header\n"
        (tmp / "box.ply").write_bytes(head.encode() + A.tobytes())
        (tmp / "gi.json").write_text(json.dumps(BOX_GI))
        (tmp / "gd.json").write_text(json.dumps(BOX_GD))
        Grasp.from_dict(BOX_GI), Grasp.from_dict(BOX_GD)  # both well-formed
        exe = str(ROOT / ".venv" / "bin" / "dmg-plan")
        cmd = [exe, "--cloud", str(tmp / "box.ply"), "--initial", str(tmp / "gi.json")]
        cmd += ["--desired", str(tmp / "gd.json"), "--json"]
        print(load())
        walls, inside = [], []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            out = subprocess.run(cmd, capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
            d = json.loads(out.stdout)
            if out.returncode != 0:
                sys.exit(f"dmg-plan failed: {d['message']}")
            inside.append(d["timing_s"])
        w = np.array(walls)
        print(f"dmg-plan on a 20000-point box, 4.5 cm slide ({d['message']}): {args.runs} cold runs")
        print(f"wall p50 {np.median(w):.3f} s, min {w.min():.3f} s, max {w.max():.3f} s")
        keys = inside[0].keys()
        print("inside (s, p50): " + ", ".join(f"{k} {np.median([t[k] for t in inside]):.4f}" for k in keys))
        print(load())


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("warm", "cold", "replan"))
    ap.add_argument("--n", type=int, default=15, help="Table I tasks per object")
    ap.add_argument("--peer-n", type=int, default=10, help="tasks per peer shape")
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", type=int, default=10, help="cold: dmg-plan runs")
    ap.add_argument("--repeats", type=int, default=7, help="replan: replans per task (the least is kept)")
    args = ap.parse_args()
    gripper = GripperModel.from_config()
    {"warm": warm, "cold": cold, "replan": replan}[args.what](args, gripper)


if __name__ == "__main__":
    main()

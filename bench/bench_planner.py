"""Planner benchmarks: Table I (YCB stand-ins), scaling with cloud size and grasp distance, peer shapes.

    nice .venv/bin/python bench/bench_planner.py table1 [--n 15 --points 20000 --seed 0]
    nice .venv/bin/python bench/bench_planner.py scaling [--n 15 --seed 0]
    nice .venv/bin/python bench/bench_planner.py peers [--n 10 --points 20000 --seed 0]
    nice .venv/bin/python bench/bench_planner.py partial [--n 10 --points 20000 --seed 0]

Each task: a fresh online DMG on the task's cloud (graph building included in the time, cloud
KD-tree and grid included), shortest criterion, full-shape parameters (Sec. V-A) unless a variant
says otherwise, then a kinematic replay of M from Gi (err_p in cm, err_o % as in FACTS.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dmg_perception.shapes import load_mesh, sample_mesh, ycb_shape
from dmg_planner.cloud import ObjectCloud
from dmg_planner.exceptions import PlannerError
from dmg_planner.gripper import GripperModel
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan
from dmg_planner.replay import replay
from dmg_planner.tasks import Task, make_tasks

OBJECTS = ("gelatin_box", "potted_meat_can", "hammer")
PEERS = Path("/work/shared/peer-shapes/dmg2018")
# the paper's setting, everything beyond it switched off
PAPER = dict(
    final_approach=False,
    prefer_opposite=False,
    surface_projection=False,
    merge_pushes=False,
    pusher_reach=False,
    shortcut=False,
)


def pressable(motions, truth: tuple[np.ndarray, np.ndarray] | None) -> tuple[int, int]:
    """(translations whose push a pusher can press, translations): the true outward normal at the push
    point opposes the push direction (n . d < 0), the normal taken from a separate dense sample of the
    true surface (points, normals in the object frame), not from the planner's cloud."""
    moves = [m for m in motions if m.type == "translation"]
    if truth is None or not moves:
        return 0, len(moves)
    from scipy.spatial import cKDTree

    _, j = cKDTree(truth[0]).query(np.array([m.push_point for m in moves]))
    d = np.array([m.push_direction for m in moves])
    return int(np.sum(np.sum(truth[1][j] * d, axis=1) < 0)), len(moves)


def run_task(
    T: Task, params: DMGParams, gripper: GripperModel, points=None, normals=None, truth=None
) -> dict:
    """Plan one task from scratch and replay it; the row of measurements."""
    t0 = time.perf_counter()
    cloud = ObjectCloud(points, normals) if points is not None else T.cloud()
    res = plan(new_dmg(cloud, params, gripper), T.Gi, T.Gd, "shortest", t0=t0)
    row = dict(success=res.success, time_s=res.stats["time_s"], nodes=res.stats["nodes"], distance=T.distance)
    if res.success:
        rr = replay(cloud, gripper, T.Gi, T.Gd, res.motions)
        row.update(err_p=rr.err_p_cm, err_o=rr.err_o_percent, valid=rr.valid, motions=len(res.motions))
        row["pressable"], row["translations"] = pressable(res.motions, truth)
    return row


def summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["success"]]
    t = np.array([r["time_s"] for r in rows if np.isfinite(r["time_s"])]) * 1000
    return dict(
        n=len(rows),
        err_p=np.mean([r["err_p"] for r in ok]) if ok else np.nan,
        err_o=np.mean([r["err_o"] for r in ok]) if ok else np.nan,
        no_solution=100 * (1 - len(ok) / len(rows)),
        valid=sum(r.get("valid", False) for r in ok),
        solved=len(ok),
        pressable=sum(r.get("pressable", 0) for r in ok),
        translations=sum(r.get("translations", 0) for r in ok),
        motions_p50=np.median([r["motions"] for r in ok]) if ok else np.nan,
        motions_max=max([r["motions"] for r in ok], default=np.nan),
        p50=np.percentile(t, 50),
        p95=np.percentile(t, 95),
    )


def table1(args, gripper):
    print(
        "| object | variant | err_p (cm) | err_o % | no solution % | replays valid | pushes pressable "
        "| motions p50 / max | time p50 (ms) | time p95 (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    motions = {}
    for name in OBJECTS:
        shape = ycb_shape(name)
        P, N = shape.sample_surface(args.points, rng=args.seed + 1)
        Pt, Nt = shape.sample_surface(100000, rng=args.seed + 7)  # the true surface, sampled apart
        tasks = make_tasks(P, N, args.n, args.seed, gripper)
        variants = (
            ("this work", DMGParams()),
            ("this work, no shortcut", DMGParams(shortcut=False)),
            ("this work, no pusher reach", DMGParams(pusher_reach=False)),
            ("paper setting", DMGParams(**PAPER)),
        )
        for variant, params in variants:
            rows = [
                run_task(T, params, gripper, truth=T.to_object(Pt, Nt))
                for T in tqdm(tasks, desc=f"{name} {variant}", leave=False)
            ]
            s = summary(rows)
            motions.setdefault(variant, []).extend(r["motions"] for r in rows if r["success"])
            print(
                f"| {name} | {variant} | {s['err_p']:.3f} | {s['err_o']:.2f} | {s['no_solution']:.0f} | "
                f"{s['valid']}/{s['solved']} | {s['pressable']}/{s['translations']} | "
                f"{s['motions_p50']:.0f} / {s['motions_max']:.0f} | {s['p50']:.0f} | {s['p95']:.0f} |"
            )
    print()
    for variant, m in motions.items():
        print(
            f"motions per plan, all objects, {variant}: median {np.median(m):g}, max {max(m)}, {len(m)} plans"
        )


def scaling(args, gripper):
    print("| object | points | no solution % | time p50 (ms) | time p95 (ms) | nodes p50 |")
    print("|---|---|---|---|---|---|")
    by_dist = {}
    for name in ("gelatin_box", "potted_meat_can"):
        shape = ycb_shape(name)
        P, N = shape.sample_surface(20000, rng=args.seed + 1)
        tasks = make_tasks(P, N, args.n, args.seed, gripper)
        for n_pts in (5000, 20000, 80000):
            Ps, Ns = shape.sample_surface(n_pts, rng=args.seed + 2)
            rows = []
            for T in tqdm(tasks, desc=f"{name} {n_pts}", leave=False):
                Po, No = T.to_object(Ps, Ns)
                rows.append(run_task(T, DMGParams(), gripper, Po, No))
            s = summary(rows)
            nodes = np.median([r["nodes"] for r in rows])
            print(
                f"| {name} | {n_pts} | {s['no_solution']:.0f} | {s['p50']:.0f} | {s['p95']:.0f} | {nodes:.0f} |"
            )
            if n_pts == 20000:
                by_dist[name] = rows
    print()
    print("| grasp distance (cm) | tasks | time p50 (ms) | time p95 (ms) | no solution % |")
    print("|---|---|---|---|---|")
    rows = [r for v in by_dist.values() for r in v]
    for lo, hi in ((1.8, 3.5), (3.5, 5.5), (5.5, 7.8)):
        sel = [r for r in rows if lo <= 100 * r["distance"] < hi + 1e-9]
        if sel:
            s = summary(sel)
            print(f"| {lo}-{hi} | {len(sel)} | {s['p50']:.0f} | {s['p95']:.0f} | {s['no_solution']:.0f} |")


def peers(args, gripper):
    print(
        "| peer shape | size (mm) | tasks | err_p (cm) | err_o % | no solution % | replays valid | time p50 (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for stl in sorted(PEERS.glob("*.stl"), key=lambda p: (len(p.stem), p.stem)):
        mesh = load_mesh(stl)
        P, N = sample_mesh(mesh, args.points, rng=args.seed)
        size = "x".join(f"{v * 1000:.0f}" for v in P.max(axis=0) - P.min(axis=0))
        try:
            tasks = make_tasks(P, N, args.n, args.seed, gripper)
        except RuntimeError:
            print(f"| {stl.stem} | {size} | 0 (no graspable face pair within 70 mm) | | | | | |")
            continue
        rows = [run_task(T, DMGParams(), gripper) for T in tqdm(tasks, desc=stl.stem, leave=False)]
        s = summary(rows)
        print(
            f"| {stl.stem} | {size} | {s['n']} | {s['err_p']:.3f} | {s['err_o']:.2f} | {s['no_solution']:.0f} | "
            f"{s['valid']}/{s['solved']} | {s['p50']:.0f} |"
        )


def partial_view(T: Task, rng: np.random.Generator, noise_v: float, noise_r: float):
    """A simulated completed cloud Po = Pv + Pr of a task's object, in its object frame.

    Pv: the points facing a camera 0.8 m away (above the object, 30 degrees off the approach),
    with depth noise along the view ray, f = 0.9. Pr: the rest, half of them, with isotropic noise
    standing in for the shape prior's reconstruction error, f = 0.5. Normals estimated from the
    noisy points (none are given), as for a sensor cloud.
    """
    cam = np.array([0.0, -0.8 * np.sin(np.radians(30)), 0.8 * np.cos(np.radians(30))])
    view = T.points - cam
    visible = np.sum(T.normals * view, axis=1) < 0
    Pv = T.points[visible]
    ray = view[visible] / np.linalg.norm(view[visible], axis=1, keepdims=True)
    Pv = Pv + ray * rng.normal(0, noise_v, (len(Pv), 1))
    hidden = np.flatnonzero(~visible)
    hidden = hidden[rng.random(len(hidden)) < 0.5]
    Pr = T.points[hidden] + rng.normal(0, noise_r, (len(hidden), 3))
    return np.r_[Pv, Pr], np.r_[np.full(len(Pv), 0.9), np.full(len(Pr), 0.5)]


def partial(args, gripper):
    from dmg_planner.params import preset_params

    print(
        "| object | noise Pv / Pr (mm) | tasks | err_p (cm) | err_o % | no solution % | replays valid "
        "(true shape) | planning p50 (ms) | normals p50 (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name in ("hammer", "spoon"):
        P, N = ycb_shape(name).sample_surface(args.points, rng=args.seed + 1)
        tasks = make_tasks(P, N, args.n, args.seed, gripper, dist_range=(0.010, 0.072))
        for noise_v, noise_r in ((0.0, 0.0), (0.0005, 0.001), (0.001, 0.002)):
            rng = np.random.default_rng(args.seed)
            rows, t_normals = [], []
            for T in tqdm(tasks, desc=f"{name} {noise_v}", leave=False):
                Po, f = partial_view(T, rng, noise_v, noise_r)
                try:
                    t_n = time.perf_counter()
                    cloud = ObjectCloud(Po, None, f)  # normals estimated: not part of the planning time
                    t_normals.append(time.perf_counter() - t_n)
                    t0 = time.perf_counter()
                    res = plan(new_dmg(cloud, preset_params("partial")), T.Gi, T.Gd, "certainty", t0=t0)
                except PlannerError as e:  # e.g. a grasp the noisy cloud does not reach
                    rows.append(dict(success=False, time_s=np.nan, distance=T.distance))
                    print(f"  ({name}: {e})", file=sys.stderr)
                    continue
                row = dict(success=res.success, time_s=res.stats["time_s"], distance=T.distance)
                if res.success:
                    rr = replay(T.cloud(), gripper, T.Gi, T.Gd, res.motions)  # against the true shape
                    row.update(err_p=rr.err_p_cm, err_o=rr.err_o_percent, valid=rr.valid)
                rows.append(row)
            s = summary(rows)
            print(
                f"| {name} | {noise_v * 1000:.1f} / {noise_r * 1000:.1f} | {s['n']} | {s['err_p']:.3f} | "
                f"{s['err_o']:.2f} | {s['no_solution']:.0f} | {s['valid']}/{s['solved']} | {s['p50']:.0f} | "
                f"{1000 * np.median(t_normals):.0f} |"
            )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("table1", "scaling", "peers", "partial"))
    ap.add_argument("--n", type=int, default=None, help="tasks per object")
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    args.n = args.n or (10 if args.what in ("peers", "partial") else 15)
    gripper = GripperModel.from_config()
    {"table1": table1, "scaling": scaling, "peers": peers, "partial": partial}[args.what](args, gripper)


if __name__ == "__main__":
    main()

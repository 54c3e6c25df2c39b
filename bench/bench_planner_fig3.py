"""Fig. 3 of the paper: time per task, offline DMG (build + plan) against the online DMG, and the 2018 C++ DMG.

    nice .venv/bin/python bench/bench_planner_fig3.py [--repeats 5 --points 20000 --seed 0]
        [--peer /tmp/peer-dmg/build/dmg_peer --peer-repeats 3 --peer-density 6.55e6]

Tasks 1, 2, 3 are the first three tasks of the task generator (seed) on the gelatin box and the
potted meat can (full shapes, 20k points). Per task and repeat:
  offline         build the whole 2018-style DMG (bench's own numpy implementation) and plan on it;
  offline plan only  the planning part of it (Dijkstra with the push checks), without the build;
  online scratch  a fresh online DMG for the task alone;
  online 1-2-3    one online DMG kept across tasks 1, 2, 3 (time of each request);
  online 1-2-1    the same, the third request being task 1 again;
  online scratch, peer density   the same as online scratch on a cloud of the peer's point density.
Times include the cloud's KD-tree and ray grid (built per fresh graph, as planner_node does for a
request that brings a cloud). Medians over repeats. The breakdown of "online scratch" (cloud
structures, growth, search, motions: stats["split_s"]) is printed below the table.

The peer (--peer, default $DMG_PEER): the 2018 C++ DMG of Cruciani et al. (github.com/silviacruciani/dmg),
built without ROS by ../shared/peer-dmg/build.sh into a dmg_peer binary. It gets the same cloud
(binary PLY, metres, task 1's frame) and the same grasps, and is timed building its graph and planning
(its build_s + plan_s, cloud loading excluded) with its server's defaults (P1: finger 0.04 m, seed
15 mm) and its launch file's settings (P2: finger 0.08 m, seed 10 mm), at 20k points and at the
peer's own point density (--peer-density, points per m^2: the median of n_points / mesh area over
the peer's shipped shapes/*_high_res.pcd, 6.55e6). Without the binary its rows are skipped with a
message (CI does not build it). Ratio rows: peer time / online scratch time, same cloud and task.
Writes the table to stdout and a log-scale plot to docs/fig3_planner.png.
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

from dmg_perception.shapes import ycb_shape
from dmg_planner.cloud import ObjectCloud
from dmg_planner.gripper import GripperModel
from dmg_planner.offline import OfflineDMG
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan
from dmg_planner.tasks import make_tasks

OUT = Path(__file__).resolve().parents[1] / "docs" / "fig3_planner.png"
# the peer's parameter sets: InHandPathServer's defaults, and its launch file DMG_piramid_object.launch
PEER_SETS = {"P1 (server defaults)": [], "P2 (launch file)": ["--finger-length", "0.08", "--seed-res", "10"]}
PEER_DENSITY = 6.55e6  # points per m^2: median over the peer's shipped shapes/*_high_res.pcd
SPLIT = ("cloud", "growth", "search", "motions")


def outer_area(shape, rng: int = 0, n: int = 20000) -> float:
    """The area of a shape's outer surface [m^2]: each part's area times the share of it outside the others."""
    gen = np.random.default_rng(rng)
    total = 0.0
    for i, (prim, T) in enumerate(shape.parts):
        p = prim.sample(n, gen)[0] @ T[:3, :3].T + T[:3, 3]
        outside = np.ones(n, bool)
        for j, (other, To) in enumerate(shape.parts):
            if j != i:
                outside &= ~other.contains((p - To[:3, 3]) @ To[:3, :3], margin=1e-6)
        total += prim.area() * outside.mean()
    return total


def write_ply(path: Path, P: np.ndarray, N: np.ndarray) -> None:
    """A binary PLY of x y z nx ny nz (float32, metres), the format the peer's driver reads."""
    A = np.hstack([P, N]).astype("<f4")
    head = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(A)}\n"
    head += "".join(f"property float {k}\n" for k in ("x", "y", "z", "nx", "ny", "nz")) + "end_header\n"
    path.write_bytes(head.encode() + A.tobytes())


def run_peer(peer: str, cloud: Path, Gi, Gd, extra: list[str], work: Path) -> tuple[float, bool, str]:
    """(build + plan seconds, path found, error) of one dmg_peer run on a cloud and two grasps."""
    gi, gd = work / "gi.json", work / "gd.json"
    gi.write_text(json.dumps(Gi.to_dict()))
    gd.write_text(json.dumps(Gd.to_dict()))
    cmd = [
        peer,
        "--cloud",
        str(cloud),
        "--initial",
        str(gi),
        "--desired",
        str(gd),
        "--tmpdir",
        str(work),
        *extra,
    ]
    out = subprocess.run(cmd, capture_output=True, text=True)
    try:
        d = json.loads(out.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        return float("nan"), False, f"exit {out.returncode}: {out.stderr.strip()[-200:]}"
    if "build_s" not in d:
        return float("nan"), False, d.get("error", "no timing in its output")
    return d["build_s"] + d["plan_s"], bool(d.get("path_found")), d.get("error", "")


def scratch(pts, nrm, Gi, Gd, gripper) -> tuple[float, bool, dict]:
    """One online plan from scratch, the cloud's structures included: (time_s, success, split_s)."""
    t0 = time.perf_counter()
    r = plan(new_dmg(ObjectCloud(pts, nrm), DMGParams(), gripper), Gi, Gd, t0=t0)
    return r.stats["time_s"], r.success, r.stats["split_s"]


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


def measure(name: str, args, gripper, peer: str | None):
    shape = ycb_shape(name)
    P, N = shape.sample_surface(args.points, rng=args.seed + 1)
    tasks = make_tasks(P, N, 3, args.seed, gripper)
    pts, nrm = tasks[0].points, tasks[0].normals
    grasps = common_frame(tasks)
    n_dense = int(round(args.peer_density * outer_area(shape, args.seed)))
    dense = tasks[0].to_object(*shape.sample_surface(n_dense, rng=args.seed + 2))
    k20, kd = f"{len(pts) / 1000:.0f}k points", f"{n_dense / 1000:.0f}k points"
    keys = ("offline", "offline plan only", "online scratch", "online 1-2-3", "online 1-2-1")
    keys += (f"online scratch, {kd}",)
    rows = {k: [[] for _ in range(3)] for k in keys}
    ok = {k: [True] * 3 for k in rows}
    split = {k: [[] for _ in range(3)] for k in ("online scratch", keys[-1])}
    for _ in tqdm(range(args.repeats), desc=f"{name}: repeats", unit="repeat"):
        for i, (Gi, Gd) in enumerate(grasps):
            t0 = time.perf_counter()
            off = OfflineDMG.build(ObjectCloud(pts, nrm), gripper, DMGParams())
            r = off.plan_offline(Gi, Gd)
            rows["offline"][i].append(time.perf_counter() - t0)
            rows["offline plan only"][i].append(r.stats["time_s"])
            ok["offline"][i] &= r.success
            ok["offline plan only"][i] &= r.success
            for key, (Pk, Nk) in (("online scratch", (pts, nrm)), (keys[-1], dense)):
                t, good, sp = scratch(Pk, Nk, Gi, Gd, gripper)
                rows[key][i].append(t)
                ok[key][i] &= good
                split[key][i].append(sp)
        for key, order in (("online 1-2-3", (0, 1, 2)), ("online 1-2-1", (0, 1, 0))):
            t0 = time.perf_counter()
            dmg = new_dmg(ObjectCloud(pts, nrm), DMGParams(), gripper)
            for slot, i in enumerate(order):
                r = plan(dmg, *grasps[i], t0=t0 if slot == 0 else None)
                rows[key][slot].append(r.stats["time_s"])
                ok[key][slot] &= r.success
    if peer:
        with tempfile.TemporaryDirectory(prefix="fig3_peer_") as tmp:
            work = Path(tmp)
            for label, (Pk, Nk), ours in ((k20, (pts, nrm), "online scratch"), (kd, dense, keys[-1])):
                cloud = work / "cloud.ply"
                write_ply(cloud, Pk, Nk)
                for pset, extra in PEER_SETS.items():
                    key = f"peer {pset}, {label}"
                    rows[key], ok[key] = [[] for _ in range(3)], [True] * 3
                    for i, (Gi, Gd) in enumerate(grasps):
                        for _ in tqdm(
                            range(args.peer_repeats), desc=f"{name}: {key}, task {i + 1}", leave=False
                        ):
                            t, found, err = run_peer(peer, cloud, Gi, Gd, extra, work)
                            rows[key][i].append(t)
                            ok[key][i] &= found
                            if err:
                                print(f"  ({name}, {key}, task {i + 1}: {err})", file=sys.stderr)
                    rows[f"ratio {key} / {ours}"] = [
                        [np.median(rows[key][i]) / np.median(rows[ours][i])] for i in range(3)
                    ]
    med = {k: [float(np.median(v)) for v in vs] for k, vs in rows.items()}
    parts = {
        k: [{p: float(np.median([d[p] for d in v])) for p in SPLIT} for v in vs] for k, vs in split.items()
    }
    return med, ok, parts


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--peer", default=os.environ.get("DMG_PEER"), help="the peer's dmg_peer binary ($DMG_PEER)"
    )
    ap.add_argument("--peer-repeats", type=int, default=3)
    ap.add_argument("--peer-density", type=float, default=PEER_DENSITY, help="points per m^2")
    ap.add_argument("--no-plot", action="store_true", help="do not rewrite docs/fig3_planner.png")
    args = ap.parse_args()
    peer = args.peer
    if not peer or not (os.path.isfile(peer) and os.access(peer, os.X_OK)):
        why = f"{peer} is not an executable file" if peer else "no --peer and no $DMG_PEER"
        print(
            f"note: the 2018 DMG's rows are skipped ({why}); build it with ../shared/peer-dmg/build.sh "
            "(its README.md) and pass --peer WORK/build/dmg_peer",
            file=sys.stderr,
        )
        peer = None
    gripper = GripperModel.from_config()
    results, splits = {}, {}
    print("| object | method | task 1 (ms) | task 2 (ms) | task 3 (ms) |")
    print("|---|---|---|---|---|")
    for name in ("gelatin_box", "potted_meat_can"):
        med, ok, parts = measure(name, args, gripper, peer)
        results[name], splits[name] = med, parts
        for k, v in med.items():
            if k.startswith("ratio"):
                cells = [f"{t:.0f} x" for t in v]
            else:
                cells = [
                    f"{1000 * t:.1f}" + ("" if good else " (no plan)")
                    for t, good in zip(v, ok[k], strict=True)
                ]
            if k == "online 1-2-1":
                cells[2] += " [task 1]"
            print(f"| {name} | {k} | " + " | ".join(cells) + " |")
    print()
    print("Online scratch, where its time goes (ms, medians): " + ", ".join(SPLIT))
    print()
    print("| object | cloud | task 1 | task 2 | task 3 |")
    print("|---|---|---|---|---|")
    for name, parts in splits.items():
        for k, per_task in parts.items():
            cells = [" / ".join(f"{1000 * d[p]:.1f}" for p in SPLIT) for d in per_task]
            label = k.replace("online scratch", "").strip(", ") or f"{args.points / 1000:.0f}k points"
            print(f"| {name} | {label} | " + " | ".join(cells) + " |")
    if args.no_plot:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for ax, (name, med) in zip(axes, results.items(), strict=True):
        x = np.arange(3)
        shown = {k: v for k, v in med.items() if not k.startswith("ratio")}
        w = 0.84 / len(shown)
        for j, (k, v) in enumerate(shown.items()):
            ax.bar(x + (j - (len(shown) - 1) / 2) * w, np.array(v) * 1000, w, label=k)
        ax.set_yscale("log")
        ax.set_xticks(x, ["task 1", "task 2", "task 3\n(1-2-1: task 1)"])
        ax.set_title(name)
        ax.grid(axis="y", which="both", alpha=0.3)
    axes[0].set_ylabel("time per task [ms] (log)")
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(OUT, dpi=110)
    print(f"\nplot: {OUT.relative_to(OUT.parents[1])}")


if __name__ == "__main__":
    main()

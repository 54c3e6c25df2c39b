"""dmg-plan: plan in-hand motions between two grasps on an object cloud (online or offline DMG).

Every DMG parameter option is checked by DMGParams (the node's ranges); bad input exits 2 with the
reason. The result (--json) carries `timing_s`, the seconds of each step: read (the file), downsample
(--voxel), normals (estimated when the file has none), cloud (KD-tree, ray-casting grid), plan (gripper
model, graph, search: stats.time_s), draw, total. A cloud of millions of points spends them in normals
and cloud (2 million: 25 s and 5 s, planning 0.65 s); --voxel keeps one point per cube of that side.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np

from dmg_planner.cloud import MIN_POINTS, ObjectCloud, estimate_normals, read_cloud_arrays
from dmg_planner.exceptions import CloudError, ParameterError, PlannerError
from dmg_planner.grasp import Grasp
from dmg_planner.params import DMGParams
from dmg_planner.planner import PlanResult, gripper_for, new_dmg, plan
from dmg_planner.search import CRITERIA

EXIT_OK, EXIT_NO_PLAN, EXIT_BAD_INPUT = 0, 1, 2
LARGE_CLOUD = (
    200_000  # points: above, a note suggests --voxel (2 million: 25 s of normals, 5 s to build, 700 MB)
)
MAX_VOXEL = 0.01  # m: coarser than this leaves too few points for edges of le = 12 mm
TRUE, FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def flag(s: str):
    """A boolean option: true/false, yes/no, on/off, 1/0; any other word is left for DMGParams to refuse."""
    return True if s.lower() in TRUE else False if s.lower() in FALSE else s


def parser() -> argparse.ArgumentParser:
    """The command line, with one option per DMG parameter (checked by DMGParams, as the node's are)."""
    ap = argparse.ArgumentParser(prog="dmg-plan", description=__doc__)
    ap.add_argument("--cloud", required=True, help="object cloud: .npy (N,3|6|7), .npz, .ply or .pcd [m]")
    ap.add_argument("--initial", required=True, help="initial grasp: JSON file or inline JSON")
    ap.add_argument("--desired", required=True, help="desired grasp: JSON file or inline JSON")
    ap.add_argument("--criterion", choices=CRITERIA, default="shortest")
    ap.add_argument("--method", choices=("online", "offline"), default="online")
    ap.add_argument("--params", help="YAML file of DMG parameters (a 'preset: partial' key selects Sec. V-B)")
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ap.add_argument("--graph-png", help="draw the graph and the path into this PNG file")
    ap.add_argument(
        "--voxel",
        type=float,
        default=0.0,
        metavar="M",
        help=f"keep one point per cube of this side [m, at most {MAX_VOXEL}] before estimating normals "
        "(0: every point); for clouds of millions of points",
    )
    for f in dataclasses.fields(DMGParams):
        names = [f"--{f.name}"] + ([f"--{f.name.replace('_', '-')}"] if "_" in f.name else [])
        kind = flag if type(f.default) is bool else str  # DMGParams converts and checks the value
        ap.add_argument(
            *names,
            dest=f"p_{f.name}",
            metavar=f.name.upper(),
            type=kind,
            default=None,
            help=f"default {f.default}",
        )
    return ap


def voxel_downsample(P: np.ndarray, N, f, voxel: float):
    """One point per cube of side `voxel` [m] (the first in the file), with its normal and f."""
    if not (np.ndim(P) == 2 and np.all(np.isfinite(P))):
        return P, N, f  # ObjectCloud says what is wrong with them
    ijk = np.floor((P - P.min(axis=0)) / voxel).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    if np.prod(dims.astype(float)) < 2.0**62:  # one int64 key per cube: 10x faster than rows
        _, first = np.unique(np.ravel_multi_index(ijk.T, dims), return_index=True)
    else:
        _, first = np.unique(ijk, axis=0, return_index=True)
    keep = np.sort(first)
    return P[keep], None if N is None else np.asarray(N)[keep], None if f is None else np.asarray(f)[keep]


def timed_cloud(path: str, voxel: float, timing: dict) -> tuple[ObjectCloud, int]:
    """The cloud of a file and its point count before --voxel; each step's seconds into timing."""
    if not (math.isfinite(voxel) and 0 <= voxel <= MAX_VOXEL):
        raise ParameterError(f"--voxel {voxel:g} m must be a number in [0, {MAX_VOXEL:g}] m (0: every point)")
    t = time.perf_counter()
    P, N, f = read_cloud_arrays(path)
    n_read = len(P)
    timing["read"], t = time.perf_counter() - t, time.perf_counter()
    if voxel > 0:
        P, N, f = voxel_downsample(P, N, f, voxel)
        timing["downsample"], t = time.perf_counter() - t, time.perf_counter()
    if N is None and np.ndim(P) == 2 and len(P) >= MIN_POINTS and np.all(np.isfinite(P)):
        try:  # what ObjectCloud would do, here to time it
            N = estimate_normals(np.asarray(P, dtype=float))
        except RuntimeError as e:
            raise CloudError(f"cannot estimate normals of this cloud: {e}") from e
    timing["normals"], t = time.perf_counter() - t, time.perf_counter()
    cloud = ObjectCloud(P, N, f)
    timing["cloud"] = time.perf_counter() - t
    return cloud, n_read


def plan_online_or_offline(args, cloud: ObjectCloud, params: DMGParams, Gi: Grasp, Gd: Grasp):
    """(result, graph) of the method asked for; stats.time_s counts from the gripper model on."""
    t0 = time.perf_counter()
    gripper = gripper_for(cloud, params)
    if args.method == "online":
        dmg = new_dmg(cloud, params, gripper)
        return plan(dmg, Gi, Gd, args.criterion, t0=t0), dmg
    from dmg_planner.offline import OfflineDMG

    dmg = OfflineDMG.build(cloud, gripper, params)
    res = dmg.plan_offline(Gi, Gd, t0=t0)
    res.stats["reused"] = False
    return res, dmg


def run(argv: list[str] | None = None) -> tuple[int, dict]:
    """Parse, plan, and return (exit code, result dict with timing_s: where the seconds went)."""
    args = parser().parse_args(argv)
    t_start, timing = time.perf_counter(), {}
    try:
        params = DMGParams.from_yaml(args.params) if args.params else DMGParams()
        overrides = {k[2:]: v for k, v in vars(args).items() if k.startswith("p_") and v is not None}
        params = params.replace(**overrides)
        Gi, Gd = Grasp.parse(args.initial), Grasp.parse(args.desired)
        cloud, n_read = timed_cloud(args.cloud, args.voxel, timing)
        t = time.perf_counter()
        res, dmg = plan_online_or_offline(args, cloud, params, Gi, Gd)
        timing["plan"], t = time.perf_counter() - t, time.perf_counter()
        if args.graph_png:
            from dmg_planner.draw import draw_graph

            draw_graph(dmg, args.graph_png, res.path, motions=res.motions, grasps=(Gi, Gd))
            timing["draw"] = time.perf_counter() - t
    except (PlannerError, ValueError, OSError) as e:
        res = PlanResult(False, f"bad input: {e}")
        return EXIT_BAD_INPUT, res.to_dict()
    timing["total"] = time.perf_counter() - t_start
    out = res.to_dict()
    out["timing_s"] = {k: round(v, 4) for k, v in timing.items()}
    out["points"] = {"read": n_read, "used": len(cloud)}
    out["warnings"] = large_cloud_note(n_read, args.voxel, timing)
    return (EXIT_OK if res.success else EXIT_NO_PLAN), out


def large_cloud_note(n_read: int, voxel: float, timing: dict) -> list[str]:
    """A note when a cloud of more than LARGE_CLOUD points was used whole."""
    if n_read <= LARGE_CLOUD or voxel > 0:
        return []
    slow = timing.get("normals", 0.0) + timing["cloud"]
    return [
        f"{n_read:,} points took {slow:.1f} s to estimate normals and build the cloud (planning "
        f"{timing['plan']:.1f} s); --voxel 0.002 keeps one point per 2 mm cube"
    ]


def main(argv: list[str] | None = None) -> int:
    code, out = run(argv)
    if "--json" in (argv if argv is not None else sys.argv[1:]):
        print(json.dumps(out))
    else:
        print(out["message"], file=sys.stdout if code == EXIT_OK else sys.stderr)
        for m in out["motions"]:
            if m["type"] == "rotation":
                print(f"  rotate {m['angle']:+.3f} rad")
            else:
                f1 = ", ".join(f"{v:.4f}" for v in m["finger1"])
                f2 = ", ".join(f"{v:.4f}" for v in m["finger2"])
                print(f"  translate to finger1 ({f1}) finger2 ({f2}), push g={m['certainty']:.2f}")
        if out["stats"]:
            print(f"  stats {out['stats']}")
        if "timing_s" in out:
            times = ", ".join(f"{k} {v:.2f} s" for k, v in out["timing_s"].items())
            print(f"  time: {times} ({out['points']['read']} points read, {out['points']['used']} used)")
        for w in out.get("warnings", []):
            print(f"dmg-plan: note: {w}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())

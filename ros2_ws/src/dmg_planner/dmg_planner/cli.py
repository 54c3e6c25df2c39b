"""dmg-plan: plan in-hand motions between two grasps on an object cloud (online or offline DMG)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

from dmg_planner.cloud import load_cloud
from dmg_planner.exceptions import PlannerError
from dmg_planner.grasp import Grasp
from dmg_planner.params import DMGParams
from dmg_planner.planner import PlanResult, gripper_for, new_dmg, plan
from dmg_planner.search import CRITERIA

EXIT_OK, EXIT_NO_PLAN, EXIT_BAD_INPUT = 0, 1, 2


def parser() -> argparse.ArgumentParser:
    """The command line, with one option per DMG parameter."""
    ap = argparse.ArgumentParser(prog="dmg-plan", description=__doc__)
    ap.add_argument("--cloud", required=True, help="object cloud: .npy (N,3|6|7), .npz, .ply or .pcd [m]")
    ap.add_argument("--initial", required=True, help="initial grasp: JSON file or inline JSON")
    ap.add_argument("--desired", required=True, help="desired grasp: JSON file or inline JSON")
    ap.add_argument("--criterion", choices=CRITERIA, default="shortest")
    ap.add_argument("--method", choices=("online", "offline"), default="online")
    ap.add_argument("--params", help="YAML file of DMG parameters (a 'preset: partial' key selects Sec. V-B)")
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ap.add_argument("--graph-png", help="draw the graph and the path into this PNG file")
    for f in dataclasses.fields(DMGParams):
        names = [f"--{f.name}"] + ([f"--{f.name.replace('_', '-')}"] if "_" in f.name else [])
        kind = {bool: lambda s: s.lower() in ("1", "true", "yes", "on")}.get(type(f.default), type(f.default))
        ap.add_argument(
            *names,
            dest=f"p_{f.name}",
            metavar=f.name.upper(),
            type=kind,
            default=None,
            help=f"default {f.default}",
        )
    return ap


def run(argv: list[str] | None = None) -> tuple[int, dict]:
    """Parse, plan, and return (exit code, result dict)."""
    args = parser().parse_args(argv)
    try:
        params = DMGParams.from_yaml(args.params) if args.params else DMGParams()
        overrides = {k[2:]: v for k, v in vars(args).items() if k.startswith("p_") and v is not None}
        params = params.replace(**overrides)
        cloud = load_cloud(args.cloud)
        Gi, Gd = Grasp.parse(args.initial), Grasp.parse(args.desired)
        t0 = time.perf_counter()
        gripper = gripper_for(cloud, params)
        if args.method == "online":
            dmg = new_dmg(cloud, params, gripper)
            res = plan(dmg, Gi, Gd, args.criterion, t0=t0)
        else:
            from dmg_planner.offline import OfflineDMG

            dmg = OfflineDMG.build(cloud, gripper, params)
            res = dmg.plan_offline(Gi, Gd, t0=t0)
            res.stats["reused"] = False
        if args.graph_png:
            from dmg_planner.draw import draw_graph

            draw_graph(dmg, args.graph_png, res.path)
    except (PlannerError, ValueError, OSError) as e:
        res = PlanResult(False, f"bad input: {e}")
        return EXIT_BAD_INPUT, res.to_dict()
    return (EXIT_OK if res.success else EXIT_NO_PLAN), res.to_dict()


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
    return code


if __name__ == "__main__":
    sys.exit(main())

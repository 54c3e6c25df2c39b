"""The demo's success over several runs: scripts/demo.py --seed S for S = 0 .. N-1, one after the other.

    nice .venv/bin/python bench/bench_demo.py --runs 10 [--json] [--update-from-views]

Each run is the whole mission across processes (sim_node, perception_node, planner_node,
executor_node; scripts/demo.py) with its own slip and image-noise seed; its out/demo/result.json is
collected (success from the sim's truth: the desired grasp within 0.3 cm and 3 %) and kept as
out/bench/demo/seed_S.json. Printed: one line per run (a failed run's executor message under it), how
many succeeded, how many executed a plan at all, the errors and the wall time. The last line is one
JSON object with --json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from dmg_executor.tag import DEFAULT_REFINE, REFINEMENTS

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "out" / "demo" / "result.json"
RUNS = ROOT / "out" / "bench" / "demo"  # every run's result.json, by seed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument(
        "--seeds", help="comma-separated seeds to run instead of 0 .. runs-1 (a failed run again)"
    )
    ap.add_argument("--timeout", type=float, default=900.0, help="per run [s]")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--update-from-views", action="store_true", help="scripts/demo.py's flag of that name")
    ap.add_argument(
        "--tag-refine", default=DEFAULT_REFINE, choices=list(REFINEMENTS), help="scripts/demo.py's"
    )
    args = ap.parse_args()
    seeds = [int(x) for x in args.seeds.split(",")] if args.seeds else list(range(args.runs))
    rows = []
    for seed in seeds:
        RESULT.unlink(missing_ok=True)
        t0 = time.perf_counter()
        try:
            subprocess.run(
                [sys.executable, str(ROOT / "scripts" / "demo.py"), "--seed", str(seed), "--no-bag"]
                + (["--update-from-views"] if args.update_from_views else [])
                + ["--tag-refine", args.tag_refine],
                cwd=ROOT, timeout=args.timeout, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False,
            )  # fmt: skip
            r = (
                json.loads(RESULT.read_text())
                if RESULT.exists()
                else {"success": False, "why": "no result.json"}
            )
        except subprocess.TimeoutExpired:
            r = {"success": False, "why": f"timed out after {args.timeout:.0f} s"}
        r["seed"], r["run_s"] = seed, time.perf_counter() - t0
        rows.append(r)
        RUNS.mkdir(parents=True, exist_ok=True)
        (RUNS / f"seed_{seed}.json").write_text(json.dumps(r, indent=1))
        v = lambda k, r=r: float("nan") if r.get(k) is None else r[k]  # noqa: E731 (absent or not measured)
        print(
            f"run {len(rows)}/{len(seeds)} (seed {seed}): success={r.get('success')} motions={r.get('motions')} "
            f"err_p {v('err_p_cm'):.2f} cm, err_o {v('err_o_pct'):.2f} % "
            f"(tag: {v('err_p_cm_tag'):.2f} cm, {v('err_o_pct_tag'):.2f} %), "
            f"clouds tried {r.get('clouds_tried')}, wall {v('wall_s'):.0f} s",
            flush=True,
        )
        if not r.get("success"):
            print(f"    {r.get('executor_message') or r.get('why', '')}", flush=True)
    executed = [r for r in rows if r.get("motions")]
    out = dict(
        runs=len(rows), success=sum(bool(r.get("success")) for r in rows), executed=len(executed),
        err_p_cm_median=float(np.median([r["err_p_cm"] for r in executed])) if executed else None,
        err_o_pct_median=float(np.median([r["err_o_pct"] for r in executed])) if executed else None,
        wall_s_median=float(np.median([r["wall_s"] for r in rows if "wall_s" in r])) if rows else None,
    )  # fmt: skip
    print(json.dumps(out) if args.json else out)


if __name__ == "__main__":
    main()

"""What the planner builds and plans on the speed benchmark's tasks, to check that a speed-up changes none of it.

    nice .venv/bin/python bench/planner_fingerprint.py --out out/fingerprint_before.json
    nice .venv/bin/python bench/planner_fingerprint.py --against out/fingerprint_before.json

The tasks are bench_planner_speed.py warm's (Table I's objects and the peer shapes, the same --n,
--peer-n, --points and --seed), each planned from scratch as there, then each solved Table I task
again on a working copy of its graph (the replan). Per task: the grasps, the outcome, the graph's
node, edge and component counts, iterations and expansions, a digest of the graph (node contacts
rounded to 1e-9 m, their Theta, the edges with their push points) and the plan's motions (every
number). --against compares with an earlier dump: the counts and digests must be equal, the
motions' numbers equal to within 1e-9 (the largest difference is printed).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
from bench_planner_speed import benchmark_tasks, scratch

from dmg_planner.exceptions import PlannerError
from dmg_planner.gripper import GripperModel
from dmg_planner.planner import plan, working_copy

TOL = 1e-9  # [m, rad]: motions may differ by float rounding below this


def graph_digest(dmg) -> str:
    """sha1 of the nodes (p rounded to 1e-9 m, Theta, opposite) and the edges (a, b, push point)."""
    h = hashlib.sha1()
    for n in dmg.nodes:
        h.update(np.round(n.p, 9).tobytes() + np.packbits(n.Theta).tobytes() + str(n.opposite).encode())
    for (a, b), e in sorted(dmg.edges.items()):
        h.update(f"{a},{b},{e.pp};".encode())
    return h.hexdigest()


def motions_of(r) -> list[dict]:
    return [m.to_dict() for m in r.motions]


def record(T, r: dict, motions: list[dict]) -> dict:
    dmg = r["dmg"]
    return {
        "Gi": T.Gi.to_dict(),
        "Gd": T.Gd.to_dict(),
        "success": bool(r["success"]),
        **{k: int(r[k]) for k in ("nodes", "edges", "components", "iterations", "expansions")},
        "graph": graph_digest(dmg),
        "motions": motions,
    }


def fingerprint(args) -> list[dict]:
    gripper = GripperModel.from_config()
    out = []
    for name, tasks in benchmark_tasks(args, gripper):
        for i, T in enumerate(tasks):
            entry = {"object": name, "task": i}
            try:
                r = scratch(T, gripper)
            except PlannerError as e:
                out.append(entry | {"refused": str(e)})
                continue
            result = r.pop("result")
            out.append(entry | record(T, r, motions_of(result)))
            if r["success"] and not name.startswith("peer"):  # the replan, as bench_planner_speed's
                again = plan(working_copy(r["dmg"]), T.Gi, T.Gd)
                out.append(entry | {"replan": True, "success": again.success, "motions": motions_of(again)})
        print(name, file=sys.stderr)
    return out


def numbers(x):
    """The numbers of a nested JSON value, in order, and its shape with them replaced by 0."""
    if isinstance(x, dict):
        pairs = [(k, numbers(v)) for k, v in sorted(x.items())]
        return [n for _, (ns, _) in pairs for n in ns], {k: s for k, (_, s) in pairs}
    if isinstance(x, list):
        parts = [numbers(v) for v in x]
        return [n for ns, _ in parts for n in ns], [s for _, s in parts]
    if isinstance(x, float):
        return [x], 0
    return [], x


def compare(new: list[dict], old: list[dict]) -> int:
    """Print every difference; the number of entries that differ beyond TOL."""
    if len(new) != len(old):
        print(f"{len(new)} entries, {len(old)} before")
        return max(1, abs(len(new) - len(old)))
    bad, worst = 0, 0.0
    for a, b in zip(new, old, strict=True):
        na, sa = numbers(a)
        nb, sb = numbers(b)
        diff = float(np.max(np.abs(np.subtract(na, nb)))) if sa == sb and na else 0.0
        if sa != sb or diff > TOL:
            bad += 1
            keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
            print(f"differs: {a['object']} task {a['task']}{' (replan)' if 'replan' in a else ''}: {keys}")
        worst = max(worst, diff)
    same = sum(a == b for a, b in zip(new, old, strict=True))
    print(
        f"{len(new)} entries: {same} identical, {bad} differ beyond {TOL:g}; largest difference {worst:.3g}"
    )
    return bad


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=15, help="Table I tasks per object")
    ap.add_argument("--peer-n", type=int, default=10, help="tasks per peer shape")
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="write the fingerprint here (JSON)")
    ap.add_argument("--against", type=Path, help="compare with this earlier fingerprint")
    args = ap.parse_args()
    fp = fingerprint(args)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(fp, indent=1))
    if args.against:
        sys.exit(1 if compare(fp, json.loads(args.against.read_text())) else 0)


if __name__ == "__main__":
    main()

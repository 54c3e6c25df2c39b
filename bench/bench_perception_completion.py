"""Benchmark of shape completion on held-out family members seen as noisy partial views.

    nice .venv/bin/python bench/bench_perception_completion.py [--per-class 10] [--seed 5000]
        [--weights FILE] [--variants full,encoder,nopose,nopose-encoder,truepose] [--classes hammer,...]
        [--set NAME=VALUE ...]   (a completion setting, e.g. --set iterations=20 --set lr_z=0.02)
        [--oracle]   (also: what a perfect hidden side would score, and the target per class)

For each class, random instances from a seed the training never used, one rendered noisy partial
view each (Kinect v2 model at 0.6 to 1.1 m, possibly a finger-sized hole), turned into a random
orientation (completion must find the pose). Reported: Chamfer distance (symmetric mean
nearest-neighbour, not squared) of Po, and of Pv alone, to a dense sample of the true surface,
in mm and relative to each of the object's three dimensions (largest first); the same for four
variants of the method; time per cloud.

--oracle adds two diagnostics that no method can beat with this view and this many points: Po's own
visible side with the true hidden side (true surface samples farther than visible_gap from it, as
many as Pr has), and true surface samples alone (as many as Po has); and the issue's target per
class, half the paper's 0.78 / 2 / 7.8 % of the three dimensions, as the largest Chamfer in mm that
meets all three.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from dmg_perception.completion import ShapeCompleter, settings_with
from dmg_perception.exceptions import WeightsError
from dmg_perception.geometry import chamfer
from dmg_perception.views import HALF_PAPER, half_paper_target, held_out_view, perfect_hidden_side

PERFECT_HIDDEN = "perfect hidden side (diagnostic)"
TRUE_SAMPLES = "true surface samples only (diagnostic)"
ALL_VARIANTS = {  # key: (column title, overrides of the completion settings)
    "full": ("full (pose search + latent opt.)", dict()),
    "encoder": ("encoder only (pose search, no latent opt.)", dict(iterations=0)),
    "nopose": ("no pose search (latent opt.)", dict(pose_search=False)),
    "nopose-encoder": ("no pose search, encoder only", dict(pose_search=False, iterations=0)),
    # a diagnostic, not a method: Pv given in the shape's own orientation (what a perfect eq. (2) finds)
    "truepose": ("true orientation given (latent opt.)", dict(pose_search=False)),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--per-class", type=int, default=10)
    p.add_argument("--seed", type=int, default=5000)
    p.add_argument("--weights", help="shape prior weights (default: the shipped ones)")
    p.add_argument(
        "--variants",
        default="full,encoder,nopose,nopose-encoder",
        help="comma-separated subset of: " + ", ".join(ALL_VARIANTS),
    )
    p.add_argument("--classes", help="comma-separated subset of the classes (default: all the prior knows)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a completion setting, e.g. --set iterations=15 --set lr_z=0.03",
    )
    p.add_argument(
        "--oracle",
        action="store_true",
        help="add Po's visible side with the true hidden side, and true samples alone, as columns",
    )
    p.add_argument("--threads", type=int, default=2)
    p.add_argument(
        "--truth-points",
        type=int,
        default=200000,
        help="samples of the true surface (few of them add their own spacing to the Chamfer distance)",
    )
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    try:
        settings = settings_with(a.set)
    except ValueError as e:
        p.error(str(e))
    unknown = set(a.variants.split(",")) - set(ALL_VARIANTS)
    if unknown:
        p.error(f"unknown variants {sorted(unknown)}; known: {', '.join(ALL_VARIANTS)}")
    chosen = {ALL_VARIANTS[k][0]: ALL_VARIANTS[k][1] for k in a.variants.split(",")}
    full = ALL_VARIANTS["full"][0]
    if a.oracle and full not in chosen:
        p.error("--oracle needs the variant full (its Po's visible side and Pr count)")
    try:
        completer = ShapeCompleter(weights=a.weights, settings=settings)
    except WeightsError as e:
        p.error(str(e))
    first_call = completer.warm_up()  # torch's one-time set-up, paid once per process (the node: at start)
    classes = a.classes.split(",") if a.classes else list(completer.classes)
    rng = np.random.default_rng(a.seed)
    columns = [*chosen, *((PERFECT_HIDDEN, TRUE_SAMPLES) if a.oracle else ())]
    rows = {v: {c: [] for c in classes} for v in columns}
    partial_rows = {c: [] for c in classes}
    times = {v: [] for v in chosen}
    sizes = {c: [] for c in classes}
    for c in classes:
        for _ in range(a.per_class):
            shape, Pv, truth, R = held_out_view(c, rng, a.truth_points)
            dims = np.sort(shape.extent())[::-1]
            sizes[c].append(dims)
            partial_rows[c].append(chamfer(Pv, truth))
            for v, kw in chosen.items():
                # truepose: back into the shape's own frame, x_shape = R^T x
                P, T = (Pv @ R, truth @ R) if v == ALL_VARIANTS["truepose"][0] else (Pv, truth)
                t0 = time.perf_counter()
                out = completer.complete(P, c, **kw)
                times[v].append(time.perf_counter() - t0)
                rows[v][c].append(chamfer(out.Po, T))
                if a.oracle and v == full:
                    draw = np.random.default_rng(len(rows[v][c]))
                    perfect = perfect_hidden_side(out.Pv, len(out.Pr), truth, settings.visible_gap, draw)
                    rows[PERFECT_HIDDEN][c].append(chamfer(perfect, truth))
                    samples = truth[draw.choice(len(truth), len(out.Po), replace=False)]
                    rows[TRUE_SAMPLES][c].append(chamfer(samples, truth))
    dims = {c: np.mean(sizes[c], axis=0) for c in classes}

    def fmt(values: list[float], c: str) -> str:
        m = float(np.mean(values))
        rel = " / ".join(f"{100 * m / d:.2f}" for d in dims[c])
        return f"{1000 * m:.2f} mm ({rel} %)"

    print(f"weights {a.weights or 'shipped'}, {settings}")
    print(f"held-out instances per class: {a.per_class}, seed {a.seed}\n")
    target = " | target (half the paper)" if a.oracle else ""
    print("| class | mean dims (cm) | Pv alone | " + " | ".join(columns) + target + " |")
    print("|---|---|---|" + "---|" * (len(columns) + bool(target)))
    for c in classes:
        d = " x ".join(f"{100 * x:.1f}" for x in dims[c])
        t = f" | {1000 * half_paper_target(dims[c]):.2f} mm" if a.oracle else ""
        print(
            f"| {c} | {d} | {fmt(partial_rows[c], c)} | "
            + " | ".join(fmt(rows[v][c], c) for v in columns)
            + t
            + " |"
        )
    all_rel = {v: np.mean([np.mean(rows[v][c]) / dims[c] for c in classes], axis=0) for v in columns}
    pv_rel = np.mean([np.mean(partial_rows[c]) / dims[c] for c in classes], axis=0)
    print("| mean over classes (relative) | | " + " / ".join(f"{100 * x:.2f}" for x in pv_rel) + " % | "
          + " | ".join(" / ".join(f"{100 * x:.2f}" for x in all_rel[v]) + " %" for v in columns)
          + (" | " + " / ".join(f"{100 * x:.2f}" for x in HALF_PAPER) + " %" if a.oracle else "") + " |")  # fmt: skip
    enc = ALL_VARIANTS["encoder"][0]
    if full in chosen and enc in chosen:  # per instance, not on average
        wins = {c: int(np.sum(np.array(rows[full][c]) < np.array(rows[enc][c]))) for c in classes}
        print("\nfull better than encoder only, per instance: "
              + ", ".join(f"{c} {wins[c]} of {a.per_class}" for c in classes))  # fmt: skip
    print(f"\nfirst completion in the process (warm-up, not counted below): {first_call:.3f} s")
    print("\n| variant | time per cloud, median (max) |\n|---|---|")
    for v in chosen:
        print(f"| {v} | {np.median(times[v]):.3f} s ({np.max(times[v]):.3f} s) |")


if __name__ == "__main__":
    main()

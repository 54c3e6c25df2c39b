"""Pictures of shape completion for docs/: completed held-out shapes, and the error per class.

    .venv/bin/python scripts/draw_completion.py [--seed 5000] [--per-class 5] [--out docs]

completion.png: for one held-out instance of each family, the noisy partial view Pv as the
completion gets it (random orientation) and the completed cloud Po (Pv blue, Pr orange) over the
true surface (grey), both in the object frame. completion_errors.png: Chamfer distance to the true
surface of Pv alone, the encoder alone, the full completion and (a diagnostic) the full
completion's visible side with the true hidden side, per family, over `per-class` instances (the
same protocol as bench/bench_perception_completion.py --oracle), with the issue's target (half the
paper's figures) as a line.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from dmg_perception.completion import ShapeCompleter
from dmg_perception.geometry import chamfer
from dmg_perception.views import half_paper_target, held_out_view, perfect_hidden_side


def scatter(ax, clouds, title: str) -> None:
    """Point clouds (points, colour, size) on equal axes, seen from above the cloud's thin side."""
    P = np.concatenate([c for c, _, _ in clouds])
    centre, r = (P.max(0) + P.min(0)) / 2, (P.max(0) - P.min(0)).max() / 2
    for points, colour, size in clouds:
        ax.scatter(*points.T, s=size, c=colour, depthshade=False, linewidths=0)
    ax.set(xlim=(centre[0] - r, centre[0] + r), ylim=(centre[1] - r, centre[1] + r))
    ax.set(zlim=(centre[2] - r, centre[2] + r), xticks=[], yticks=[], zticks=[])
    ax.set_box_aspect((1, 1, 1))
    ax.set_title(title, fontsize=9)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=5000)
    p.add_argument("--per-class", type=int, default=5)
    p.add_argument("--out", default="docs")
    a = p.parse_args()
    completer = ShapeCompleter()
    classes = list(completer.classes)
    rng = np.random.default_rng(a.seed)
    errors = {c: [] for c in classes}
    sizes = {c: [] for c in classes}
    shown = {}
    for c, i in tqdm([(c, i) for c in classes for i in range(a.per_class)], desc="instances", mininterval=2):
        shape, Pv, truth, _ = held_out_view(c, rng, 200000)
        full, encoder = completer.complete(Pv, c), completer.complete(Pv, c, iterations=0)
        perfect = perfect_hidden_side(
            full.Pv, len(full.Pr), truth, completer.settings.visible_gap, np.random.default_rng(i)
        )
        errors[c].append(
            [chamfer(Pv, truth), chamfer(encoder.Po, truth), chamfer(full.Po, truth), chamfer(perfect, truth)]
        )
        sizes[c].append(np.sort(shape.extent())[::-1])
        if i == 0:
            shown[c] = (full, truth, errors[c][-1][2])
    fig = plt.figure(figsize=(10, 2.6 * len(classes)))
    for row, c in enumerate(classes):
        full, truth, err = shown[c]
        sub = truth[:: max(1, len(truth) // 6000)]
        ax = fig.add_subplot(len(classes), 2, 2 * row + 1, projection="3d")
        measured = full.Po[: full.n_measured]  # Pv row for row (moved onto its MLS fit)
        scatter(ax, [(measured, "tab:blue", 0.6)], f"{c}: partial view Pv ({full.n_measured} points)")
        ax = fig.add_subplot(len(classes), 2, 2 * row + 2, projection="3d")
        scatter(
            ax,
            [(sub, "0.85", 0.3), (full.Pr, "tab:orange", 0.3), (full.Pv, "tab:blue", 0.6)],
            f"Po: Pv resampled ({full.n_visible}) + Pr ({len(full.Pr)}), Chamfer {1000 * err:.2f} mm",
        )
    fig.tight_layout()
    out = Path(a.out)
    fig.savefig(out / "completion.png", dpi=90)
    plt.close(fig)
    mean = np.array([np.mean(errors[c], axis=0) for c in classes]) * 1000
    target = [1000 * half_paper_target(np.mean(sizes[c], axis=0)) for c in classes]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    w = 0.2
    bars = [
        ("Pv alone", "0.6"),
        ("encoder only", "tab:green"),
        ("full: (2) + (1)", "tab:orange"),
        ("its Pv + the true hidden side", "tab:purple"),
    ]
    for k, (label, colour) in enumerate(bars):
        ax.bar(np.arange(len(classes)) + (k - 1.5) * w, mean[:, k], w, label=label, color=colour)
    for i, t in enumerate(target):
        ax.hlines(
            t,
            i - 2 * w,
            i + 2 * w,
            colors="k",
            linestyles="--",
            label="target (half the paper)" if i == 0 else None,
        )
    ax.set_xticks(np.arange(len(classes)), classes)
    ax.set(
        ylabel="Chamfer to the true surface (mm)",
        title=f"held-out instances, {a.per_class} per class, seed {a.seed}",
    )
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "completion_errors.png", dpi=100)
    print(f"wrote {out / 'completion.png'} and {out / 'completion_errors.png'}")


if __name__ == "__main__":
    main()

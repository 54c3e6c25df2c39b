"""Is the hidden side of a hammer's handle decoded too thin? Free views, no robot, no bag.

    nice .venv/bin/python bench/bench_handle_radius.py [--views 12] [--seed 11] [--weights shipped|FILE ...]

For the YCB hammer stand-in and for random members of the hammer family, `views` noisy partial
views in random orientations (as in bench_perception_completion.py) are completed, Po is brought
back into the shape's own frame, and every point of Po over the handle's middle (3 cm away from
its end and from the head) is given its radial error, its distance from the handle's axis minus
the handle's radius (- inside). Reported: the median over the views of each view's median, for
the reconstructed points Pr (the hidden side) and the visible ones. The fingers hold the handle
there: bench_bag_plans.py shows that a hidden side a few millimetres inside stops the demo's task
planning; this is the decoder's error seen without the robot (it does not predict the held frames:
docs/BENCHMARKS.md). Several --weights compare models.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from dmg_perception.completion import ShapeCompleter
from dmg_perception.exceptions import WeightsError
from dmg_perception.shapes import random_shape, ycb_shape
from dmg_perception.views import partial_view


def handle_errors(completer: ShapeCompleter, shape, rng: np.random.Generator) -> tuple[float, float]:
    """Median radial error (m, - inside) of Pr and of the visible points over the handle's middle."""
    R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    out = completer.complete(partial_view(shape, rng) @ R.T, "hammer")
    P = out.Po @ R  # back into the shape frame: the handle's axis is x, through the origin
    p = shape.params
    start = -p["handle_length"] / 2  # where make_hammer's handle begins (its axis is x)
    end = p["handle_length"] / 2 - p["head_width"]  # where the head begins
    middle = (P[:, 0] > start + 0.03) & (P[:, 0] < end - 0.03)
    error = np.hypot(P[:, 1], P[:, 2]) - p["handle_radius"]
    visible = np.arange(len(P)) < out.n_visible
    return float(np.median(error[middle & ~visible])), float(np.median(error[middle & visible]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--views", type=int, default=12)
    p.add_argument("--seed", type=int, default=11)
    p.add_argument(
        "--weights", nargs="+", default=["shipped"], help="shape prior weights, one or more ('shipped': ours)"
    )
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    try:  # all of them first: a wrong path is a usage error before any work
        completers = {w: ShapeCompleter(weights=None if w == "shipped" else w) for w in a.weights}
    except WeightsError as e:
        p.error(str(e))
    print("| weights | hammers | Pr over the handle, radial error | visible points |\n|---|---|---|---|")
    for weights, completer in completers.items():
        completer.warm_up()
        for which in ("YCB stand-in", "family"):
            rng = np.random.default_rng(a.seed)
            rows = []
            for _ in tqdm(range(a.views), desc=f"{weights}, {which}", mininterval=2):
                shape = ycb_shape("hammer") if which == "YCB stand-in" else random_shape("hammer", rng)
                rows.append(handle_errors(completer, shape, rng))
            pr, pv = 1000 * np.median(rows, axis=0)
            print(f"| {weights} | {which} | {pr:+.2f} mm | {pv:+.2f} mm |", flush=True)


if __name__ == "__main__":
    main()

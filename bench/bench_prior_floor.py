"""How well could the shape prior's decoder represent the held-out shapes at all?

    nice .venv/bin/python bench/bench_prior_floor.py [--per-class 5] [--seed 5000] [--steps 300] [--weights FILE]

For each held-out instance (one noisy partial view in a random orientation, as in
bench_perception_completion.py) the completion's decoded cloud dec(z*) is compared with the true
surface; then z and the pose are fitted to the true surface itself (symmetric Chamfer, Adam), which
no completion can beat: the decoder's own floor. Reported per class, in mm: accuracy (decoded to
truth), completeness (truth to decoded) and their mean (the Chamfer distance), for the
completion's dec(z*), for the fit to the truth, and for Po.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from tqdm import tqdm

from dmg_perception.completion import ShapeCompleter
from dmg_perception.exceptions import WeightsError
from dmg_perception.geometry import chamfer_t, nn_distances, rodrigues
from dmg_perception.shape_prior import grid_uv
from dmg_perception.views import held_out_view


def acc_comp(A: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Mean distance A -> truth and truth -> A."""
    return float(nn_distances(A, truth).mean()), float(nn_distances(truth, A).mean())


def fit_to_truth(completer: ShapeCompleter, z0: np.ndarray, cls: str, truth_prior: np.ndarray, steps: int):
    """dec(z) fitted to the true surface (in the prior's frame) over z, a rotation and a translation."""
    m = completer.model
    onehot = m.onehot(cls)
    X = torch.as_tensor(
        truth_prior[np.random.default_rng(0).choice(len(truth_prior), 2048)], dtype=torch.float32
    )
    z = torch.as_tensor(z0[None], dtype=torch.float32).clone().requires_grad_(True)
    omega = torch.zeros(3, requires_grad=True)
    t = torch.zeros(3, requires_grad=True)
    opt = torch.optim.Adam([{"params": [z], "lr": 0.02}, {"params": [omega, t], "lr": 0.002}])
    uv = grid_uv(3)
    for _ in range(steps):
        _, fine = m.decode(z, onehot, uv)
        loss = chamfer_t((X @ rodrigues(omega).T + t)[None], fine).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        _, dense = m.decode(z, onehot, grid_uv(completer.settings.dense_grid))
        R = rodrigues(omega)
        return ((dense[0] - t) @ R).numpy()  # back into the frame of truth_prior


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--per-class", type=int, default=5)
    p.add_argument("--seed", type=int, default=5000)
    p.add_argument("--steps", type=int, default=300, help="Adam steps of the fit to the true surface")
    p.add_argument("--classes", help="comma-separated subset (default: all the prior knows)")
    p.add_argument("--truth-points", type=int, default=200000)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--weights", help="shape prior weights (default: the shipped ones)")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    try:
        completer = ShapeCompleter(weights=a.weights)
    except WeightsError as e:
        p.error(str(e))
    completer.model.requires_grad_(False)
    classes = a.classes.split(",") if a.classes else list(completer.classes)
    rng = np.random.default_rng(a.seed)
    rows = {c: [] for c in classes}
    jobs = [(c, i) for c in classes for i in range(a.per_class)]
    for c, _ in tqdm(jobs, desc="instances", mininterval=2):
        shape, Pv, truth, _ = held_out_view(c, rng, a.truth_points)
        out = completer.complete(Pv, c)
        T = np.linalg.inv(out.object_T_prior)  # object -> prior frame
        truth_prior = truth @ T[:3, :3].T + T[:3, 3]
        floor = fit_to_truth(completer, out.z, c, truth_prior, a.steps)
        rows[c].append(
            [*acc_comp(out.decoded, truth), *acc_comp(floor, truth_prior), *acc_comp(out.Po, truth)]
        )
    print(
        f"held-out instances per class: {a.per_class}, seed {a.seed}; fit to the truth: {a.steps} Adam steps\n"
    )
    print("| class | dec(z*) of completion: acc / comp / Chamfer | decoder fitted to the truth | Po |")
    print("|---|---|---|---|")
    for c in classes:
        m = 1000 * np.mean(rows[c], axis=0)
        cells = [f"{m[i]:.2f} / {m[i + 1]:.2f} / {(m[i] + m[i + 1]) / 2:.2f}" for i in (0, 2, 4)]
        print(f"| {c} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

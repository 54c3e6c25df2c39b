"""A training smoke run: a few steps lower the loss and the held-out Chamfer; checkpoints resume.

Planted bugs each check catches: the saved shape_prior.pt kept from before training (or no
optimiser step): the held-out check; `resume` ignored (a fresh run of 45 steps), or the history
resumed but not the model: the resume checks.
"""

import numpy as np
import torch

from dmg_perception.dataset import ShapeSet
from dmg_perception.shape_prior import PriorConfig, ShapePrior
from dmg_perception.train_shape_prior import Settings, evaluate, train


def held_out_chamfer(model: ShapePrior, data: ShapeSet, s: Settings) -> float:
    """evaluate() with the same random (u, v) patch samples for every model compared."""
    torch.manual_seed(123)
    return evaluate(model, data, s)


def test_a_few_steps_lower_the_loss_and_the_held_out_chamfer_and_training_resumes(tmp_path):
    s = Settings(
        out=str(tmp_path),
        classes=("hammer", "spoon"),
        train_shapes=4,
        train_views=2,
        val_shapes=2,
        val_views=1,
        n_in=128,
        n_gt=256,
        batch=8,
        steps=40,
        lr=2e-3,
        eval_every=20,
    )
    h = train(s, progress=False)
    assert np.mean(h["loss"][-5:]) < 0.8 * np.mean(h["loss"][:5])
    assert [step for step, _ in h["val_chamfer"]] == [20, 40]
    assert h["best_val_chamfer"] == min(v for _, v in h["val_chamfer"])
    assert (tmp_path / "checkpoint.pt").exists()
    assert (tmp_path / "training.png").stat().st_size > 10000  # the curves, drawn
    model = ShapePrior.load(tmp_path / "shape_prior.pt")
    assert model.cfg.classes == ("hammer", "spoon")
    # the saved model beats the network it started from on the held-out shapes
    (val_file,) = tmp_path.glob("val_*.npz")
    val = ShapeSet.load(val_file)
    torch.manual_seed(s.seed)  # train() draws its initial weights after this seed
    cfg = PriorConfig(
        classes=s.classes, n_coarse=s.n_coarse, patch=s.patch, dec_hidden=(s.dec_width, 2 * s.dec_width)
    )
    untrained = ShapePrior(cfg)
    trained_mm, untrained_mm = (
        1000 * held_out_chamfer(model, val, s),
        1000 * held_out_chamfer(untrained, val, s),
    )
    assert trained_mm < 0.8 * untrained_mm, (trained_mm, untrained_mm)

    h2 = train(Settings(**{**s.__dict__, "steps": 45}), progress=False, resume=True)  # resumes at step 40
    assert len(h2["loss"]) == 45
    assert h2["loss"][:40] == h["loss"] and h2["val_chamfer"][:2] == h["val_chamfer"]  # its history goes on
    # ... from the trained weights: the 5 new steps are as low as the last ones, not a fresh network's
    assert np.mean(h2["loss"][40:]) < 0.8 * np.mean(h["loss"][:5])

"""A training smoke run: a few steps on a tiny set lower the loss, checkpoints and weights are written."""

import numpy as np

from dmg_perception.shape_prior import ShapePrior
from dmg_perception.train_shape_prior import Settings, train


def test_a_few_steps_lower_the_loss(tmp_path):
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
    assert (
        h["val_chamfer"][-1][1] < h["val_chamfer"][0][1]
        or h["best_val_chamfer"] < h["val_chamfer"][0][1] + 1e-9
    )
    assert (tmp_path / "checkpoint.pt").exists()
    assert (tmp_path / "training.png").stat().st_size > 10000  # the curves, drawn
    model = ShapePrior.load(tmp_path / "shape_prior.pt")
    assert model.cfg.classes == ("hammer", "spoon")
    h2 = train(Settings(**{**s.__dict__, "steps": 45}), progress=False, resume=True)  # resumes at step 40
    assert len(h2["loss"]) == 45

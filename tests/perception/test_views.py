"""Partial views for training and benchmarks: what the gripper hides, and the perfect-prior diagnostic."""

import numpy as np

from dmg_perception.geometry import chamfer, nn_distances, pca_axes
from dmg_perception.shapes import ycb_shape
from dmg_perception.views import partial_view, perfect_hidden_side


def _largest_gap_along_main_axis(P: np.ndarray) -> float:
    c, axes = pca_axes(P)
    return float(np.diff(np.sort((P - c) @ axes[0])).max())


def test_gripper_gap_hides_a_slab_across_the_handle():
    hammer = ycb_shape("hammer")
    whole = partial_view(hammer, np.random.default_rng(3), occlude=0.0)
    held = partial_view(hammer, np.random.default_rng(3), occlude=0.0, gripper_gap=1.0)
    assert _largest_gap_along_main_axis(whole) < 0.01
    assert _largest_gap_along_main_axis(held) > 0.035
    assert len(held) < len(whole)


def test_perfect_hidden_side_adds_only_true_points_away_from_the_view():
    hammer = ycb_shape("hammer")
    rng = np.random.default_rng(4)
    view = partial_view(hammer, rng, occlude=0.0)
    truth, _ = hammer.sample_surface(50000, rng)
    perfect = perfect_hidden_side(view, 3000, truth, 0.003, rng)
    hidden = perfect[len(view) :]
    assert np.array_equal(perfect[: len(view)], view) and len(hidden) == 3000
    assert nn_distances(hidden, truth).max() == 0.0  # samples of the truth itself
    assert nn_distances(hidden, view).min() > 0.003
    assert chamfer(perfect, truth) < 0.5 * chamfer(view, truth)

"""Partial views for training and benchmarks: what the gripper hides."""

import numpy as np

from dmg_perception.geometry import pca_axes
from dmg_perception.shapes import ycb_shape
from dmg_perception.views import partial_view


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

"""Geometry helpers: Rodrigues' formula, the PCA candidate rotations, Chamfer distances, outward normals."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dmg_perception.exceptions import CloudError
from dmg_perception.geometry import (
    axis_rotations,
    chamfer,
    chamfer_t,
    check_cloud,
    mls_resample,
    nn_distances,
    outward_normals,
    pca_axes,
    rodrigues,
)
from dmg_perception.shapes import ycb_shape


def test_rodrigues_matches_scipy_and_is_smooth_at_zero():
    for w in ([0.3, -1.2, 0.5], [1e-9, 0, 0], [0, 0, 3.0]):
        R = rodrigues(torch.tensor(w, dtype=torch.float64)).numpy()
        assert np.allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-7)
    omega = torch.zeros(3, requires_grad=True)
    rodrigues(omega)[0, 1].backward()
    assert torch.isfinite(omega.grad).all() and abs(float(omega.grad[2]) + 1) < 1e-6


def test_axis_rotations_are_the_24_proper_ones():
    _, axes = pca_axes(np.random.default_rng(0).normal(size=(500, 3)) * [3, 2, 1])
    Rs = axis_rotations(axes)
    assert len(Rs) == 24
    assert all(abs(np.linalg.det(R) - 1) < 1e-9 and np.allclose(R @ R.T, np.eye(3)) for R in Rs)
    assert len({tuple(np.round(R, 6).ravel()) for R in Rs}) == 24


def test_chamfer_torch_equals_numpy_and_is_zero_on_itself():
    rng = np.random.default_rng(1)
    A, B = rng.normal(size=(300, 3)), rng.normal(size=(200, 3))
    assert chamfer(A, A) == 0
    t = chamfer_t(torch.tensor(A[None]), torch.tensor(B[None]))
    assert abs(float(t) - chamfer(A, B)) < 1e-9


def test_check_cloud_rejects_bad_input():
    with pytest.raises(CloudError):
        check_cloud(np.zeros((0, 3)))
    with pytest.raises(CloudError):
        check_cloud(np.full((10, 3), np.nan))
    with pytest.raises(CloudError):
        check_cloud(np.zeros((10, 2)))
    assert len(check_cloud(np.r_[np.zeros((4, 3)), np.full((1, 3), np.inf)])) == 4


@pytest.mark.parametrize("name", ["hammer", "spoon", "gelatin_box"])
def test_outward_normals_point_out_of_the_solid(name):
    shape = ycb_shape(name)
    P, n_true = shape.sample_surface(6000, rng=0)
    n = outward_normals(P)
    agree = np.einsum("ij,ij->i", n, n_true) > 0
    assert agree.mean() > 0.9
    assert np.allclose(np.linalg.norm(n, axis=1), 1)


def test_mls_resample_denoises_a_curved_scan_and_fills_between_its_points():
    """A noisy grid scan (2.5 mm pixels, 1.2 mm depth noise) of a 15 mm radius handle: the moved
    points and the added ones lie closer to the true cylinder than the scan, and fill its gaps."""
    rng = np.random.default_rng(0)
    x, a = np.meshgrid(np.arange(-0.05, 0.05, 0.0025), np.arange(-1.2, 1.2, 0.0025 / 0.015))
    surface = np.c_[x.ravel(), 0.015 * np.sin(a.ravel()), 0.015 * np.cos(a.ravel())]
    P = surface + np.c_[np.zeros(len(surface)), np.zeros(len(surface)), rng.normal(0, 0.0012, len(surface))]

    def off_surface(Q):
        return np.abs(np.hypot(Q[:, 1], Q[:, 2]) - 0.015)

    moved, added = mls_resample(P, k=24, upsample=0.5)
    assert moved.shape == P.shape and added.shape == (4 * len(P), 3)
    inner = np.abs(P[:, 0]) < 0.04  # away from the scan's borders
    assert off_surface(moved)[inner].mean() < 0.6 * off_surface(P)[inner].mean()
    assert off_surface(added).mean() < 0.8 * off_surface(P).mean()
    dense = np.concatenate([moved, added])
    gaps = nn_distances(surface, dense).mean()
    assert gaps < 0.8 * nn_distances(surface, P).mean()
    few = P[:8]  # too few for a quadric: returned as they are, nothing added
    same, none = mls_resample(few)
    assert np.array_equal(same, few) and len(none) == 0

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

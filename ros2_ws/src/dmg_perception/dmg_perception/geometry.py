"""Small geometric helpers: Rodrigues' formula, PCA axes, Chamfer distances, normals."""

from __future__ import annotations

import itertools

import numpy as np
import open3d as o3d
import torch
from scipy.spatial import cKDTree

from dmg_perception.exceptions import CloudError


def check_cloud(P: np.ndarray, name: str = "cloud", min_points: int = 1) -> np.ndarray:
    """P as a float (N, 3) array of finite points; non-finite rows dropped; CloudError if too few remain."""
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise CloudError(f"{name}: expected an (N, 3) array, got shape {P.shape}")
    P = P[np.all(np.isfinite(P), axis=1)]
    if len(P) < min_points:
        raise CloudError(f"{name}: {len(P)} finite points, need at least {min_points}")
    return P


def rodrigues(omega: torch.Tensor) -> torch.Tensor:
    """Rotation matrix of the axis-angle vector omega (3,), differentiable also at omega = 0."""
    theta2 = (omega * omega).sum()
    theta = torch.sqrt(theta2 + 1e-12)
    K = torch.zeros(3, 3, dtype=omega.dtype)
    K[0, 1], K[0, 2], K[1, 2] = -omega[2], omega[1], -omega[0]
    K = K - K.T
    a = torch.sin(theta) / theta
    b = (1 - torch.cos(theta)) / (theta2 + 1e-12)
    return torch.eye(3, dtype=omega.dtype) + a * K + b * (K @ K)


def pca_axes(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and main axes of P (rows of the returned 3x3, largest variance first)."""
    c = P.mean(axis=0)
    _, _, Vt = np.linalg.svd(P - c, full_matrices=False)
    return c, Vt


def axis_rotations(axes: np.ndarray) -> list[np.ndarray]:
    """Every proper rotation whose rows are the given axes in any order and direction (24)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = axes[list(perm)] * np.asarray(signs)[:, None]
            if np.linalg.det(R) > 0:
                out.append(R)
    return out


def nn_distances(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """For every point of A the distance to its nearest point of B."""
    return cKDTree(B).query(A, k=1)[0]


def chamfer(A: np.ndarray, B: np.ndarray) -> float:
    """Symmetric mean nearest-neighbour distance (not squared): (mean_A d(a,B) + mean_B d(b,A)) / 2."""
    return 0.5 * (nn_distances(A, B).mean() + nn_distances(B, A).mean())


def _nearest_one_way(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Index of the nearest point of B (.., M, 3) for every point of A (.., N, 3), without gradient."""
    with torch.no_grad():
        lead = torch.broadcast_shapes(A.shape[:-2], B.shape[:-2])
        A3 = A.expand(*lead, *A.shape[-2:]).reshape(-1, *A.shape[-2:])
        B3 = B.expand(*lead, *B.shape[-2:]).reshape(-1, *B.shape[-2:])
        # |b|^2 - 2 a.b in one fused product; |a|^2 is the same along a row, so it does not change
        # which b is nearest
        d2 = torch.baddbmm((B3 * B3).sum(-1)[:, None, :], A3, B3.transpose(1, 2), alpha=-2)
        return d2.min(dim=-1).indices.reshape(*lead, A.shape[-2])


def _nearest(A: torch.Tensor, B: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Nearest-point indices A to B and B to A."""
    return _nearest_one_way(A, B), _nearest_one_way(B, A)


def _gather(B: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    return torch.gather(B, -2, idx[..., None].expand(*idx.shape, 3))


def _dist(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    return torch.sqrt(((A - B) ** 2).sum(-1) + 1e-12)


def one_way_chamfer_t(A: torch.Tensor, B: torch.Tensor, trim: float = 0.0) -> torch.Tensor:
    """Mean over A (.., N, 3) of the distance to the nearest point of B (.., M, 3).

    With trim > 0 the largest `trim` share of the distances is left out (outliers, flying pixels).
    """
    d = _dist(A, _gather(B, _nearest_one_way(A, B)))
    if trim > 0:
        k = max(1, int(round(d.shape[-1] * (1 - trim))))
        d = d.topk(k, dim=-1, largest=False).values
    return d.mean(dim=-1)


def chamfer_t(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Symmetric mean nearest-neighbour distance between batches A (B, N, 3) and B (B, M, 3)."""
    a2b, b2a = _nearest(A, B)
    return 0.5 * (_dist(A, _gather(B, a2b)).mean(dim=-1) + _dist(B, _gather(A, b2a)).mean(dim=-1))


def mls_resample(P: np.ndarray, k: int = 24, upsample: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Moving least squares on a noisy scan, as PCL's MovingLeastSquares with local-plane upsampling.

    Around every point of P a local frame from the PCA of its k nearest neighbours (normal: the
    least-variance axis) and a quadric height h(u, v) fitted to them by least squares; the point
    moves onto the quadric along the normal, and, with upsample > 0, four points are added on the
    quadric at +-upsample x (P's median spacing) along the two tangent axes, which fills the gaps
    between the sensor's pixels. Returns (P moved, row for row; the added points).
    """
    k = min(k, len(P))
    if k < 12:  # too few for a quadric (6 coefficients): the points as they are
        return P.copy(), np.zeros((0, 3))
    dist, idx = cKDTree(P).query(P, k=k)
    N = P[idx] - P[:, None]  # the neighbourhoods, around their own point
    C = N - N.mean(axis=1, keepdims=True)
    _, V = np.linalg.eigh(np.einsum("nki,nkj->nij", C, C))
    n, t1, t2 = V[:, :, 0], V[:, :, 2], V[:, :, 1]
    u, v, h = (np.einsum("nki,ni->nk", N, a) for a in (t1, t2, n))
    A = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)
    coef = np.linalg.solve(
        np.einsum("nki,nkj->nij", A, A) + 1e-12 * np.eye(6), np.einsum("nki,nk->ni", A, h)[..., None]
    )[..., 0]
    moved = P + coef[:, :1] * n
    if upsample <= 0:
        return moved, np.zeros((0, 3))
    s = upsample * float(np.median(dist[:, 1]))
    added = []
    for du, dv in ((s, 0.0), (-s, 0.0), (0.0, s), (0.0, -s)):
        hh = coef @ np.array([1.0, du, dv, du * du, du * dv, dv * dv])
        added.append(P + du * t1 + dv * t2 + hh[:, None] * n)
    return moved, np.concatenate(added)


def outward_normals(P: np.ndarray, k: int = 16, reach: float | None = None) -> np.ndarray:
    """Unit normals of the surface sampled by P, turned away from the solid's local interior.

    The normal at p is flipped to point away from the centroid of the points within `reach` of p
    (default: 1.5 times the cloud's smallest main extent, clipped to 1..6 cm): that ball spans
    the solid across its thinnest direction, so its centroid lies inside, even for thin plates.
    """
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=k))
    n = np.asarray(pcd.normals).copy()
    if reach is None:
        _, axes = pca_axes(P)
        proj = (P - P.mean(axis=0)) @ axes.T
        reach = float(np.clip(1.5 * np.ptp(proj[:, 2]), 0.01, 0.06))
    rng = np.random.default_rng(0)
    S = P[rng.permutation(len(P))[: min(len(P), 400)]]
    # the mean of the subsample points within reach, at up to 2000 anchors of P (it changes slowly
    # along the surface), each point taking its nearest anchor's
    A = P[rng.permutation(len(P))[: min(len(P), 2000)]]
    d2 = (A * A).sum(1)[:, None] + (S * S).sum(1)[None] - 2.0 * (A @ S.T)  # squared distances
    near = (d2 < reach**2).astype(float)
    count = near.sum(1, keepdims=True)
    at_anchor = np.where(count > 0, near @ S / np.maximum(count, 1), P.mean(axis=0))
    centres = at_anchor[cKDTree(A).query(P, k=1)[1]]
    flip = np.einsum("ij,ij->i", n, P - centres) < 0
    n[flip] *= -1
    return n

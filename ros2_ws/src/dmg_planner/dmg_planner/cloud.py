"""ObjectCloud: the object Po as points, outward normals, certainty f, a KD-tree and ray casting.

The KD-tree is pykdtree's: the same neighbours and distances as scipy's cKDTree to the bit, 2 to 3 times
faster queries, and an import of a millisecond where scipy.spatial's takes 0.3 s of a cold dmg-plan
(docs/BENCHMARKS.md, "Planner speed").
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from dmg_planner.exceptions import CloudError
from dmg_planner.geometry import unit


def _single_threaded_kdtree():
    """pykdtree's KDTree with its OpenMP pool at one thread. Its queries here are small and many:
    a second thread gains nothing (docs/BENCHMARKS.md) and spins a core between them. libgomp reads
    OMP_NUM_THREADS when pykdtree loads it, so the variable is set for that import only (torch
    loaded later still reads the user's)."""
    before = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        from pykdtree.kdtree import KDTree
    finally:
        if before is None:
            del os.environ["OMP_NUM_THREADS"]
        else:
            os.environ["OMP_NUM_THREADS"] = before
    return KDTree


KDTree = _single_threaded_kdtree()

MIN_POINTS = 20
MAX_GRID_CELLS = 4e7  # occupancy grid for ray casting: 40 MB
# m: side of the cells whose points `within` measures (the pad's 20 mm reach: 9 cells a side)
BALL_CELL = 0.005


def estimate_normals(points: np.ndarray, k: int = 20) -> np.ndarray:
    """Unit normals from the k nearest neighbours, oriented consistently and outwards."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=k))
    if len(points) <= 60000:
        pcd.orient_normals_consistent_tangent_plane(12)
    n = np.asarray(pcd.normals).copy()
    if len(points) > 60000:  # too large for the tangent-plane graph: orient away from the centre
        n *= np.sign(np.sum(n * (points - points.mean(axis=0)), axis=1, keepdims=True) + 1e-12)
    elif np.mean(np.sum(n * (points - points.mean(axis=0)), axis=1)) < 0:
        n = -n  # consistent but inward: flip all
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def bounds(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column min and max of an (N, 3) array (X.min(axis=0) is ten times slower on such arrays)."""
    T = np.ascontiguousarray(X.T)
    return T.min(axis=1), T.max(axis=1)


def first_in_voxels(P: np.ndarray, v: float) -> np.ndarray:
    """Sorted indices of the first point of P in each occupied cube of side v (the grid anchored at 0)."""
    ijk = np.floor(P / v).astype(np.int64)
    lo, hi = bounds(ijk)
    ijk -= lo
    dims = hi - lo + 1
    if np.prod(dims.astype(float)) > 8e6:  # too many cells for a table: sort the cells' rows
        return np.sort(np.unique(ijk, axis=0, return_index=True)[1])
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    first = np.full(int(np.prod(dims)), len(P), np.int64)
    np.minimum.at(first, key, np.arange(len(P)))
    return np.sort(first[first < len(P)])


class ObjectCloud:
    """The object cloud Po in the object frame: points, outward normals, f, KD-tree, ray casting."""

    def __init__(self, points, normals=None, f=None):
        P = np.asarray(points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3:
            raise CloudError(f"cloud points must have shape (N, 3), got {P.shape}")
        if len(P) < MIN_POINTS:
            raise CloudError(f"cloud has {len(P)} points; at least {MIN_POINTS} are needed")
        if not np.all(np.isfinite(P)):
            raise CloudError(f"cloud has {int((~np.isfinite(P).all(axis=1)).sum())} non-finite points")
        lo, hi = bounds(P)
        extent = hi - lo
        if np.sort(extent)[1] < 1e-4:
            raise CloudError(f"cloud is degenerate: its extent is {np.round(extent, 6).tolist()} m")
        if normals is None:
            try:
                N = estimate_normals(P)
            except RuntimeError as e:
                raise CloudError(f"cannot estimate normals of this cloud: {e}") from e
        else:
            N = np.asarray(normals, dtype=float)
            if N.shape != P.shape or not np.all(np.isfinite(N)):
                raise CloudError(f"normals must be finite with shape {P.shape}, got {N.shape}")
            norm = np.sqrt(sum(X * X for X in N.T))[:, None]  # np.linalg.norm(N, axis=1)'s sum, faster
            if np.any(norm < 1e-9):
                raise CloudError("normals contain zero vectors")
            N = N / norm
        if f is None:
            F = np.ones(len(P))
        else:
            F = np.asarray(f, dtype=float).reshape(-1)
            if F.shape != (len(P),) or not np.all(np.isfinite(F)) or F.min() < 0 or F.max() > 1:
                raise CloudError(f"certainty f must be {len(P)} finite values in [0, 1]")
        self.points, self.normals, self.f = P, N, F
        self._build()

    def _build(self) -> None:
        P = self.points
        self.tree = KDTree(np.ascontiguousarray(P, dtype=float))
        i_sub = np.arange(0, len(P), max(1, len(P) // 2000))
        d, nb = self.tree.query(P[i_sub], k=min(16, len(P)))  # 16 neighbours of 2000 points
        nb = nb.astype(np.intp)
        self.spacing = float(max(np.median(d[:, 1]), 1e-4))
        self.hit_radius = max(3.5 * self.spacing, 0.0015)  # a ray hits a point this close to it (holes too)
        # surface noise: RMS distance of 16 neighbours to a point's tangent plane (75th percentile),
        # coordinate by coordinate (the sum over x, y, z in the same order: the same bits)
        res = sum((X[nb] - X[i_sub, None]) * n[i_sub, None] for X, n in zip(P.T, self.normals.T, strict=True))
        self.noise = float(np.percentile(np.sqrt(np.mean(res**2, axis=1)), 75))
        self.lo, self.hi = bounds(P)
        self.diameter = float(np.linalg.norm(self.hi - self.lo))
        # occupancy grid for ray marching, dilated by one cell so that no surface has holes
        h = self.hit_radius
        self.cell = h
        self.grid_origin = self.lo - 2 * h
        shape = np.ceil((self.hi - self.lo) / h).astype(int) + 5
        if np.prod(shape.astype(float)) > MAX_GRID_CELLS:
            raise CloudError(
                f"cloud spans {np.round(self.hi - self.lo, 3).tolist()} m at {self.spacing * 1000:.2f} mm point "
                "spacing: too large to ray-cast (is it in metres, and is it one object?)"
            )
        occ = np.zeros(shape, bool)
        ijk = np.floor((P - self.grid_origin) / h).astype(np.intp)
        occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
        for axis in range(3):  # dilated by one cell along each axis in turn: the 27-cell neighbourhood
            grown = occ.copy()
            lo_, hi_ = [slice(None)] * 3, [slice(None)] * 3
            lo_[axis], hi_[axis] = slice(None, -1), slice(1, None)
            grown[tuple(hi_)] |= occ[tuple(lo_)]
            grown[tuple(lo_)] |= occ[tuple(hi_)]
            occ = grown
        self.occupancy = occ
        # the points by cell of side BALL_CELL, for `within`
        ijk = np.floor((P - self.lo) / BALL_CELL).astype(np.int64)
        self._cell_dims = (ijk.max(axis=0) + 1).tolist()
        key = (ijk[:, 0] * self._cell_dims[1] + ijk[:, 1]) * self._cell_dims[2] + ijk[:, 2]
        self._by_cell = np.argsort(key, kind="stable")  # the points' indices, cell by cell
        self._cell_key = key[self._by_cell]
        self._padded, self._grid_max = np.pad(occ, 1), np.array(occ.shape)
        # a sparser cloud for gripper collision checks (one point per 3 mm voxel)
        self.collision_points = P[first_in_voxels(P, max(0.003, self.spacing))]

    def __len__(self) -> int:
        return len(self.points)

    def __getstate__(self):
        return {"points": self.points, "normals": self.normals, "f": self.f}

    def __setstate__(self, state):
        self.points, self.normals, self.f = state["points"], state["normals"], state["f"]
        self._build()

    def nearest(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances and indices of the nearest cloud points to the rows of q."""
        d, i = self.tree.query(np.ascontiguousarray(np.atleast_2d(q), dtype=float))
        return d, i.astype(np.intp)

    def within(self, p: np.ndarray, radius: float) -> np.ndarray:
        """Indices, in increasing order, of the cloud points within `radius` of the point p: the points
        of the cells (side BALL_CELL) that the ball's box overlaps, a run of `_cell_key` per row of
        cells along z, kept by their distance."""
        p = np.asarray(p, dtype=float).reshape(3)
        box = [
            (
                max(math.floor((c - radius - o) / BALL_CELL), 0),
                min(math.floor((c + radius - o) / BALL_CELL), n - 1),
            )
            for c, o, n in zip(p.tolist(), self.lo.tolist(), self._cell_dims, strict=True)
        ]
        if any(b < a for a, b in box):
            return np.zeros(0, np.intp)
        (i0, i1), (j0, j1), (k0, k1) = box
        _, ny, nz = self._cell_dims
        rows = ((np.arange(i0, i1 + 1)[:, None] * ny + np.arange(j0, j1 + 1)) * nz).ravel()
        start = np.searchsorted(self._cell_key, rows + k0)
        n = np.searchsorted(self._cell_key, rows + k1, side="right") - start
        cand = self._by_cell[np.repeat(start - np.cumsum(n) + n, n) + np.arange(n.sum())]
        X = self.points[cand] - p
        return np.sort(cand[X[:, 0] * X[:, 0] + X[:, 1] * X[:, 1] + X[:, 2] * X[:, 2] <= radius * radius])

    def f_at(self, q: np.ndarray) -> np.ndarray:
        """Certainty f of the nearest cloud point to each row of q."""
        return self.f[self.nearest(q)[1]]

    def raycast(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        s_min: float,
        s_max: float,
        far_from: np.ndarray | None = None,
    ) -> np.ndarray:
        """Index of the hit on each ray o + s d (s_min <= s <= s_max) where the ray leaves the object.

        A hit is a cloud point within hit_radius of the ray whose outward normal points along d. Of
        several, the one farthest from `far_from` (default: farthest along the ray). -1: no hit.
        """
        O, D = np.atleast_2d(origins).astype(float), np.atleast_2d(dirs).astype(float)
        R = len(O)
        if R == 0:
            return np.zeros(0, int)
        step = 0.75 * self.cell  # the grid is dilated by a cell: no surface is stepped over
        s = np.arange(s_min, s_max + step, step)
        S = O[:, None, :] + s[None, :, None] * D[:, None, :]  # (R, K, 3)
        # a sample outside the grid reads the empty layer padded around it
        ijk = np.clip(np.floor((S - self.grid_origin) / self.cell), -1, self._grid_max).astype(np.intp) + 1
        ray, k = np.nonzero(self._padded[ijk[..., 0], ijk[..., 1], ijk[..., 2]])
        out = np.full(R, -1, int)
        if len(ray) == 0:
            return out
        idx = self.nearest(S[ray, k])[1]
        rel = self.points[idx] - O[ray]
        along = np.sum(rel * D[ray], axis=1)
        x = rel - along[:, None] * D[ray]
        perp = np.sqrt(np.sum(x * x, axis=1))  # np.linalg.norm(x, axis=1), without its overhead
        ok = (
            (perp < self.hit_radius)
            & (along >= s_min - self.hit_radius)
            & (along <= s_max)
            & (np.sum(self.normals[idx] * D[ray], axis=1) > 0.1)
        )
        ray, idx, along = ray[ok], idx[ok], along[ok]
        if len(ray) == 0:
            return out
        key = along if far_from is None else np.linalg.norm(self.points[idx] - far_from[ray], axis=1)
        order = np.lexsort((key, ray))
        ray_o = ray[order]
        last = np.concatenate((ray_o[1:] != ray_o[:-1], [True]))
        out[ray_o[last]] = idx[order][last]
        return out

    def opposite(self, p: np.ndarray, a: np.ndarray, max_opening: float) -> np.ndarray:
        """Index of the opposite point of each p along its inward direction a (-1: none within reach)."""
        return self.raycast(p, a, 0.5 * self.hit_radius, max_opening + self.hit_radius)

    def push_point(self, p1: np.ndarray, p2: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Index of the push point of translation t from p1 (p2 its opposite): the ray (p1+p2)/2, +t.

        t is the fingertips' motion over the object, so the object must move by -t in the gripper: a
        pusher can only press (never pull), so it presses where the outward normal points along +t,
        i.e. where the ray from the grasp centre along +t leaves the object. (The paper's sentence
        says -t; read with t as the fingertips' motion that is the side a finger would have to pull
        from. The motion cone test (3) is |n . t| and reads the same either way.)
        """
        t = np.atleast_2d(t)
        d = t / np.linalg.norm(t, axis=1, keepdims=True)
        return self.raycast((np.atleast_2d(p1) + np.atleast_2d(p2)) / 2, d, 0.0, self.diameter, far_from=p1)

    def face_axis(self, p: np.ndarray, a: np.ndarray, radius: float, zeta: float) -> np.ndarray | None:
        """The long axis (unit, square to a) of the face patch around p whose outward normal is -a,
        when it is clearly elongated (a handle), else None. The patch: points within radius of p on
        the same plane (normal within 10 degrees, within zeta of the plane)."""
        idx = self.within(p, radius)
        if len(idx) < 10:
            return None
        Q, Nq = self.points[idx], self.normals[idx]
        on = (Nq @ -a > np.cos(np.radians(10))) & (np.abs((Q - p) @ a) < zeta)
        if on.sum() < 10:
            return None
        X = Q[on] - Q[on].mean(axis=0)
        X = X - np.outer(X @ a, a)
        w, V = np.linalg.eigh(X.T @ X)
        if w[2] < 4 * w[1]:  # not elongated
            return None
        return unit(V[:, 2] - (V[:, 2] @ a) * a)


def load_cloud(path: str | Path) -> ObjectCloud:
    """Read a cloud file (read_cloud_arrays) into an ObjectCloud."""
    return ObjectCloud(*read_cloud_arrays(path))


def read_cloud_arrays(path: str | Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Points, normals (None: to estimate) and f (None: all 1) of a cloud file: .npy/.npz ((N,3) xyz,
    (N,6) + normals, (N,7) + f; npz keys points/normals/f), .ply (by property name, so the certainty
    dmg-complete writes is kept) or .pcd. CloudError says why a file cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise CloudError(f"cloud file {path} does not exist")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            A = np.load(path, allow_pickle=False)
            if not isinstance(A, np.ndarray) or A.ndim != 2 or A.shape[1] not in (3, 6, 7):
                got = getattr(A, "shape", type(A).__name__)
                raise CloudError(f"{path}: expected an (N, 3), (N, 6) or (N, 7) array, got {got}")
            return A[:, :3], A[:, 3:6] if A.shape[1] >= 6 else None, A[:, 6] if A.shape[1] == 7 else None
        if suffix == ".npz":
            Z = np.load(path, allow_pickle=False)
            if "points" not in Z:
                raise CloudError(f"{path}: no 'points' array")
            return Z["points"], Z.get("normals"), Z.get("f")
        if suffix == ".ply":  # by property name, so the certainty dmg-complete writes is kept
            return _ply_arrays(path)
        if suffix == ".pcd":
            return _pcd_arrays(path)
    except (OSError, ValueError) as e:
        if isinstance(e, CloudError):
            raise
        raise CloudError(f"cannot read cloud {path}: {e}") from e
    raise CloudError(f"unsupported cloud file {path}: use .npy, .npz, .ply or .pcd")


def _ply_arrays(path: Path):
    from dmg_perception.cloud_io import read_ply_columns
    from dmg_perception.exceptions import CloudError as PlyError

    try:
        c = read_ply_columns(path)
    except PlyError as e:  # an empty or truncated file: the reason names the file
        raise CloudError(str(e)) from None
    normals = np.stack([c["nx"], c["ny"], c["nz"]], axis=1) if {"nx", "ny", "nz"} <= set(c) else None
    return np.stack([c["x"], c["y"], c["z"]], axis=1), normals, c.get("certainty")


def _pcd_arrays(path: Path):
    import open3d as o3d

    pcd = o3d.io.read_point_cloud(str(path))
    if len(pcd.points) == 0:
        raise CloudError(f"{path}: no points read")
    return np.asarray(pcd.points), np.asarray(pcd.normals) if pcd.has_normals() else None, None


def save_cloud(path: str | Path, cloud: ObjectCloud) -> None:
    """Write a cloud as an (N, 7) .npy array: x y z nx ny nz f."""
    np.save(Path(path), np.c_[cloud.points, cloud.normals, cloud.f])

"""Shared test helpers of the perception tests: distances to the true surface of an object."""

from __future__ import annotations

import numpy as np
import open3d as o3d


def surface_distance(
    mesh: o3d.geometry.TriangleMesh, P: np.ndarray, T: np.ndarray | None = None
) -> np.ndarray:
    """Distance [m] of each point of P to the surface of `mesh` placed at T (P's frame _T_ mesh frame)."""
    m = o3d.geometry.TriangleMesh(mesh)
    if T is not None:
        m.transform(T)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    return scene.compute_distance(o3d.core.Tensor(np.asarray(P, np.float32))).numpy().astype(float)

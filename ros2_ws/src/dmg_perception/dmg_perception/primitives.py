"""Triangle meshes of the robot's collision primitives (box, cylinder, sphere, capsule), for rendering."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import open3d as o3d

from dmg_perception.shapes import ShapeError


def _arrays(m: o3d.geometry.TriangleMesh) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.triangles, dtype=np.uint32)


@lru_cache(maxsize=512)
def primitive_mesh(kind: str, size: tuple[float, ...], padding: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a primitive in its own frame (centred; cylinder and capsule along z), grown by padding."""
    p = float(padding)
    if kind == "box":
        ext = np.asarray(size) + 2 * p
        m = o3d.geometry.TriangleMesh.create_box(*ext).translate(-ext / 2)
        return _arrays(m)
    if kind == "sphere":
        return _arrays(o3d.geometry.TriangleMesh.create_sphere(size[0] + p, resolution=8))
    if kind == "cylinder":
        return _arrays(
            o3d.geometry.TriangleMesh.create_cylinder(size[0] + p, size[1] + 2 * p, resolution=20, split=1)
        )
    if kind == "capsule":
        r, L = size[0] + p, size[1]
        m = o3d.geometry.TriangleMesh.create_cylinder(r, L, resolution=20, split=1)
        for s in (-1, 1):
            m += o3d.geometry.TriangleMesh.create_sphere(r, resolution=8).translate((0, 0, s * L / 2))
        return _arrays(m)
    raise ShapeError(f"unknown primitive kind {kind!r}")

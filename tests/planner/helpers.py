"""Shared test objects for the planner tests: boxes and prisms sampled densely, in the object frame."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from dmg_perception.shapes import make_box, sample_mesh
from dmg_planner.cloud import ObjectCloud
from dmg_planner.grasp import Grasp

# gelatin-box sizes; the object frame grasps across its 30 mm side, which lies along y
BOX = (0.0892, 0.0300, 0.0731)


def box_cloud(n: int = 6000, size=BOX, seed: int = 0) -> ObjectCloud:
    """A box centred at the origin, sides `size` along x, y, z, with exact outward normals."""
    P, N = make_box(*size).sample_surface(n, rng=seed)
    # make_box sorts nothing: its parts are a Box of exactly `size` along x, y, z
    return ObjectCloud(P, N)


def prism_cloud(profile_xz: list[tuple[float, float]], thickness: float, n: int = 8000) -> ObjectCloud:
    """A convex prism: the polygon profile_xz (x, z) extruded over y in [-thickness/2, thickness/2]."""
    prof = np.asarray(profile_xz, float)
    V = np.array([[x, s * thickness / 2, z] for s in (-1, 1) for x, z in prof])
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(V))
    mesh, _ = pcd.compute_convex_hull()
    mesh.orient_triangles()
    P, N = sample_mesh(mesh, n, rng=0)
    c = V.mean(axis=0)
    N = N * np.sign(np.sum(N * (P - c), axis=1, keepdims=True))  # convex: outward is away from the centre
    return ObjectCloud(P, N)


def uncertain_patch_box() -> tuple[ObjectCloud, Grasp, Grasp]:
    """The box with an uncertain patch (f 0.05) on both faces across the straight way from Gi to Gd."""
    base = box_cloud(8000)
    P = base.points
    patch = (np.abs(P[:, 0]) < 0.012) & (np.abs(P[:, 2]) < 0.012)
    cloud = ObjectCloud(P, base.normals, np.where(patch, 0.05, 0.9))
    Gi = Grasp([-0.025, -0.015, 0.0], [-0.025, 0.015, 0.0], [1, 0, 0, 0])
    Gd = Grasp([0.025, -0.015, 0.0], [0.025, 0.015, 0.0], [1, 0, 0, 0])
    return cloud, Gi, Gd

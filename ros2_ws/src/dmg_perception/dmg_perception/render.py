"""Depth rendering of triangle meshes with open3d's RaycastingScene, and Kinect-like noise."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from dmg_perception.camera import Camera


def make_scene(meshes: list[o3d.geometry.TriangleMesh]) -> o3d.t.geometry.RaycastingScene:
    """A ray casting scene holding the given (legacy) triangle meshes."""
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    return scene


def cast(scene: o3d.t.geometry.RaycastingScene, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Ray parameter t of the first hit of each ray (inf where none), in units of the direction length."""
    rays = o3d.core.Tensor(np.c_[origins, dirs].astype(np.float32))
    return scene.cast_rays(rays, nthreads=0)["t_hit"].numpy()


def render_depth(
    scene: o3d.t.geometry.RaycastingScene,
    camera: Camera,
    world_T_camera: np.ndarray,
    pixels: np.ndarray | None = None,
) -> np.ndarray:
    """Depth (m, inf where nothing) of the scene seen by the camera at world_T_camera.

    With `pixels` (flat indices) only those are rendered and a 1-D array is returned; otherwise (H, W).
    """
    d = camera.directions.reshape(-1, 3)
    if pixels is not None:
        d = d[pixels]
    dirs = d @ world_T_camera[:3, :3].T
    origins = np.broadcast_to(world_T_camera[:3, 3], dirs.shape)
    t = cast(scene, origins, dirs)
    return t if pixels is not None else t.reshape(camera.height, camera.width)


def kinect_noise(
    depth: np.ndarray, camera: Camera, rng: np.random.Generator, dropout: float = 0.02
) -> np.ndarray:
    """Depth with Kinect v2-like defects: noise growing with depth, holes, flying pixels at edges, mm steps."""
    out = depth.astype(np.float64).copy()
    hit = np.isfinite(out)
    out[hit] += rng.normal(size=hit.sum()) * camera.sigma(out[hit])
    if out.ndim == 2:  # edges: a hit pixel next to a miss or a depth jump
        pad = np.pad(out, 1, constant_values=np.inf)
        jump = np.zeros_like(hit)
        with np.errstate(invalid="ignore"):
            for dy, dx in ((0, 1), (1, 0), (2, 1), (1, 2)):
                nb = pad[dy : dy + out.shape[0], dx : dx + out.shape[1]]
                jump |= ~np.isfinite(nb) | (np.abs(nb - out) > 0.02)
        edge = hit & jump
        r = rng.random(out.shape)
        out[edge & (r < 0.3)] = np.inf  # lost at the edge
        fly = edge & (r >= 0.3) & (r < 0.5)  # flying pixels: pulled off the surface, behind it
        out[fly] += rng.uniform(0.003, 0.02, fly.sum())
    out[hit & (rng.random(out.shape) < dropout)] = np.inf
    out[np.isfinite(out)] = np.round(out[np.isfinite(out)] * 1000) / 1000
    return out

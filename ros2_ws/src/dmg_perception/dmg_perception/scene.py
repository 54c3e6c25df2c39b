"""Rendered depth frames of the robot holding an object, with the truth of every pixel (tests, benchmarks)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from dmg_perception.camera import Camera
from dmg_perception.primitives import primitive_mesh
from dmg_perception.render import kinect_noise

NOTHING, ROBOT, OBJECT, CLUTTER = 0, 1, 2, 3


@dataclass
class RenderedFrame:
    """A depth image (m, NaN = no reading) and the label of what each pixel sees."""

    depth: np.ndarray
    labels: np.ndarray


def _add(scene, V: np.ndarray, F: np.ndarray, T: np.ndarray) -> int:
    V = (V @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    return scene.add_triangles(o3d.core.Tensor(V), o3d.core.Tensor(F.astype(np.uint32)))


def render_frame(
    camera: Camera,
    camera_T_world: np.ndarray,
    robot_shapes,
    objects: list[tuple[o3d.geometry.TriangleMesh, np.ndarray]] = (),
    clutter: list[tuple[o3d.geometry.TriangleMesh, np.ndarray]] = (),
    rng: np.random.Generator | None = None,
) -> RenderedFrame:
    """Render robot primitives, held objects (mesh, world_T_object) and clutter; with Kinect noise if rng is given."""
    scene = o3d.t.geometry.RaycastingScene()
    label_of = {}
    for s in robot_shapes:
        label_of[_add(scene, *primitive_mesh(s.kind, tuple(s.size)), camera_T_world @ s.world_T_shape)] = (
            ROBOT
        )
    for group, label in ((objects, OBJECT), (clutter, CLUTTER)):
        for mesh, world_T_obj in group:
            V, F = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
            label_of[_add(scene, V, F, camera_T_world @ world_T_obj)] = label
    d = camera.directions.reshape(-1, 3)
    hit = scene.cast_rays(o3d.core.Tensor(np.c_[np.zeros_like(d), d].astype(np.float32)))
    depth = hit["t_hit"].numpy().reshape(camera.height, camera.width).astype(float)
    gid = hit["geometry_ids"].numpy().reshape(depth.shape)
    lut = np.zeros(max(label_of) + 2, np.int64)
    for k, v in label_of.items():
        lut[k] = v
    labels = np.where(np.isfinite(depth), lut[np.minimum(gid, len(lut) - 1)], NOTHING)
    if rng is not None:
        depth = kinect_noise(depth, camera, rng, dropout=0.0)
    depth[~np.isfinite(depth) | (depth < camera.min_range) | (depth > camera.max_range)] = np.nan
    labels[np.isnan(depth)] = NOTHING
    return RenderedFrame(depth.astype(np.float32), labels)

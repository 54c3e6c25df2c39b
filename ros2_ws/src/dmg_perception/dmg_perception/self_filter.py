"""Robot self-filter, as realtime_urdf_filter does it: render the robot into the depth camera, drop what it explains.

Every collision primitive of the robot (placed by forward kinematics at the joint state of the
frame) is rendered with open3d's RaycastingScene from the camera with the camera's projection. A
pixel is robot when the sensor depth lies beyond the rendered depth minus a margin. The margin is
small on the grippers' links (`gripper_margin`), so that an object held between the fingers, which
lies in front of the pads and palm but close to them, survives; elsewhere it is `margin`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import open3d as o3d

from dmg_perception.camera import Camera
from dmg_perception.exceptions import CameraError
from dmg_perception.primitives import primitive_mesh


@dataclass
class FilterResult:
    """Depth with the robot removed (NaN there), the robot mask, and the rendered robot depth (inf: none)."""

    depth: np.ndarray
    mask: np.ndarray
    rendered: np.ndarray


@dataclass
class SelfFilter:
    """Removes the robot's own pixels from depth images of one camera."""

    camera: Camera
    margin: float = 0.05  # m, realtime_urdf_filter's depth threshold
    gripper_margin: float = 0.006  # m, on links named gripper_*: keeps a held object
    padding: float = 0.01  # m, primitives grown by this (calibration and model error) ...
    padding_per_metre: float = (
        0.01  # ... but at most this times their distance (near the lens 1 cm is many pixels)
    )
    gripper_padding: float = 0.002
    gripper_prefix: str = "gripper_"

    @cached_property
    def _rays(self) -> o3d.core.Tensor:
        d = self.camera.directions.reshape(-1, 3)
        return o3d.core.Tensor(np.c_[np.zeros_like(d), d].astype(np.float32))

    def render(self, shapes, camera_T_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rendered depth (H, W; inf where no robot) and the index of the shape seen at each pixel (-1: none)."""
        verts, tris, owner, offset = [], [], [], 0
        for i, s in enumerate(shapes):
            grip = s.link.startswith(self.gripper_prefix)
            T = camera_T_world @ s.world_T_shape
            near = max(0.05, float(np.linalg.norm(T[:3, 3])) - max(s.size) / 2)
            pad = min(self.gripper_padding if grip else self.padding, self.padding_per_metre * near)
            V, F = primitive_mesh(
                s.kind, tuple(s.size), round(pad * 2000) / 2000
            )  # 0.5 mm steps: cached meshes
            verts.append(V @ T[:3, :3].T.astype(np.float32) + T[:3, 3].astype(np.float32))
            tris.append(F + offset)
            owner.append(np.full(len(F), i))
            offset += len(V)
        H, W = self.camera.height, self.camera.width
        if not shapes:
            return np.full((H, W), np.inf), np.full((H, W), -1)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.concatenate(verts)), o3d.core.Tensor(np.concatenate(tris)))
        hit = scene.cast_rays(self._rays, nthreads=0)
        t = hit["t_hit"].numpy().reshape(H, W)
        prim = hit["primitive_ids"].numpy().astype(np.int64)
        owner_a = np.concatenate(owner)
        idx = np.where(prim < len(owner_a), owner_a[np.minimum(prim, len(owner_a) - 1)], -1).reshape(H, W)
        return t, idx

    def apply(self, depth_m: np.ndarray, shapes, camera_T_world: np.ndarray) -> FilterResult:
        """Filter a metric depth image (NaN = no reading) seen at camera_T_world with the robot's shapes."""
        if depth_m.shape != (self.camera.height, self.camera.width):
            raise CameraError(
                f"depth image is {depth_m.shape[1]}x{depth_m.shape[0]} but the camera is "
                f"{self.camera.width}x{self.camera.height}"
            )
        rendered, idx = self.render(shapes, camera_T_world)
        grip = np.array([s.link.startswith(self.gripper_prefix) for s in shapes] + [False])
        margin = np.where(grip[idx], self.gripper_margin, self.margin)
        with np.errstate(invalid="ignore"):
            mask = np.isfinite(rendered) & np.isfinite(depth_m) & (depth_m > rendered - margin)
        out = depth_m.astype(np.float32, copy=True)
        out[mask] = np.nan
        return FilterResult(out, mask, rendered)

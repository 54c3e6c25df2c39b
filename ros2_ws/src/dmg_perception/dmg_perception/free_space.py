"""Space the camera saw through: where the held object cannot be (ROS-free).

A depth pixel that reads a surface at depth d says that everything on its ray nearer than d is
empty. So a completed point that projects onto a pixel reading farther than the point (by more
than the sensor's noise) contradicts the view: the object would have hidden what the pixel saw.
Completion drops such points (the decoded side, the mirrored side and the filled holes). The
depth is the raw image, robot included: a robot link in front of a point hides it, it does not
make it free. Pixels without a reading say nothing. A pixel's reading is the nearest one in its
3 x 3 neighbourhood: a point that projects just past a silhouette (the pixel grid is 3.3 mm wide at
the demo's 1.2 m) is not free for that (measured: 5 % of the true hammer's surface was free with the
pixel alone, 0.1 % with the neighbourhood; docs/PERCEPTION.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.ndimage import minimum_filter

from dmg_perception.camera import Camera


@dataclass(frozen=True)
class SeenFree:
    """One depth view: the image (metres; NaN, 0 or inf = no reading), its camera, and where the
    camera lies in the object frame."""

    depth: np.ndarray
    camera: Camera
    object_T_camera: np.ndarray
    sigmas: float = 3.0  # a point is free only when the pixel reads farther by this many noise sigmas
    neighbourhood: int = 3  # pixels (odd): the nearest reading among them is the pixel's

    @cached_property
    def nearest_reading(self) -> np.ndarray:
        """Per pixel the nearest valid reading in its neighbourhood [m], inf where there is none."""
        d = np.asarray(self.depth, float)
        d = np.where(np.isfinite(d) & (d > 0), d, np.inf)
        return minimum_filter(d, size=self.neighbourhood, mode="constant", cval=np.inf)

    def _readings(self, P: np.ndarray):
        """For the points of P (N, 3, object frame) that project into the image: their rows, their
        pixels' readings and their own depths."""
        P = np.asarray(P, float).reshape(-1, 3)
        camera_T_object = np.linalg.inv(self.object_T_camera)
        C = P @ camera_T_object[:3, :3].T + camera_T_object[:3, 3]
        front = C[:, 2] > 1e-6
        uv = np.round(self.camera.project(C[front])).astype(int)
        H, W = self.depth.shape
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        rows = np.flatnonzero(front)[inside]
        return rows, self.nearest_reading[uv[inside, 1], uv[inside, 0]], C[rows, 2]

    def contains(self, P: np.ndarray) -> np.ndarray:
        """True for the points of P (N, 3, object frame) on a ray the camera saw through beyond them."""
        rows, d, z = self._readings(P)
        free = np.zeros(len(np.asarray(P).reshape(-1, 3)), bool)
        free[rows] = np.isfinite(d) & (d > z + self.sigmas * self.camera.sigma(z))
        return free

    def hidden(self, P: np.ndarray) -> np.ndarray:
        """True for the points of P (N, 3, object frame) behind a surface the camera saw (its pixel reads
        nearer than the point): neither seen nor seen through, e.g. in the holding gripper's shadow."""
        rows, d, z = self._readings(P)
        out = np.zeros(len(np.asarray(P).reshape(-1, 3)), bool)
        out[rows] = np.isfinite(d) & (d < z - self.sigmas * self.camera.sigma(z))
        return out

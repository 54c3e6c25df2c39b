"""Views of a held object fused in the gripper frame (ROS-free).

Between pushes the object stands still in the gripper, and the Kinect's noise is per frame. Each
view's Pv (gripper frame) is kept with the camera's pose in the gripper frame; the fused cloud is
every view's points projected into the newest view's camera, grouped by pixel, and per pixel the
median depth along the mean ray of its points, for the pixels seen in at least min_share of the
views (a per-pixel temporal median, robust to the flying pixels and dropouts of single frames; the
grouping by pixel of the newest camera keeps it right when the arm holding the object moves).
The views before a new one are dropped when the object may have moved in the gripper: the robot
moved (its configuration q, when given, changed by more than still_tol from the previous view's:
a push), or the new view's points lie farther than moved_tol (median) from the fused cloud.
"""

from __future__ import annotations

import collections

import numpy as np

from dmg_perception.camera import Camera
from dmg_perception.geometry import nn_distances


class ViewFusion:
    """The last `window` views of the held object, fused into one cloud in the gripper frame."""

    def __init__(
        self, window: int = 30, min_share: float = 0.5, moved_tol: float = 0.004, still_tol: float = 1e-3
    ):
        if window < 1:
            raise ValueError(f"window must be at least 1 view, not {window}")
        self.window, self.min_share, self.moved_tol = int(window), float(min_share), float(moved_tol)
        self.still_tol = float(still_tol)
        self.q: np.ndarray | None = None  # the robot's configuration at the newest view
        self.views: collections.deque = collections.deque(maxlen=self.window)
        self._fused: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.views)

    @property
    def full(self) -> bool:
        """The window holds `window` views of the object standing still."""
        return len(self.views) == self.window

    def clear(self) -> None:
        self.views.clear()
        self._fused = None

    def add(
        self, Pv: np.ndarray, gripper_T_camera: np.ndarray, camera: Camera, q: np.ndarray | None = None
    ) -> bool:
        """Add one view (Pv in the gripper frame, the robot at q); True when it restarted the window
        (the robot or the object moved)."""
        Pv = np.asarray(Pv, float)
        q = None if q is None else np.asarray(q, float)
        robot_moved = (
            q is not None
            and self.q is not None
            and (q.shape != self.q.shape or np.abs(q - self.q).max() > self.still_tol)
        )
        moved = bool(self.views) and bool(
            robot_moved or (self.moved_tol > 0 and np.median(nn_distances(Pv, self.fused())) > self.moved_tol)
        )
        if moved:
            self.clear()
        self.q = q
        self.views.append((Pv, np.asarray(gripper_T_camera, float), camera))
        self._fused = None
        return moved

    def fused(self) -> np.ndarray:
        """The fused cloud (M, 3) in the gripper frame: one point per pixel of the newest camera."""
        if self._fused is not None:
            return self._fused
        if not self.views:
            raise ValueError("no views to fuse")
        _, gripper_T_ref, cam = self.views[-1]
        ref_T_gripper = np.linalg.inv(gripper_T_ref)
        P = np.concatenate([v[0] for v in self.views])
        view = np.repeat(np.arange(len(self.views)), [len(v[0]) for v in self.views])
        X = P @ ref_T_gripper[:3, :3].T + ref_T_gripper[:3, 3]  # in the newest camera's frame
        uv = np.round(cam.project(X)).astype(np.int64)
        ok = (
            (X[:, 2] > 0)
            & (uv[:, 0] >= 0)
            & (uv[:, 0] < cam.width)
            & (uv[:, 1] >= 0)
            & (uv[:, 1] < cam.height)
        )
        X, view, key = X[ok], view[ok], uv[ok, 1] * cam.width + uv[ok, 0]
        if not len(X):
            self._fused = np.zeros((0, 3))
            return self._fused
        order = np.lexsort((X[:, 2], key))  # by pixel, then by depth
        X, view, key = X[order], view[order], key[order]
        start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])  # one group of points per pixel
        count = np.diff(np.r_[start, len(key)])
        pairs = np.unique(key * len(self.views) + view)  # (pixel, view) seen
        seen = np.unique(pairs // len(self.views), return_counts=True)[1]  # views per pixel, same order
        z = 0.5 * (X[start + (count - 1) // 2, 2] + X[start + count // 2, 2])  # the median depth
        ray = np.add.reduceat(X[:, :2] / X[:, 2:], start) / count[:, None]  # the mean ray
        keep = seen >= max(1.0, self.min_share * len(self.views))
        F = np.c_[ray * z[:, None], z][keep]
        self._fused = F @ gripper_T_ref[:3, :3].T + gripper_T_ref[:3, 3]
        return self._fused

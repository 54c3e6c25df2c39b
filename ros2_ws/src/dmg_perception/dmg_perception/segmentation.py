"""Segmentation of the held object: into the gripper frame, keep what is around the grasp, drop table and clutter.

Points (camera frame, robot already filtered) go through the robot model into the gripper frame.
Points farther than `radius` from the grasp centre go; a dominant plane facing up (the table) and
everything beneath it goes; the rest is clustered by distance (DBSCAN) and the clusters that come
within `seed_radius` of the grasp centre are the object. The result is Pv in the gripper frame,
which at the initial grasp is the object frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from dmg_perception.exceptions import CloudError
from dmg_perception.geometry import check_cloud


@dataclass
class Segmentation:
    """Pv in the gripper frame and the indices of its points in the input cloud."""

    Pv: np.ndarray
    indices: np.ndarray
    table_removed: int


@dataclass
class Segmenter:
    """Finds the object held by a gripper in a robot-filtered cloud."""

    radius: float = 0.30  # m around the grasp centre (the longest objects are ~0.34 m)
    plane_distance: float = 0.006  # m, RANSAC inlier distance of the table plane
    plane_min_points: int = 300
    # RANSAC draws for the table plane, all of them: with 200 and Open3D's early stop (probability
    # 0.9999) it took the held box's top face for the table under 2 of 20 random seeds on the recorded
    # execution's last frame, and dropped the box (test_execution_bag); 1000 found the table under
    # every seed, 5 ms for 700 points
    plane_iterations: int = 1000
    up_tolerance_deg: float = 25.0
    plane_clearance: float = 0.015  # a plane closer than this to the grasp centre is the object, not a table
    cluster_eps: float = 0.012  # m, DBSCAN neighbourhood
    cluster_min_points: int = 5
    # m, a cluster this close to the grasp centre is the object. The fingers and the gripper body
    # hide a thin handle up to ~5 cm from the centre on the far side: with 4 cm that half of a held
    # hammer or spoon was dropped (bench/bench_perception_held.py: hammer Po 7.0 mm -> 2.7 mm).
    seed_radius: float = 0.06
    min_points: int = 10

    def segment(
        self,
        P_camera: np.ndarray,
        world_T_camera: np.ndarray,
        world_T_gripper: np.ndarray,
        up_world: tuple[float, float, float] = (0.0, 0.0, 1.0),
    ) -> Segmentation:
        """Pv (gripper frame) of the object held at world_T_gripper, seen in P_camera."""
        P_camera = check_cloud(P_camera, "depth points", 1)
        gripper_T_camera = np.linalg.inv(world_T_gripper) @ world_T_camera
        P = P_camera @ gripper_T_camera[:3, :3].T + gripper_T_camera[:3, 3]
        idx = np.flatnonzero(np.linalg.norm(P, axis=1) < self.radius)
        if len(idx) < self.min_points:
            raise CloudError(
                f"only {len(idx)} points within {self.radius} m of the grasp; is the object in view?"
            )
        up = world_T_gripper[:3, :3].T @ np.asarray(up_world, float)  # world up in the gripper frame
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P[idx]))
        removed = 0
        if len(idx) >= self.plane_min_points:
            (a, b, c, d), inliers = pcd.segment_plane(
                self.plane_distance, 3, self.plane_iterations, probability=1.0
            )
            n = np.array([a, b, c])
            clearance = abs(d) / np.linalg.norm(n)  # distance of the grasp centre (origin) to the plane
            faces_up = abs(n @ up) / np.linalg.norm(n) > np.cos(np.deg2rad(self.up_tolerance_deg))
            if len(inliers) >= self.plane_min_points and faces_up and clearance > self.plane_clearance:
                side = np.sign(d)  # the grasp centre's side of the plane: keep only that side, off the plane
                signed = (P[idx] @ n + d) * side / np.linalg.norm(n)
                keep = signed > self.plane_distance
                removed = int((~keep).sum())
                idx = idx[keep]
                pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P[idx]))
        if len(idx) < self.min_points:
            raise CloudError("nothing left around the grasp once the table is removed")
        labels = np.asarray(pcd.cluster_dbscan(self.cluster_eps, self.cluster_min_points))
        near = np.linalg.norm(P[idx], axis=1) < self.seed_radius
        chosen = np.unique(labels[near & (labels >= 0)])
        keep = np.isin(labels, chosen) & (labels >= 0)
        if keep.sum() < self.min_points:
            raise CloudError(f"no object found within {self.seed_radius} m of the grasp centre")
        idx = idx[keep]
        return Segmentation(P[idx], idx, removed)

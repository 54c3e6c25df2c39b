"""Task generator like the paper's (Sec. V-A): initial and desired grasps that exist on one object.

A task picks an initial grasp (a contact, its opposite point along the inward normal, an approach
angle in Theta), then a desired grasp on the same pair of faces, 1.8 to 7.8 cm away, turned by 0 to
90 degrees about the grasp line, whose gripper is free of the object, and such that both fingers
could slide straight from one to the other on their faces with the gripper free somewhere along the
way (so that a solution exists in principle, as in the paper's tasks). Everything is then expressed in
the object frame: the gripper frame at the initial grasp (origin midway between the fingertips).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.geometry import axis_angle_matrix, matrix_to_quat, reference_direction
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel

N_THETA = 36


@dataclass
class Task:
    """One planning task in the object frame: the cloud (points, normals, f) and grasps Gi, Gd."""

    points: np.ndarray
    normals: np.ndarray
    f: np.ndarray
    Gi: Grasp
    Gd: Grasp
    distance: float  # |g_i1 - g_d1| [m]
    rotation_deg: float  # rotation about the grasp line from Gi to Gd
    shape_rot: np.ndarray  # the object frame in the shape's frame: x_object = (x_shape - shape_o) @ shape_rot
    shape_o: np.ndarray

    def to_object(self, P: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points and normals of the same shape (its own frame) in this task's object frame."""
        return (P - self.shape_o) @ self.shape_rot, N @ self.shape_rot

    def cloud(self) -> ObjectCloud:
        """The task's cloud as an ObjectCloud."""
        return ObjectCloud(self.points, self.normals, self.f)


def grasp_at(
    cloud: ObjectCloud, gripper: GripperModel, i: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(g1, g2, free angles) of a grasp with finger 1 at cloud point i, or None if there is none."""
    p, a = cloud.points[i], -cloud.normals[i]
    j = int(cloud.opposite(p, a, gripper.max_opening)[0])
    if j < 0:
        return None
    w = float((cloud.points[j] - p) @ a)
    if not gripper.min_opening <= w <= gripper.max_opening:
        return None
    r = reference_direction(a)[0]
    free = gripper.free_angles(cloud.collision_points, p, a, r, w, N_THETA)
    return (p, p + w * a, free) if free.any() else None


def straight_slide_exists(cloud: ObjectCloud, gripper: GripperModel, gi, gd) -> bool:
    """Whether both fingers can slide straight from grasp gi to gd on their faces with the gripper free.

    gi, gd are (g1, g2, free angles) of grasp_at. Samples every 4 mm: both contacts on the cloud with
    the face's normal, and some free gripper angle at each sample. Makes tasks whose solution exists.
    """
    n = -(gi[1] - gi[0]) / np.linalg.norm(gi[1] - gi[0])  # outward normal of finger 1's face
    k = max(2, int(np.ceil(np.linalg.norm(gd[0] - gi[0]) / 0.004)) + 1)
    s = np.linspace(0, 1, k)[:, None]
    for a, b, normal in ((gi[0], gd[0], n), (gi[1], gd[1], -n)):
        S = a + s * (b - a)
        d, j = cloud.nearest(S)
        if np.any(d > cloud.hit_radius) or np.any(cloud.normals[j] @ normal < np.cos(np.radians(10))):
            return False
    S1, S2 = gi[0] + s * (gd[0] - gi[0]), gi[1] + s * (gd[1] - gi[1])
    a = -n
    r = reference_direction(a)[0]
    return all(
        gripper.free_angles(cloud.collision_points, p1, a, r, float(np.linalg.norm(p2 - p1)), N_THETA).any()
        for p1, p2 in zip(S1, S2, strict=True)
    )


def _grasp(g1, g2, theta: float) -> Grasp:
    a = (g2 - g1) / np.linalg.norm(g2 - g1)
    r = reference_direction(a)[0]
    return Grasp.from_frame(g1, g2, np.cos(theta) * r + np.sin(theta) * np.cross(a, r))


def make_task(
    points: np.ndarray,
    normals: np.ndarray,
    rng: np.random.Generator,
    gripper: GripperModel,
    f: np.ndarray | None = None,
    dist_range: tuple[float, float] = (0.018, 0.078),
    max_rot_deg: float = 90.0,
    tries: int = 400,
) -> Task:
    """A random task on the surface (points, normals) in its own frame; RuntimeError if none is found."""
    f = np.ones(len(points)) if f is None else f
    cloud = ObjectCloud(points, normals, f)
    step = 2 * np.pi / N_THETA
    for _ in range(tries):
        i = int(rng.integers(len(points)))
        gi = grasp_at(cloud, gripper, i)
        if gi is None:
            continue
        ni = cloud.normals[i]
        d = np.linalg.norm(cloud.points - cloud.points[i], axis=1)
        same_face = (
            (cloud.normals @ ni > np.cos(np.radians(3)))
            & (np.abs((cloud.points - cloud.points[i]) @ ni) < 0.001)
            & (d >= dist_range[0])
            & (d <= dist_range[1])
        )
        cands = np.flatnonzero(same_face)
        if len(cands) == 0:
            continue
        theta_i = float(rng.choice(np.flatnonzero(gi[2]))) * step
        Gi = _grasp(gi[0], gi[1], theta_i)
        for j in rng.choice(cands, size=min(20, len(cands)), replace=False):
            gd = grasp_at(cloud, gripper, int(j))
            if gd is None or not straight_slide_exists(cloud, gripper, gi, gd):
                continue
            # a desired angle within max_rot_deg of the initial one, free at its exact value
            delta = np.radians(rng.uniform(-max_rot_deg, max_rot_deg))
            theta_d = theta_i + delta
            k = int(np.round(theta_d / step)) % N_THETA
            if not gd[2][k]:
                continue
            Gd = _grasp(gd[0], gd[1], theta_d)
            if gripper.collisions(cloud.collision_points, Gd.g1, Gd.R, Gd.width):
                continue
            return to_object_frame(cloud.points, cloud.normals, f, Gi, Gd, abs(np.degrees(delta)))
    raise RuntimeError("no task found on this object")


def to_object_frame(P, N, f, Gi: Grasp, Gd: Grasp, rotation_deg: float) -> Task:
    """Express cloud and grasps in the gripper frame at Gi (origin midway between the fingertips)."""
    R, o = Gi.R, (Gi.g1 + Gi.g2) / 2

    def tp(x):
        return (np.asarray(x) - o) @ R

    def tq(G: Grasp) -> Grasp:
        return Grasp(tp(G.g1), tp(G.g2), matrix_to_quat(R.T @ G.R))

    gi, gd = tq(Gi), tq(Gd)
    return Task(tp(P), N @ R, f, gi, gd, float(np.linalg.norm(gd.g1 - gi.g1)), rotation_deg, R, o)


def rotate_about_line(G: Grasp, phi: float) -> Grasp:
    """G turned by phi about its grasp line (used by tests and benchmarks)."""
    return Grasp(G.g1, G.g2, matrix_to_quat(axis_angle_matrix(G.line, phi) @ G.R))


def make_tasks(shape_points, shape_normals, n: int, seed: int, gripper: GripperModel, **kw) -> list[Task]:
    """n tasks on one object with a fixed seed."""
    rng = np.random.default_rng(seed)
    return [make_task(shape_points, shape_normals, rng, gripper, **kw) for _ in range(n)]

"""Kinematic replay of a plan M from the initial grasp: errors and per-grasp validity checks."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.geometry import axis_angle_matrix, err_o_percent, err_p, matrix_to_quat, unit
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel
from dmg_planner.motions import Motion


@dataclass
class ReplayResult:
    """The grasp M reaches, its errors against the desired grasp and what went wrong on the way."""

    final: Grasp
    err_p_cm: float
    err_o_percent: float
    problems: list[str] = field(default_factory=list)

    @property
    def valid(self) -> bool:
        """True when every intermediate grasp passed the checks."""
        return not self.problems


def check_grasp(
    cloud: ObjectCloud, gripper: GripperModel, g1, g2, R, label: str, on_tol: float | None = None
) -> list[str]:
    """Problems of one grasp: a fingertip off the object, the opening out of range, the gripper in collision."""
    tol = on_tol if on_tol is not None else max(0.003, 3 * cloud.spacing)
    problems = []
    d, _ = cloud.nearest(np.array([g1, g2]))
    for name, di in zip(("finger1", "finger2"), d, strict=True):
        if di > tol:
            problems.append(f"{label}: {name} is {di * 1000:.1f} mm off the object")
    w = float(np.linalg.norm(np.subtract(g2, g1)))
    if not gripper.min_opening <= w <= gripper.max_opening + 1e-9:
        problems.append(f"{label}: opening {w * 1000:.1f} mm out of range")
    hits = gripper.collisions(cloud.collision_points, np.asarray(g1), R, w)
    if hits:
        problems.append(f"{label}: gripper touches {hits} cloud points")
    return problems


def replay(
    cloud: ObjectCloud, gripper: GripperModel, Gi: Grasp, Gd: Grasp, motions: list[Motion]
) -> ReplayResult:
    """Apply M to Gi kinematically; err_p in cm and err_o % as FACTS.md defines them."""
    g1, g2, R = Gi.g1.copy(), Gi.g2.copy(), Gi.R.copy()
    problems: list[str] = []
    for i, m in enumerate(motions):
        if m.type == "rotation":
            u = unit(g2 - g1)
            steps = max(1, int(np.ceil(abs(m.angle) / np.radians(10))))
            for s in range(1, steps + 1):  # the sweep, every 10 degrees at most
                Rs = axis_angle_matrix(u, m.angle * s / steps) @ R
                problems += check_grasp(cloud, gripper, g1, g2, Rs, f"motion {i} (rotation, step {s})")
            R = axis_angle_matrix(u, m.angle) @ R
        elif m.type == "translation":
            g1, g2 = np.asarray(m.finger1, float), np.asarray(m.finger2, float)
            problems += check_grasp(cloud, gripper, g1, g2, R, f"motion {i} (translation)")
        else:
            problems.append(f"motion {i}: unknown type {m.type!r}")
    q = matrix_to_quat(R)
    final = Grasp(g1, g2, q)
    return ReplayResult(final, 100 * err_p(g1, g2, Gd.g1, Gd.g2), err_o_percent(q, Gd.q_wxyz), problems)

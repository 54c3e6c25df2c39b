"""Grasp: fingertip contacts g1, g2 and gripper orientation Q (w, x, y, z), in the object frame."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dmg_planner.exceptions import GraspError
from dmg_planner.geometry import check_unit_quaternion, matrix_to_quat, quat_to_matrix, unit

MAX_LINE_ANGLE_DEG = 15.0  # the gripper's y axis must lie this close to g2 - g1


@dataclass
class Grasp:
    """A parallel-gripper grasp G = <g1, g2, Q> [m, unit quaternion (w, x, y, z)]."""

    g1: np.ndarray
    g2: np.ndarray
    q_wxyz: np.ndarray

    def __post_init__(self):
        self.g1 = self._point(self.g1, "g1")
        self.g2 = self._point(self.g2, "g2")
        self.q_wxyz = check_unit_quaternion(self.q_wxyz)
        if np.linalg.norm(self.g2 - self.g1) < 1e-6:
            raise GraspError("g1 and g2 coincide")

    @staticmethod
    def _point(v, name: str) -> np.ndarray:
        p = np.asarray(v, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise GraspError(f"{name} must be 3 finite numbers [m], got {v!r}")
        return p

    @property
    def R(self) -> np.ndarray:
        """Gripper orientation as a rotation matrix (columns x, y, z of the gripper frame)."""
        return quat_to_matrix(self.q_wxyz)

    @property
    def width(self) -> float:
        """Opening |g2 - g1| [m]."""
        return float(np.linalg.norm(self.g2 - self.g1))

    @property
    def line(self) -> np.ndarray:
        """Unit grasp line g2 - g1."""
        return unit(self.g2 - self.g1)

    def check_line(self) -> None:
        """GraspError unless the gripper's y axis lies along g2 - g1."""
        cos = float(self.R[:, 1] @ self.line)
        if cos < np.cos(np.radians(MAX_LINE_ANGLE_DEG)):
            raise GraspError(
                f"the orientation's y axis is {np.degrees(np.arccos(np.clip(cos, -1, 1))):.1f} deg "
                f"from the grasp line g2 - g1 (at most {MAX_LINE_ANGLE_DEG:.0f} allowed)"
            )

    def to_dict(self) -> dict:
        """{"g1": [...], "g2": [...], "q_wxyz": [...]} with plain floats."""
        return {"g1": self.g1.tolist(), "g2": self.g2.tolist(), "q_wxyz": self.q_wxyz.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Grasp:
        """A grasp from a dict with keys g1, g2, q_wxyz."""
        if not isinstance(d, dict) or not {"g1", "g2", "q_wxyz"} <= set(d):
            raise GraspError(f"a grasp needs keys g1, g2, q_wxyz; got {d!r}")
        return cls(d["g1"], d["g2"], d["q_wxyz"])

    @classmethod
    def parse(cls, text: str) -> Grasp:
        """A grasp from inline JSON or from a JSON file's path."""
        s = text.strip()
        if not s.startswith("{"):
            path = Path(s)
            if not path.is_file():
                raise GraspError(f"grasp {text!r} is neither inline JSON nor an existing file")
            s = path.read_text()
        try:
            return cls.from_dict(json.loads(s))
        except json.JSONDecodeError as e:
            raise GraspError(f"grasp is not valid JSON: {e}") from e

    @classmethod
    def from_frame(cls, g1: np.ndarray, g2: np.ndarray, z: np.ndarray) -> Grasp:
        """The grasp at contacts g1, g2 whose approach direction is (the part of z normal to) the line."""
        y = unit(np.asarray(g2, float) - np.asarray(g1, float))
        z = unit(np.asarray(z, float) - (np.asarray(z, float) @ y) * y)
        R = np.c_[np.cross(y, z), y, z]
        return cls(g1, g2, matrix_to_quat(R))

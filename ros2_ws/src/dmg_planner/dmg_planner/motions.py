"""Motion: one in-hand motion of a plan M, a rotation about the grasp line or a translation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Motion:
    """A rotation by `angle` about finger2 - finger1, or a translation to new contacts (Q fixed)."""

    type: str  # "rotation" or "translation"
    angle: float = 0.0
    finger1: np.ndarray | None = None
    finger2: np.ndarray | None = None
    push_point: np.ndarray | None = None
    push_direction: np.ndarray | None = None
    certainty: float = 1.0

    def to_dict(self) -> dict:
        """The motion as in dmg-plan's JSON output."""
        if self.type == "rotation":
            return {"type": "rotation", "angle": float(self.angle)}
        return {
            "type": "translation",
            "finger1": np.asarray(self.finger1).tolist(),
            "finger2": np.asarray(self.finger2).tolist(),
            "push_point": np.asarray(self.push_point).tolist(),
            "push_direction": np.asarray(self.push_direction).tolist(),
            "certainty": float(self.certainty),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Motion:
        """The inverse of to_dict."""
        if d["type"] == "rotation":
            return cls("rotation", angle=float(d["angle"]))
        return cls(
            "translation",
            finger1=np.asarray(d["finger1"], float),
            finger2=np.asarray(d["finger2"], float),
            push_point=np.asarray(d["push_point"], float),
            push_direction=np.asarray(d["push_direction"], float),
            certainty=float(d.get("certainty", 1.0)),
        )

"""Messages to the executor's core types and back; quaternions are reordered only here (and in the planner's)."""

from __future__ import annotations

import numpy as np

from dmg_executor.push import MotionType
from dmg_planner.exceptions import PlannerError
from dmg_planner.geometry import matrix_to_quat, quat_to_matrix
from dmg_planner.motions import Motion
from dmg_planner.planner_node import grasp_from_msg, grasp_to_msg, motion_to_msg  # noqa: F401 (re-exported)


def pose_to_msg(T: np.ndarray, frame: str, stamp):
    """A geometry_msgs/PoseStamped of the 4x4 pose T in `frame` at `stamp` (builtin_interfaces/Time)."""
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in T[:3, 3])
    w, x, y, z = matrix_to_quat(T[:3, :3])
    msg.pose.orientation.w, msg.pose.orientation.x = float(w), float(x)
    msg.pose.orientation.y, msg.pose.orientation.z = float(y), float(z)
    return msg


def pose_from_msg(msg) -> np.ndarray:
    """The 4x4 pose of a geometry_msgs/PoseStamped."""
    p, o = msg.pose.position, msg.pose.orientation
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quat_to_matrix([o.w, o.x, o.y, o.z]), [p.x, p.y, p.z]
    return T


def motion_from_msg(m) -> Motion:
    """A core Motion from a dmg_msgs/InHandMotion; ValueError for an unknown type or non-finite values."""
    if m.type == MotionType.ROTATION:
        if not np.isfinite(m.angle):
            raise ValueError(f"rotation angle {m.angle} is not finite")
        return Motion("rotation", angle=float(m.angle))
    if m.type != MotionType.TRANSLATION:
        raise ValueError(f"unknown motion type {m.type}; use ROTATION=0 or TRANSLATION=1")
    vec = {k: np.array([getattr(m, k).x, getattr(m, k).y, getattr(m, k).z], float) for k in
           ("finger1", "finger2", "push_point", "push_direction")}  # fmt: skip
    if not all(np.all(np.isfinite(v)) for v in vec.values()):
        raise ValueError("a translation has non-finite contacts, push point or direction")
    n = np.linalg.norm(vec["push_direction"])
    if abs(n - 1.0) > 1e-3:
        raise ValueError(f"push_direction must be a unit vector, its norm is {n:.4f}")
    return Motion("translation", certainty=float(m.certainty), **vec)


def motions_from_msgs(msgs) -> list[Motion]:
    """Core Motions of a plan; ValueError names the first bad one."""
    out = []
    for i, m in enumerate(msgs):
        try:
            out.append(motion_from_msg(m))
        except (ValueError, PlannerError) as e:
            raise ValueError(f"motion {i}: {e}") from None
    return out

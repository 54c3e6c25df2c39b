"""Push tasks for the simulator: the planner's task generator on a YCB stand-in, held at the pushing pose.

A task (dmg_planner.tasks, like the paper's Sec. V-A) gives an initial grasp Gi (the identity grasp of
its object frame O), a desired grasp Gd and the object's cloud in O. Here the holding gripper holds the
true mesh at Gi with its tcp at sim.hold_pose(), the pusher waits above it (sim.HOLD_ARMS), so
H_T_mesh = O_T_shape of the task.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmg_perception.shapes import Shape, ycb_shape
from dmg_planner.gripper import GripperModel
from dmg_planner.tasks import Task, make_tasks


@dataclass
class PushTask:
    """One task to execute: the shape, the planner's task in its object frame and the object's pose in the holder."""

    name: str
    shape: Shape
    task: Task
    H_T_mesh: np.ndarray  # the true mesh in the holding tcp at the start (= O_T_shape)


def O_T_shape(T: Task) -> np.ndarray:
    """The shape's frame in the task's object frame: x_O = (x_shape - shape_o) @ shape_rot."""
    M = np.eye(4)
    M[:3, :3] = T.shape_rot.T
    M[:3, 3] = -T.shape_rot.T @ T.shape_o
    return M


def push_tasks(
    name: str, n: int, seed: int = 0, points: int = 20000, gripper: GripperModel | None = None
) -> list[PushTask]:
    """n tasks on the YCB stand-in `name` (gelatin_box, potted_meat_can, hammer, ...) for a holding
    gripper (None: the YuMi's)."""
    shape = ycb_shape(name)
    P, N = shape.sample_surface(points, rng=seed + 1)
    tasks = make_tasks(P, N, n, seed, gripper or GripperModel.from_config())
    return [PushTask(name, shape, T, O_T_shape(T)) for T in tasks]

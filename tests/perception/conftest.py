"""Fixtures of perception tests: the YuMi holding a hammer in front of the Kinect, rendered with the truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import pytest

from dmg_perception.camera import Camera
from dmg_perception.scene import RenderedFrame, render_frame
from dmg_perception.shapes import pose, ycb_shape

# Right arm in front of the body, gripper 1.1 m from the Kinect, the YCB hammer's handle between the fingers.
FINGER = 0.0145  # per finger: the handle's radius
tcp_T_hammer = pose((0.05, 0.0, 0.0))  # noqa: N816  # handle axis along the gripper's x, through the grasp centre


@dataclass
class HeldObjectScene:
    """A rendered frame with what produced it."""

    q: np.ndarray
    camera: Camera
    world_T_camera: np.ndarray  # noqa: N815
    world_T_tcp: np.ndarray  # noqa: N815
    shapes: list
    frame: RenderedFrame
    model: object
    collision_model: object


def _scene(with_table_and_clutter: bool) -> HeldObjectScene:
    import yumi_description as yd

    model, cm, _ = yd.load_models()
    data = model.createData()
    q = yd.configuration(model, right=yd.RIGHT_ARM_IN_VIEW, left=yd.NEUTRAL["left"], finger=FINGER)
    world_T_camera = yd.frame_pose(model, data, q, yd.CAMERA_FRAME)
    world_T_tcp = yd.frame_pose(model, data, q, "gripper_r_tcp")
    shapes = yd.link_shapes(model, cm, q, skip_links=yd.CAMERA_LINKS)
    camera = Camera.from_yaml(yd.config_path("kinect"))
    clutter = []
    if with_table_and_clutter:  # a side table 14 cm under the grasp and a box on it
        x, y, z = world_T_tcp[:3, 3]
        slab = o3d.geometry.TriangleMesh.create_box(0.8, 0.8, 0.02).translate((-0.4, -0.4, -0.02))
        clutter = [
            (slab, pose((x, y, z - 0.14))),
            (ycb_shape("gelatin_box").mesh(), pose((x + 0.12, y + 0.1, z - 0.125))),
        ]
    frame = render_frame(
        camera,
        np.linalg.inv(world_T_camera),
        shapes,
        [(ycb_shape("hammer").mesh(), world_T_tcp @ tcp_T_hammer)],
        clutter,
        rng=np.random.default_rng(0),
    )
    return HeldObjectScene(q, camera, world_T_camera, world_T_tcp, shapes, frame, model, cm)


@pytest.fixture(scope="session")
def held_hammer() -> HeldObjectScene:
    """The robot holding the hammer, nothing else in view but the robot and the room's floor."""
    return _scene(False)


@pytest.fixture(scope="session")
def held_hammer_cluttered() -> HeldObjectScene:
    """The same with a side table and a box on it near the hammer."""
    return _scene(True)

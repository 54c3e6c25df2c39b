"""Fixtures of perception tests: the YuMi holding a hammer in front of the Kinect, rendered with the truth.

`held_hammer` renders the robot exactly where the model says it is; `held_hammer_miscalibrated`
renders it as a real robot stands, off its model: the Kinect 2 to 3 mm and half a degree from its
calibrated pose and every arm joint 0.06 to 0.11 degrees from its reading, while the scene keeps
the nominal q, camera pose and shapes the perception computes from the joint states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import pytest

from dmg_perception.camera import Camera
from dmg_perception.primitives import primitive_mesh
from dmg_perception.scene import ROBOT, RenderedFrame, render_frame
from dmg_perception.shapes import pose, ycb_shape

# Right arm in front of the body, gripper 1.1 m from the Kinect, the YCB hammer's handle between the fingers.
FINGER = 0.0145  # per finger: the handle's radius
tcp_T_hammer = pose((0.05, 0.0, 0.0))  # noqa: N816  # handle axis along the gripper's x, through the grasp centre
# the real camera in the calibrated one's frame: 2 to 3 mm off and 0.5 degrees about a tilted axis
CAMERA_ERROR = (np.array([0.002, -0.001, 0.001]), np.array([1.0, 1.0, 0.3]), 0.5)
JOINT_OFFSETS = np.radians([0.11, -0.09, 0.09, -0.06, 0.11, -0.09, 0.09])  # rad, added to each arm's readings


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
    gripper_pixels: np.ndarray | None = None  # (H, W) bool: robot pixels that see a gripper link


def shape_at_pixels(camera: Camera, camera_T_world: np.ndarray, shapes) -> np.ndarray:
    """(H, W) index of the robot shape each pixel sees first (-1: none), the shapes exactly as they are."""
    scene = o3d.t.geometry.RaycastingScene()
    ids = []
    for s in shapes:
        V, F = primitive_mesh(s.kind, tuple(s.size))
        T = camera_T_world @ s.world_T_shape
        V = (V @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
        ids.append(scene.add_triangles(o3d.core.Tensor(V), o3d.core.Tensor(F.astype(np.uint32))))
    d = camera.directions.reshape(-1, 3)
    hit = scene.cast_rays(o3d.core.Tensor(np.c_[np.zeros_like(d), d].astype(np.float32)))
    g = hit["geometry_ids"].numpy().astype(np.int64).reshape(camera.height, camera.width)
    lut = np.full(max(ids) + 2, -1)
    lut[ids] = np.arange(len(ids))
    return lut[np.minimum(g, len(lut) - 1)]


def _scene(with_table_and_clutter: bool, miscalibrated: bool = False) -> HeldObjectScene:
    import yumi_description as yd
    from dmg_planner.geometry import axis_angle_matrix

    model, cm, _ = yd.load_models()
    data = model.createData()
    q = yd.configuration(model, right=yd.RIGHT_ARM_IN_VIEW, left=yd.NEUTRAL["left"], finger=FINGER)
    world_T_camera = yd.frame_pose(model, data, q, yd.CAMERA_FRAME)
    world_T_tcp = yd.frame_pose(model, data, q, "gripper_r_tcp")
    shapes = yd.link_shapes(model, cm, q, skip_links=yd.CAMERA_LINKS)
    camera = Camera.from_yaml(yd.config_path("kinect"))
    true_T_camera, true_T_tcp, true_shapes = world_T_camera, world_T_tcp, shapes
    if miscalibrated:  # where the robot really is; the scene keeps what its model says
        dt, axis, deg = CAMERA_ERROR
        error = pose(dt)
        error[:3, :3] = axis_angle_matrix(axis / np.linalg.norm(axis), np.radians(deg))
        true_T_camera = world_T_camera @ error
        q_true = q.copy()
        for side in ("right", "left"):
            for name, offset in zip(yd.ARM_JOINTS[side], JOINT_OFFSETS, strict=True):
                q_true[model.idx_qs[model.getJointId(name)]] += offset
        true_T_tcp = yd.frame_pose(model, data, q_true, "gripper_r_tcp")
        true_shapes = yd.link_shapes(model, cm, q_true, skip_links=yd.CAMERA_LINKS)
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
        np.linalg.inv(true_T_camera),
        true_shapes,
        [(ycb_shape("hammer").mesh(), true_T_tcp @ tcp_T_hammer)],
        clutter,
        rng=np.random.default_rng(0),
    )
    link = shape_at_pixels(camera, np.linalg.inv(true_T_camera), true_shapes)
    gripper = np.array([s.link.startswith("gripper_") for s in true_shapes] + [False])[link]
    return HeldObjectScene(
        q, camera, world_T_camera, world_T_tcp, shapes, frame, model, cm, gripper & (frame.labels == ROBOT)
    )


@pytest.fixture(scope="session")
def held_hammer() -> HeldObjectScene:
    """The robot holding the hammer, nothing else in view but the robot and the room's floor."""
    return _scene(False)


@pytest.fixture(scope="session")
def held_hammer_cluttered() -> HeldObjectScene:
    """The same with a side table and a box on it near the hammer."""
    return _scene(True)


@pytest.fixture(scope="session")
def held_hammer_miscalibrated() -> HeldObjectScene:
    """The robot holding the hammer as a real one stands, off its model (see the module docstring)."""
    return _scene(False, miscalibrated=True)

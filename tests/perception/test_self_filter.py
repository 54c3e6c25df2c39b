"""Robot self-filter on rendered frames where the truth of each pixel is known."""

import numpy as np
import pytest

from dmg_perception.camera import Camera, depth_to_meters, depth_to_points
from dmg_perception.exceptions import CameraError
from dmg_perception.scene import OBJECT, ROBOT
from dmg_perception.self_filter import SelfFilter


def test_removes_the_robot_and_keeps_the_held_object(held_hammer):
    s = held_hammer
    f = SelfFilter(s.camera).apply(s.frame.depth, s.shapes, np.linalg.inv(s.world_T_camera))
    robot, obj = s.frame.labels == ROBOT, s.frame.labels == OBJECT
    assert robot.sum() > 10000 and obj.sum() > 1000
    assert f.mask[robot].mean() > 0.99
    assert 1 - f.mask[obj].mean() > 0.95  # the hammer survives, also where the fingers touch it
    assert np.isnan(f.depth[f.mask]).all()
    assert np.array_equal(f.depth[~f.mask], s.frame.depth[~f.mask], equal_nan=True)


def test_a_large_margin_on_the_gripper_eats_the_object(held_hammer):
    """The small gripper margin is what keeps the object: with realtime_urdf_filter's 5 cm everywhere it goes."""
    s = held_hammer
    camera_T_world = np.linalg.inv(s.world_T_camera)
    obj = s.frame.labels == OBJECT
    lost_default = SelfFilter(s.camera).apply(s.frame.depth, s.shapes, camera_T_world).mask[obj].mean()
    coarse = SelfFilter(s.camera, gripper_margin=0.05, gripper_padding=0.01)
    lost_coarse = coarse.apply(s.frame.depth, s.shapes, camera_T_world).mask[obj].mean()
    assert lost_coarse > 0.05 and lost_coarse > 2 * lost_default


def test_no_robot_no_mask(held_hammer):
    s = held_hammer
    f = SelfFilter(s.camera).apply(s.frame.depth, [], np.linalg.inv(s.world_T_camera))
    assert not f.mask.any()


def test_bad_depth_images():
    cam = Camera()
    sf = SelfFilter(cam)
    with pytest.raises(CameraError):
        sf.apply(np.zeros((10, 10), np.float32), [], np.eye(4))
    with pytest.raises(CameraError):
        depth_to_meters(np.zeros((0, 0), np.uint16), "16UC1")
    with pytest.raises(CameraError):
        depth_to_meters(np.zeros((4, 4), np.uint8), "8UC3")
    all_nan = np.full((cam.height, cam.width), np.nan, np.float32)
    assert not sf.apply(all_nan, [], np.eye(4)).mask.any()
    P, idx = depth_to_points(all_nan, cam)
    assert len(P) == 0 and len(idx) == 0


def test_depth_encodings_agree():
    cam = Camera()
    mm = np.zeros((cam.height, cam.width), np.uint16)
    mm[100, 200], mm[300, 10] = 1234, 5000  # 5 m is beyond the Kinect's range
    m = depth_to_meters(mm, "16UC1")
    assert m[100, 200] == pytest.approx(1.234) and np.isnan(m[0, 0])
    P, idx = depth_to_points(m, cam)
    assert len(P) == 1 and idx[0] == 100 * cam.width + 200
    assert P[0] == pytest.approx(
        [(200 - cam.cx) / cam.fx * 1.234, (100 - cam.cy) / cam.fy * 1.234, 1.234], abs=1e-6
    )
    P2, _ = depth_to_points(depth_to_meters(m, "32FC1"), cam)
    assert np.allclose(P, P2)

"""Robot self-filter on rendered frames where the truth of each pixel is known.

On `held_hammer` the robot stands exactly where its model says; on `held_hammer_miscalibrated` it
stands as a real one does, off its model by a camera calibration error (2 to 3 mm, 0.5 degrees) and
joint offsets (0.06 to 0.11 degrees): there the margins are what removes it.
"""

import numpy as np
import pytest

from dmg_perception.camera import Camera, depth_to_meters, depth_to_points
from dmg_perception.exceptions import CameraError
from dmg_perception.scene import OBJECT, ROBOT
from dmg_perception.self_filter import SelfFilter


def removed(scene, **settings) -> tuple[float, float, float]:
    """Shares of the robot's body pixels and of its gripper pixels the filter removes, and of the
    hammer's it keeps, on a scene, with the filter's defaults but for `settings`."""
    s = scene
    f = SelfFilter(s.camera, **settings).apply(s.frame.depth, s.shapes, np.linalg.inv(s.world_T_camera))
    robot, obj = s.frame.labels == ROBOT, s.frame.labels == OBJECT
    body, gripper = robot & ~s.gripper_pixels, s.gripper_pixels
    assert body.sum() > 10000 and gripper.sum() > 1000 and obj.sum() > 1000
    return f.mask[body].mean(), f.mask[gripper].mean(), 1 - f.mask[obj].mean()


def test_removes_the_robot_and_keeps_the_held_object(held_hammer):
    s = held_hammer
    f = SelfFilter(s.camera).apply(s.frame.depth, s.shapes, np.linalg.inv(s.world_T_camera))
    robot, obj = s.frame.labels == ROBOT, s.frame.labels == OBJECT
    assert robot.sum() > 10000 and obj.sum() > 1000
    assert f.mask[robot].mean() > 0.99
    assert 1 - f.mask[obj].mean() > 0.95  # the hammer survives, also where the fingers touch it
    assert np.isnan(f.depth[f.mask]).all()
    assert np.array_equal(f.depth[~f.mask], s.frame.depth[~f.mask], equal_nan=True)


def test_the_depth_margin_removes_a_miscalibrated_robot_body(held_hammer_miscalibrated):
    """The 5 cm margin takes the body where the real robot stands nearer the camera than its model.

    Planted bug caught: the margin not applied off the grippers (margin=0: 98.5 % of the body pixels
    removed, 1.5 % left in view; padding alone does not cover a 0.5 degree error)."""
    body, _, kept = removed(held_hammer_miscalibrated)
    assert body > 0.995 and kept > 0.95  # measured 99.9 % and 97.7 %
    assert removed(held_hammer_miscalibrated, margin=0.0)[0] < 0.99
    assert removed(held_hammer_miscalibrated, padding=0.0)[0] < 0.99  # nor the margin without padding


def test_the_gripper_margin_removes_the_gripper_through_the_depth_noise(held_hammer):
    """Planted bug caught: the gripper links filtered with no margin (1 mm Kinect noise leaves 3.5 % of
    their pixels, on the fingers beside the hammer)."""
    _, gripper, _ = removed(held_hammer)
    assert gripper > 0.999
    assert removed(held_hammer, gripper_margin=0.0)[1] < 0.98


def test_on_a_miscalibrated_gripper_a_wider_gripper_margin_removes_more(held_hammer_miscalibrated):
    """gripper_margin matters once the robot is off its model: the real gripper stands up to 2 cm in
    front of the model's. Measured: 0 mm 55 %, 6 mm (the default) 61 %, 20 mm 88 % of its pixels.
    Planted bug caught: gripper_margin ignored (the default margin, or none, on every link)."""
    _, at0, _ = removed(held_hammer_miscalibrated, gripper_margin=0.0)
    _, default, kept = removed(held_hammer_miscalibrated)
    _, at20, kept20 = removed(held_hammer_miscalibrated, gripper_margin=0.02)
    assert at0 < default < at20 and at20 - at0 > 0.2
    assert kept > 0.95 and kept20 > 0.95


def test_realtime_urdf_filters_5_cm_margin_and_1_cm_padding_on_the_gripper_eat_the_hammer(held_hammer):
    """The small gripper margin and padding are what keep the object: with realtime_urdf_filter's 5 cm
    and the 1 cm padding of the other links on the grippers too, it goes."""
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

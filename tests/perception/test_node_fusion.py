"""perception_node with fuse_frames: it fuses the views of the object standing still, says when it
has seen enough, publishes Po once per still period, and starts anew when the robot moves."""

import time

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2

import yumi_description as yd
from dmg_executor.sim import HeldObjectSim
from dmg_msgs.srv import CompleteShape
from dmg_perception.cloud_msg import msg_to_columns
from dmg_perception.shapes import pose, ycb_shape

FUSE = 4


@pytest.fixture
def perception(launch_node):
    args = ["-p", f"fuse_frames:={FUSE}", "-p", "stable_tol:=0.0", "-p", "completion_period:=0.05"]
    return launch_node(
        ["perception_node", "--ros-args", *args],
        ready_service=(CompleteShape, "/perception/complete_shape"),
        timeout=60.0,
    )


def test_po_once_the_still_object_is_seen_enough_and_anew_after_a_motion(perception, ros_client_node):
    """Bug it catches: Po published per frame (the former behaviour) or before fuse_frames views,
    more than once per still period, or never again after the robot moved."""
    node = ros_client_node
    sim = HeldObjectSim(ycb_shape("hammer"), pose((0.05, 0.0, 0.0)))
    rng = np.random.default_rng(5)
    depths = [sim.depth_image(0, rng) for _ in range(3)]
    got = {"pv": [], "po": []}
    node.create_subscription(PointCloud2, "/perception/visible_cloud", got["pv"].append, 50)
    node.create_subscription(PointCloud2, "/perception/completed_cloud", got["po"].append, 5)
    pub_info = node.create_publisher(CameraInfo, "/kinect/depth/camera_info", 5)
    pub_js = node.create_publisher(JointState, "/joint_states", 50)
    pub_depth = node.create_publisher(Image, "/kinect/depth/image_raw", 5)

    def send(k: int, q: np.ndarray) -> None:
        """One frame (depth k of the three) at configuration q; wait until its Pv is out."""
        n = len(got["pv"])
        stamp = node.get_clock().now().to_msg()
        info, depth = sim.camera_info(0), depths[k % len(depths)]
        info.header.stamp = depth.header.stamp = stamp
        js = JointState(name=list(yd.JOINT_STATE_NAMES), position=yd.joint_positions(sim.model, q))
        js.header.stamp = stamp
        pub_info.publish(info)
        pub_js.publish(js)
        settle(0.1)
        pub_depth.publish(depth)  # once: each depth image is one view
        deadline = time.monotonic() + 20
        while len(got["pv"]) == n and time.monotonic() < deadline:
            node.test_executor.spin_once(timeout_sec=0.1)
        assert len(got["pv"]) == n + 1, perception.output()

    def settle(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            node.test_executor.spin_once(timeout_sec=0.1)

    deadline = time.monotonic() + 20
    while not all(p.get_subscription_count() for p in (pub_info, pub_js, pub_depth)):
        assert time.monotonic() < deadline, "perception_node does not subscribe"
        settle(0.1)
    for k in range(FUSE - 1):
        send(k, sim.q)
    settle(3.0)
    assert not got["po"], "Po before fuse_frames views"
    for k in range(FUSE - 1, 3 * FUSE):
        send(k, sim.q)
        settle(0.5)
    deadline = time.monotonic() + 20
    while not got["po"] and time.monotonic() < deadline:
        settle(0.2)
    assert len(got["po"]) == 1, (len(got["po"]), perception.output())
    po = msg_to_columns(got["po"][0])
    assert len(po["x"]) > len(msg_to_columns(got["pv"][-1])["x"])  # completed: more than the view
    assert "seen enough" in perception.output()
    moved = sim.q.copy()
    moved[0] += 0.002  # the right arm's first joint: the gripper moves by about 1 mm
    for k in range(2 * FUSE):
        send(k, moved)
        settle(0.3)
    deadline = time.monotonic() + 20
    while len(got["po"]) < 2 and time.monotonic() < deadline:
        settle(0.2)
    assert len(got["po"]) == 2, perception.output()
    assert "moved" in perception.output()

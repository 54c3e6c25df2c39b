"""perception_node on bad input (issue 15): partial joint states, bad camera_info, huge images, stamps going back.

One node process takes every case in turn, on the rendered frame of the robot holding the hammer;
each refusal is waited for in the node's log (no sleeps or timings decide a result), and after each
the node must still turn a good frame into Pv.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.time import Time
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2

from dmg_msgs.srv import CompleteShape
from dmg_perception.cloud_msg import fill_image
from dmg_perception.shapes import ycb_shape
from dmg_perception.views import partial_view

from .test_node import SERVICE, _camera_info, _joint_state, request

TIMEOUT = 60.0  # s, for anything to happen on two shared cores; never reached when all is well


class Stream:
    """Publishes the rendered frame (camera_info, joint_states, depth) and keeps what the node sends back."""

    def __init__(self, node, scene, perception):
        self.node, self.scene, self.perception = node, scene, perception
        self.pv: list[PointCloud2] = []
        self.po: list[PointCloud2] = []
        node.create_subscription(PointCloud2, "/perception/visible_cloud", self.pv.append, 5)
        node.create_subscription(PointCloud2, "/perception/completed_cloud", self.po.append, 5)
        self.pub_info = node.create_publisher(CameraInfo, "/kinect/depth/camera_info", 5)
        self.pub_js = node.create_publisher(JointState, "/joint_states", 50)
        self.pub_depth = node.create_publisher(Image, "/kinect/depth/image_raw", 5)
        self.depth = np.nan_to_num(scene.frame.depth * 1000, nan=0).astype(np.uint16)
        self.shift_ns = 0  # stamps are the clock's now plus this (negative: a bag played again)

    def send(self, info=None, joints=None, depth=None) -> None:
        """One frame; joints(js) may edit the joint state before it goes out."""
        now = self.node.get_clock().now().nanoseconds + self.shift_ns
        stamp = Time(nanoseconds=now).to_msg()
        self.pub_info.publish(info or _camera_info(self.scene))
        js = _joint_state(self.scene, stamp)
        self.pub_js.publish(joints(js) if joints else js)
        img = self.depth if depth is None else depth
        self.pub_depth.publish(fill_image(Image(), img, "16UC1", "kinect_depth_optical_frame", stamp))
        self.node.test_executor.spin_once(timeout_sec=0.1)

    def until(self, done, what: str, **frame) -> None:
        """Send frames until done() is true; fail with the node's log after TIMEOUT."""
        deadline = time.monotonic() + TIMEOUT
        while not done():
            assert self.perception.proc.poll() is None, self.perception.output()
            if time.monotonic() > deadline:
                pytest.fail(f"{what} did not happen within {TIMEOUT} s:\n{self.perception.output()}")
            self.send(**frame)

    def logged(self, text: str, **frame) -> None:
        """Send frames until the node's log has `text` (counted from now)."""
        start = len(self.perception.output())
        self.until(lambda: text in self.perception.output()[start:], f"log {text!r}", **frame)

    def good_pv(self) -> None:
        """A good frame still gives Pv."""
        n = len(self.pv)
        self.until(lambda: len(self.pv) > n, "a Pv of a good frame")


def without(*names: str):
    def edit(js: JointState) -> JointState:
        keep = [i for i, n in enumerate(js.name) if n not in names]
        js.name = [js.name[i] for i in keep]
        js.position = [js.position[i] for i in keep]
        return js

    return edit


def set_max_pixels(call, value: int) -> None:
    p = Parameter(
        name="max_pixels", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    )
    res = call(SetParameters, "/perception/set_parameters", SetParameters.Request(parameters=[p]))
    assert res.results[0].successful, res.results[0].reason


@pytest.fixture
def stream(launch_node, ros_client_node, held_hammer):
    perception = launch_node(
        ["perception_node", "--ros-args", "-p", "completion_period:=0.5", "-p", "iterations:=5"],
        ready_service=(CompleteShape, SERVICE),
        timeout=TIMEOUT,
    )
    return Stream(ros_client_node, held_hammer, perception)


def test_partial_joint_states_bad_camera_info_and_huge_images_are_refused(stream, call):
    import yumi_description as yd

    # a joint state naming only the right arm: the left arm used to be 0 and the frame filtered anyway
    right_only = without(*yd.ARM_JOINTS["left"], *yd.GRIPPER_JOINTS["left"])
    refused = "joint state lacks 9 of the 18 joints of the robot model (yumi_joint_1_l, "
    stream.until(lambda: stream.pv or refused in stream.perception.output(), "a refusal", joints=right_only)
    assert not stream.pv, "a frame with the left arm at 0 was filtered and published"
    # a driver that leaves out the fingers' mimic joints is fine: they take their driver's value
    stream.until(lambda: stream.pv, "a Pv without the mimic joints", joints=without("gripper_r_joint_m"))
    # camera_info with fx NaN, fy 0, cx inf: ignored (fx NaN used to be taken), the old camera kept
    for i, value, word in ((0, math.nan, "fx=nan"), (4, 0.0, "fy=0"), (2, math.inf, "cx=inf")):
        bad = _camera_info(stream.scene)
        bad.k[i] = value
        stream.logged(word, info=bad)
    stream.good_pv()
    # an image of another size than the camera
    stream.logged(
        "depth image is 512x424 but camera_info says 640x424", info=_camera_info(stream.scene, width=640)
    )
    # above max_pixels: the frame and the camera_info are refused before any work
    set_max_pixels(call, 100_000)
    n = len(stream.pv)
    stream.logged("depth image is 512x424 = 217,088 pixels, above max_pixels=100,000")
    stream.logged("camera_info is 512x424 = 217,088 pixels, above max_pixels=100,000")
    assert len(stream.pv) == n
    set_max_pixels(call, 1920 * 1080)
    stream.good_pv()
    # beta inf in a request: refused with the reason (it used to end in an internal error)
    req = request(partial_view(ycb_shape("hammer"), np.random.default_rng(2)))
    req.beta = math.inf
    res = call(CompleteShape, SERVICE, req)
    assert not res.success and "beta must be a finite number" in res.message
    assert stream.perception.proc.poll() is None


def test_stamps_going_back_restart_completion(stream):
    stream.until(lambda: stream.po, "a first Po")
    first = stream.po[-1].header.stamp.sec
    stream.shift_ns = -100 * 10**9  # the same session played again: 100 s earlier
    stream.logged("depth stamps went back")
    # completion carries on in the new timeline (it used to wait until the stamps passed the old ones)
    stream.until(lambda: stream.po[-1].header.stamp.sec < first - 50, "a Po of the replayed timeline")
    assert "joint_states stamps went back" in stream.perception.output()
    assert stream.perception.proc.poll() is None


def test_a_depth_frame_that_comes_before_its_camera_info_and_joint_state_waits_for_them(stream):
    """Topics arrive in no set order: a bag's first depth frame can reach the node before the camera_info
    and the joint state of its time. It waits for them instead of being skipped, and the first Pv is that
    frame's. Catches the frame dropped ("no camera_info yet"), which made the bag replay test miss the
    bag's first frame now and then."""
    s = stream
    stamp = Time(nanoseconds=s.node.get_clock().now().nanoseconds).to_msg()
    depth = fill_image(Image(), s.depth, "16UC1", "kinect_depth_optical_frame", stamp)
    start = len(s.perception.output())
    deadline = time.monotonic() + TIMEOUT
    while "a depth frame waits" not in s.perception.output()[start:]:  # the depth frame alone
        assert time.monotonic() < deadline, s.perception.output()
        s.pub_depth.publish(depth)
        s.node.test_executor.spin_once(timeout_sec=0.1)
    while not s.pv:  # then its joint state and camera_info, no other depth frame
        assert time.monotonic() < deadline and s.perception.proc.poll() is None, s.perception.output()
        s.pub_js.publish(_joint_state(s.scene, stamp))
        s.pub_info.publish(_camera_info(s.scene))
        s.node.test_executor.spin_once(timeout_sec=0.1)
    assert (s.pv[0].header.stamp.sec, s.pv[0].header.stamp.nanosec) == (stamp.sec, stamp.nanosec)

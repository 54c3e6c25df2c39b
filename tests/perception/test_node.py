"""perception_node across processes: topics on a rendered frame, the completion service, bad input survives."""

import time

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2

from dmg_msgs.srv import CompleteShape
from dmg_perception.cloud_msg import PO_FIELDS, cloud_to_msg, fill_image, msg_to_columns, xyz_columns
from dmg_perception.shapes import ycb_shape
from dmg_perception.views import partial_view

SERVICE = "/perception/complete_shape"


@pytest.fixture
def perception(launch_node):
    return launch_node(
        ["perception_node", "--ros-args", "-p", "completion_period:=0.5", "-p", "iterations:=20"],
        ready_service=(CompleteShape, SERVICE),
        timeout=60.0,
    )


def request(P: np.ndarray, object_class: str = "hammer", iterations: int = 10) -> CompleteShape.Request:
    req = CompleteShape.Request()
    cloud_to_msg(req.partial, xyz_columns(P), "object")
    req.object_class = object_class
    req.iterations = iterations
    return req


def test_completion_service_and_bad_requests(perception, call):
    Pv = partial_view(ycb_shape("hammer"), np.random.default_rng(2))
    res = call(CompleteShape, SERVICE, request(Pv))
    assert res.success, res.message
    cols = msg_to_columns(res.completed)
    assert tuple(f.name for f in res.completed.fields) == PO_FIELDS
    assert res.visible_points > len(Pv) and res.reconstructed_points > len(Pv)
    assert len(cols["x"]) == res.visible_points + res.reconstructed_points
    assert set(np.round(cols["certainty"], 3)) == {0.9, 0.5}
    for bad, cls, words in [
        (np.zeros((0, 3)), "hammer", "points"),
        (np.full((50, 3), np.nan), "hammer", "finite"),
        (Pv, "teapot", "teapot"),
    ]:
        res = call(CompleteShape, SERVICE, request(bad, cls))
        assert not res.success and words in res.message
    res = call(CompleteShape, SERVICE, request(Pv, "hammer", iterations=10**6))
    assert not res.success and "iterations" in res.message
    assert call(CompleteShape, SERVICE, request(Pv, "hammer")).success  # still alive and well
    assert perception.proc.poll() is None


def _camera_info(scene, width=None) -> CameraInfo:
    c = scene.camera
    info = CameraInfo()
    info.header.frame_id = "kinect_depth_optical_frame"
    info.width, info.height = width or c.width, c.height
    info.k = [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
    return info


def _joint_state(scene, stamp) -> JointState:
    import yumi_description as yd

    js = JointState()
    js.header.stamp = stamp
    js.name = list(yd.JOINT_STATE_NAMES)
    js.position = [float(v) for v in yd.joint_positions(scene.model, scene.q)]
    return js


def test_topics_on_a_rendered_frame_and_bad_frames(perception, ros_client_node, call, held_hammer):
    node = ros_client_node
    got: dict[str, list] = {"pv": [], "po": [], "mask": []}
    arrivals: list[tuple[str, float]] = []  # (topic, stamp) in the order they arrive

    def keep(kind: str):
        def cb(msg):
            got[kind].append(msg)
            arrivals.append((kind, msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec))

        return cb

    node.create_subscription(PointCloud2, "/perception/visible_cloud", keep("pv"), 5)
    node.create_subscription(PointCloud2, "/perception/completed_cloud", keep("po"), 5)
    node.create_subscription(Image, "/perception/mask", got["mask"].append, 5)
    pub_info = node.create_publisher(CameraInfo, "/kinect/depth/camera_info", 5)
    pub_js = node.create_publisher(JointState, "/joint_states", 50)
    pub_depth = node.create_publisher(Image, "/kinect/depth/image_raw", 5)
    depth_mm = np.nan_to_num(held_hammer.frame.depth * 1000, nan=0).astype(np.uint16)

    def send(depth: np.ndarray, encoding: str, info: CameraInfo, seconds: float = 3.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            stamp = node.get_clock().now().to_msg()
            pub_info.publish(info)
            pub_js.publish(_joint_state(held_hammer, stamp))
            pub_depth.publish(fill_image(Image(), depth, encoding, "kinect_depth_optical_frame", stamp))
            node.test_executor.spin_once(timeout_sec=0.2)

    # bad frames first: the node must shrug them off
    send(np.zeros((0, 0), np.uint16), "16UC1", _camera_info(held_hammer), 1.0)
    send(np.full(depth_mm.shape, np.nan, np.float32), "32FC1", _camera_info(held_hammer), 1.0)
    send(depth_mm, "16UC1", _camera_info(held_hammer, width=640), 1.0)
    assert perception.proc.poll() is None and not got["pv"]
    # a good frame
    deadline = time.monotonic() + 30
    while not (got["pv"] and len(got["po"]) >= 2 and got["mask"]) and time.monotonic() < deadline:
        send(depth_mm, "16UC1", _camera_info(held_hammer), 0.5)
    assert got["pv"] and got["po"] and got["mask"], perception.output()
    assert got["pv"][-1].header.frame_id == got["po"][-1].header.frame_id == "gripper_r_tcp"
    # completion runs beside the depth stream: newer frames' Pv arrive before an older frame's Po
    assert any(
        kind == "po" and any(k == "pv" and s > stamp for k, s in arrivals[:i])
        for i, (kind, stamp) in enumerate(arrivals)
    ), arrivals
    Pv = msg_to_columns(got["pv"][-1])
    assert len(Pv["x"]) > 1000
    mask = np.frombuffer(bytes(got["mask"][-1].data), np.uint8)
    assert (mask == 255).sum() > 10000
    assert tuple(f.name for f in got["po"][-1].fields) == PO_FIELDS
    assert perception.proc.poll() is None

"""perception_node across processes: topics on a rendered frame, the completion service, bad input survives."""

import time

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2

from dmg_msgs.srv import CompleteShape
from dmg_perception.camera import Camera
from dmg_perception.cloud_msg import PO_FIELDS, cloud_to_msg, fill_image, msg_to_columns, xyz_columns
from dmg_perception.shapes import ycb_shape
from dmg_perception.views import partial_view

SERVICE = "/perception/complete_shape"


# self-filter parameters unlike the defaults and unlike each other: any two swapped give another mask
FILTER = {"margin": 0.002, "gripper_margin": 0.009, "padding": 0.006}


@pytest.fixture
def perception(launch_node):
    args = [a for k, v in FILTER.items() for a in ("-p", f"{k}:={v}")]
    return launch_node(
        ["perception_node", "--ros-args", "-p", "completion_period:=0.5", "-p", "iterations:=20", *args],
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
    check_mask_and_pv(held_hammer, got["mask"][-1], got["pv"][-1], depth_mm)
    assert got["pv"][-1].header.frame_id == got["po"][-1].header.frame_id == "gripper_r_tcp"
    # completion runs beside the depth stream: newer frames' Pv arrive before an older frame's Po
    assert any(
        kind == "po" and any(k == "pv" and s > stamp for k, s in arrivals[:i])
        for i, (kind, stamp) in enumerate(arrivals)
    ), arrivals
    assert tuple(f.name for f in got["po"][-1].fields) == PO_FIELDS
    assert perception.proc.poll() is None


def check_mask_and_pv(scene, mask_msg: Image, pv_msg: PointCloud2, depth_mm: np.ndarray) -> None:
    """The node's mask is the core's SelfFilter with the node's parameters given by name, and its Pv is
    the core's, on the true hammer.

    Planted bugs caught: SelfFilter given the node's parameters in another order (positional
    arguments), Pv shifted by 5 mm or empty."""
    import yumi_description as yd
    from dmg_perception.camera import depth_to_meters
    from dmg_perception.pipeline import RobotView, process_frame
    from dmg_perception.segmentation import Segmenter
    from dmg_perception.self_filter import SelfFilter

    from .conftest import tcp_T_hammer
    from .helpers import surface_distance

    info = _camera_info(scene)
    camera = Camera.from_k(info.width, info.height, list(info.k))
    robot = RobotView(skip_links=("table",))  # the node's defaults
    world_T_camera, world_T_gripper, shapes = robot.poses(
        robot.configuration(yd.JOINT_STATE_NAMES, _joint_state(scene, None).position)
    )
    camera_T_world = np.linalg.inv(world_T_camera)
    depth = depth_to_meters(depth_mm, "16UC1")

    def mask_of(sf: SelfFilter) -> np.ndarray:
        return sf.apply(depth, shapes, camera_T_world).mask

    expected = mask_of(SelfFilter(camera, **FILTER))
    mask = np.frombuffer(bytes(mask_msg.data), np.uint8).reshape(expected.shape) == 255
    assert mask.sum() > 10000 and np.array_equal(mask, expected)
    m, g, p = FILTER.values()
    for swapped in ((g, m, p), (m, p, g), (p, g, m)):  # the test could tell a swap
        assert not np.array_equal(mask_of(SelfFilter(camera, *swapped)), expected)
    core = process_frame(
        depth_mm,
        "16UC1",
        camera,
        world_T_camera,
        world_T_gripper,
        shapes,
        SelfFilter(camera, **FILTER),
        Segmenter(),
    )
    cols = msg_to_columns(pv_msg)
    Pv = np.c_[cols["x"], cols["y"], cols["z"]]
    assert len(Pv) > 1000 and np.allclose(Pv, core.Pv, atol=1e-6)
    d = surface_distance(ycb_shape("hammer").mesh(), Pv, tcp_T_hammer)  # Pv is in the gripper frame
    assert np.median(d) < 0.002 and np.percentile(d, 95) < 0.005  # measured 1.2 and 4.0 mm

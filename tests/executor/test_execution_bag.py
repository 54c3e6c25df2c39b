"""Offline replay of bags/box_slide_execution, a recorded closed-loop execution (dmg-record-sim --execute):
the tag detector on its colour frames gives the grasps that were measured live, close to the sim's
truth recorded beside them, and perception on its depth frames gives the held box."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

import yumi_description as yd
from dmg_executor.arms import DualArm
from dmg_executor.bag import bag_summary, read_bag
from dmg_executor.conversions import pose_from_msg
from dmg_executor.executor import Executor
from dmg_executor.feedback import TagGrasp, grasp_errors
from dmg_executor.recording import BOX, H_T_BOX
from dmg_executor.rgb import world_T_color
from dmg_executor.world import grasp_in_object_frame
from dmg_perception.camera import Camera
from dmg_perception.pipeline import RobotView, process_frame
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import make_box
from dmg_planner.grasp import Grasp

BAG = Path(__file__).resolve().parents[2] / "bags" / "box_slide_execution"


@pytest.fixture(scope="module")
def records():
    return list(read_bag(BAG))


def at_or_before(records, topic: str, t_ns: int):
    """The message on topic recorded last at or before t_ns."""
    return max((r for r in records if r.topic == topic and r.t_ns <= t_ns), key=lambda r: r.t_ns).message()


def test_the_bag_has_what_a_closed_loop_session_publishes():
    topics = bag_summary(BAG)
    for topic, kind in (
        ("/joint_states", "sensor_msgs/msg/JointState"), ("/kinect/depth/image_raw", "sensor_msgs/msg/Image"),
        ("/kinect/rgb/image_raw", "sensor_msgs/msg/Image"), ("/kinect/rgb/camera_info", "sensor_msgs/msg/CameraInfo"),
        ("/dmg_executor/tag_pose", "geometry_msgs/msg/PoseStamped"), ("/dmg_executor/feedback", "std_msgs/msg/String"),
        ("/sim/truth/object_pose", "geometry_msgs/msg/PoseStamped"),
    ):  # fmt: skip
        assert topics[topic][0] == kind and topics[topic][1] > 0, topic
    assert topics["/kinect/rgb/image_raw"][1] >= 2  # the anchor and a measurement at least


def test_the_tag_on_the_recorded_frames_gives_the_grasps_measured_live(records):
    """Anchor on the first colour frame, measure on the others (the joint states recorded with them,
    the camera_info's region of interest): the grasps are those the loop measured live (feedback
    "measure"), and within 1 mm / 0.5 % of the sim's truth at the same instant. Catches an image
    replayed with the wrong intrinsics (the crop's offset ignored), a frame paired with other joint
    states, and a live measurement that did not come from the image."""
    arms = DualArm.from_config()
    data = arms.model.createData()
    frames = [r for r in records if r.topic == "/kinect/rgb/image_raw"]
    measured = [json.loads(r.message().data) for r in records if r.topic == "/dmg_executor/feedback"]
    measured = [m for m in measured if m["phase"] == "measure"]
    assert len(measured) == len(frames) - 1 >= 1
    info = at_or_before(records, "/kinect/rgb/camera_info", frames[0].t_ns)
    roi = info.roi
    cx, cy = info.k[2] - roi.x_offset, info.k[5] - roi.y_offset  # the crop's principal point
    camera = Camera(roi.width, roi.height, info.k[0], info.k[4], cx, cy)
    eye = TagGrasp(Executor(arms), camera, lambda q: world_T_color(arms.model, data, q), 0, 0.03)
    H_T_mesh0 = pose_from_msg(at_or_before(records, "/sim/truth/object_pose", frames[0].t_ns))
    for k, frame in enumerate(frames):
        msg = frame.message()
        image = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width, 3)
        js = at_or_before(records, "/joint_states", frame.t_ns)
        q = yd.configuration_from_joint_positions(arms.model, list(js.name), list(js.position))
        if k == 0:
            eye.anchor(image, q)
            continue
        G = eye.measure(image, q)
        live = Grasp(measured[k - 1]["g1"], measured[k - 1]["g2"], measured[k - 1]["q_wxyz"])
        assert grasp_errors(G, live)[0] < 1e-6 and grasp_errors(G, live)[1] < 1e-4
        H_T_mesh = pose_from_msg(at_or_before(records, "/sim/truth/object_pose", frame.t_ns))
        truth = grasp_in_object_frame(H_T_mesh0, H_T_mesh, G.width)
        e_p, e_o = grasp_errors(G, truth)
        assert e_p < 0.001 and e_o < 0.5, (e_p, e_o)


def test_perception_on_the_recorded_depth_segments_the_held_box(records):
    """The last depth frame (the push done, the pusher parked) through the self-filter and
    segmentation, as perception_node does it: Pv lies on the true box where the sim's truth has it
    then (it has moved in the grasp since the start). Catches depth replayed with the wrong
    camera_info, or with the joint states of another instant, and a box that did not move."""
    image = [r for r in records if r.topic == "/kinect/depth/image_raw"][-1]
    msg = image.message()
    info = at_or_before(records, "/kinect/depth/camera_info", image.t_ns)
    js = at_or_before(records, "/joint_states", image.t_ns)
    camera = Camera.from_k(info.width, info.height, list(info.k))
    robot = RobotView(skip_links=("table",))
    q = robot.configuration(list(js.name), list(js.position))
    world_T_camera, world_T_gripper, shapes = robot.poses(q)
    raw = np.frombuffer(bytes(msg.data), np.uint16).reshape(msg.height, msg.width)
    sizes = []
    for seed in range(20):  # RANSAC's draws: the table, not the box's top face, under every seed
        o3d.utility.random.seed(seed)
        r = process_frame(
            raw, "16UC1", camera, world_T_camera, world_T_gripper, shapes, SelfFilter(camera), Segmenter()
        )
        sizes.append(0 if r.Pv is None else len(r.Pv))
    assert min(sizes) > 200, sizes
    H_T_mesh = pose_from_msg(at_or_before(records, "/sim/truth/object_pose", image.t_ns))
    assert np.linalg.norm(H_T_mesh[:3, 3] - H_T_BOX[:3, 3]) > 0.005  # pushed since the start
    mesh = make_box(*BOX).mesh()

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    inv = np.linalg.inv(H_T_mesh)
    local = (r.Pv @ inv[:3, :3].T + inv[:3, 3]).astype(np.float32)
    d = scene.compute_distance(o3d.core.Tensor(local)).numpy()
    assert np.median(d) < 0.003 and np.mean(d < 0.01) > 0.95, (np.median(d), np.mean(d < 0.01))

"""bags/hammer_right_grasp replayed through the real pipeline, checked against the truth it was recorded from.

The bag is the session `dmg-record-sim` makes with its defaults (HeldObjectSim: the YuMi holding
the YCB hammer stand-in 5 cm along its handle in the right gripper, Kinect noise of seed 0; the
first test checks it still is). Its first depth frame goes through what perception_node does (the
self-filter, segmentation into the gripper frame, completion, all with the node's defaults), then
through what planner_node does for the demo's task (scripts/demo.py: slide 3 cm along the handle
and turn 20 degrees, Sec. V-B parameters, most certain path). Each step is held against the truth:
which robot link or object each pixel sees, the true hammer's surface in the gripper frame, and the
plan replayed kinematically on that true surface (never on the planner's own cloud). The last test
does the same across processes: dmg-play-bag feeding perception_node and planner_node.

Only the first frame is planned: of the bag's 4 frames it is the one the demo plans on (the first
Po perception_node publishes); bench/bench_bag_plans.py counts how many of a bag's frames give valid
plans (docs/BENCHMARKS.md: about half plan, fewer are valid, on the hidden side's 2-3 mm error).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np
import pytest
from conftest import ROOT
from perception.conftest import shape_at_pixels
from perception.helpers import surface_distance
from sensor_msgs.msg import PointCloud2

import yumi_description as yd
from dmg_executor.bag import read_bag
from dmg_executor.bag_player import record_sim_main
from dmg_executor.conversions import motions_from_msgs
from dmg_executor.sim import HeldObjectSim
from dmg_msgs.srv import CompleteShape, PlanInHand
from dmg_perception.camera import Camera, depth_to_meters
from dmg_perception.cloud_msg import image_to_depth, msg_to_columns
from dmg_perception.completion import ShapeCompleter
from dmg_perception.free_space import SeenFree
from dmg_perception.geometry import chamfer
from dmg_perception.pipeline import RobotView, process_frame
from dmg_perception.scene import OBJECT, render_frame
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_planner.cloud import ObjectCloud
from dmg_planner.gripper import GripperModel
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan
from dmg_planner.planner_node import grasp_to_msg
from dmg_planner.pointcloud2 import msg_to_arrays
from dmg_planner.replay import replay

sys.path.insert(0, str(ROOT / "scripts"))
from demo import PARTIAL, demo_task  # noqa: E402  (the demo's task, defined once)

BAG = ROOT / "bags" / "hammer_right_grasp"


def frames(records) -> list[tuple]:
    """(depth Image, nearest JointState, latest CameraInfo) for each depth image, as perception_node pairs them."""
    joints = [r for r in records if r.topic == "/joint_states"]
    infos = [r for r in records if r.topic.endswith("camera_info")]
    out = []
    for im in (r for r in records if r.topic.endswith("image_raw")):
        js = min(joints, key=lambda j: abs(j.t_ns - im.t_ns))
        info = max((i for i in infos if i.t_ns <= im.t_ns), key=lambda i: i.t_ns)
        out.append((im.message(), js.message(), info.message()))
    return out


@dataclass
class Truth:
    """What the bag was recorded from, in the gripper frame where Pv, Po and the plan live."""

    sim: HeldObjectSim
    cloud: ObjectCloud  # the true hammer's surface, densely sampled with its normals

    def distance(self, P: np.ndarray) -> np.ndarray:
        """Distance [m] of points (gripper frame) to the true hammer's surface."""
        return surface_distance(self.sim.mesh, P, self.sim.tcp_T_object)


@pytest.fixture(scope="module")
def truth() -> Truth:
    sim = HeldObjectSim()  # dmg-record-sim's defaults
    P, N = sim.shape.sample_surface(20000, rng=0)
    T = sim.tcp_T_object
    return Truth(sim, ObjectCloud(P @ T[:3, :3].T + T[:3, 3], N @ T[:3, :3].T))


@dataclass
class Replayed:
    """The bag's first frame through perception and the planner, as the nodes do it."""

    raw: np.ndarray
    result: object  # pipeline.FrameResult
    completion: object  # completion.Completion
    plan: object  # planner.PlanResult


@pytest.fixture(scope="module")
def replayed() -> Replayed:
    image, js, info = frames(list(read_bag(BAG)))[0]
    camera = Camera.from_k(info.width, info.height, list(info.k))
    robot = RobotView(skip_links=("table",))  # perception_node's defaults, all of them below
    q = robot.configuration(js.name, js.position)
    world_T_camera, world_T_gripper, shapes = robot.poses(q)
    raw, encoding = image_to_depth(image)
    r = process_frame(
        raw, encoding, camera, world_T_camera, world_T_gripper, shapes, SelfFilter(camera), Segmenter()
    )
    assert r.Pv is not None, r.message
    seen = SeenFree(depth_to_meters(raw, encoding), camera, np.linalg.inv(world_T_gripper) @ world_T_camera)
    c = ShapeCompleter().complete(r.Pv, "hammer", pads=robot.finger_pads(q), free=seen)  # use_contacts
    Gi, Gd = demo_task()
    dmg = new_dmg(ObjectCloud(c.Po, c.normals, c.f), DMGParams().replace(**PARTIAL))  # as planner_node does
    return Replayed(raw, r, c, plan(dmg, Gi, Gd, "certainty"))


def test_the_bag_is_what_dmg_record_sim_records(tmp_path, capsys):
    """dmg-record-sim's success path, and the bag's provenance: its first 2 frames made again are the
    shipped bag's, message by message (so the truth of HeldObjectSim() is the bag's truth).
    Planted bugs caught: another default grasp, arm pose or noise seed; a missing or reordered topic.
    Depth is compared to the millimetre, a few pixels 1 mm apart (the ray casts' rounding per CPU)."""
    out = tmp_path / "again"
    assert record_sim_main(["--out", str(out), "--frames", "2"]) == 0
    assert str(out) in capsys.readouterr().out
    again, shipped = list(read_bag(out)), list(read_bag(BAG))[:10]
    assert [(r.topic, r.t_ns) for r in again] == [(r.topic, r.t_ns) for r in shipped]
    assert [r.t_ns - again[0].t_ns for r in again if r.topic.endswith("image_raw")] == [0, 33333333]
    for a, b in zip(again, shipped, strict=True):
        ma, mb = a.message(), b.message()
        if a.topic == "/joint_states":
            assert list(ma.name) == list(mb.name) and list(ma.position) == list(mb.position)
        elif a.topic.endswith("camera_info"):
            assert list(ma.k) == list(mb.k) and (ma.width, ma.height) == (mb.width, mb.height)
        else:
            assert (
                (ma.encoding, ma.width, ma.height)
                == (mb.encoding, mb.width, mb.height)
                == ("16UC1", 512, 424)
            )
            # the same depth to the millimetre but for rounding: Open3D's ray casts differ in the last
            # bits from one CPU to another, and a few pixels round to the next millimetre
            da = np.frombuffer(bytes(ma.data), np.uint16).astype(int)
            db = np.frombuffer(bytes(mb.data), np.uint16).astype(int)
            off = da != db
            assert np.all((da > 0) == (db > 0)) and np.abs(da - db).max() <= 1, np.abs(da - db).max()
            assert off.mean() < 1e-3, f"{off.sum()} of {off.size} pixels differ by 1 mm"


@pytest.fixture(scope="module")
def pixels(truth, replayed) -> dict[str, np.ndarray]:
    """The truth of each valid pixel of the frame: robot body and gripper (not the table), table, hammer."""
    sim, valid = truth.sim, replayed.raw > 0
    shapes = yd.link_shapes(sim.model, sim.collision_model, sim.q, skip_links=yd.CAMERA_LINKS)
    camera_T_world = np.linalg.inv(sim.world_T_camera)
    link = shape_at_pixels(sim.camera, camera_T_world, shapes)
    objects = [(sim.mesh, sim.world_T_tcp @ sim.tcp_T_object)]
    hammer = (render_frame(sim.camera, camera_T_world, shapes, objects).labels == OBJECT) & valid
    names = np.array([s.link for s in shapes] + [""])[link]
    robot = valid & (link >= 0) & (names != "table") & ~hammer
    gripper = robot & np.char.startswith(names, "gripper_")
    return {
        "robot": robot,
        "gripper": gripper,
        "table": valid & (names == "table") & ~hammer,
        "hammer": hammer,
    }


def test_the_robot_is_filtered_out_and_the_hammer_kept(pixels, replayed):
    """Planted bugs caught: the self-filter fed another joint state or camera pose (the robot stays),
    a margin eating the hammer."""
    mask, px = replayed.result.mask, pixels
    assert px["robot"].sum() > 20000 and px["gripper"].sum() > 1000 and px["hammer"].sum() > 1000
    assert mask[px["robot"]].mean() > 0.999 and mask[px["gripper"]].mean() > 0.999  # measured: all of them
    assert 1 - mask[px["hammer"]].mean() > 0.95  # measured 98.2 %
    # the table is not rendered (skip_links: the segmentation drops it); 5.9 % of it is masked at the
    # padded edges of the robot standing on it
    assert mask[px["table"]].mean() < 0.1


def test_pv_lies_on_the_true_hammer_and_covers_its_visible_side(truth, pixels, replayed):
    """Planted bugs caught: Pv in another frame or shifted (5 mm along z: median 3.0 mm off), Pv thinned or
    empty, robot points left in it."""
    Pv = replayed.result.Pv
    d = truth.distance(Pv)
    assert np.median(d) < 0.002 and np.percentile(d, 95) < 0.005 and d.max() < 0.015  # 1.2, 4.0, 9.5 mm
    assert 0.9 * pixels["hammer"].sum() < len(Pv) <= pixels["hammer"].sum()  # one point a hammer pixel
    assert np.ptp(Pv[:, 0]) > 0.25  # the whole length of the 33 cm hammer, along the handle (x)


def test_the_completed_cloud_is_closer_to_the_true_surface_than_pv(truth, replayed):
    """Chamfer to the whole true surface: Pv alone sees one side (5.4 mm), Po = Pv + Pr covers it (1.8 mm).
    Planted bugs caught: Pr left out of Po, Pr decoded for another class, or placed off the hammer."""
    c = replayed.completion
    pv, po = chamfer(replayed.result.Pv, truth.cloud.points), chamfer(c.Po, truth.cloud.points)
    assert po < 0.5 * pv, (po, pv)
    assert len(c.Pr) > 1000 and np.median(truth.distance(c.Pr)) < 0.003  # measured 1.3 mm
    assert set(np.round(c.f, 3)) == {0.9, 0.5}


def test_the_demos_task_plans_valid_on_the_true_hammer(truth, replayed):
    """The plan replayed on the TRUE hammer: fingertips on its surface, opening in range, the gripper
    free of it at every step. Planted bugs caught: a plan whose gripper goes into the real hammer
    (Theta or the palm ignored), a wrong final grasp (err_p, err_o). (It had failed since the finger
    pads went into completion, c29c19c, until the view's free space, the mirrored visible side and the
    filled holes: issue 14.)"""
    res = replayed.plan
    assert res.success, res.message
    Gi, Gd = demo_task()
    rr = replay(truth.cloud, GripperModel.from_config(), Gi, Gd, res.motions)
    assert rr.valid, rr.problems
    assert rr.err_p_cm < 0.1 and rr.err_o_percent < 0.1  # the final approach reaches Gd exactly
    assert {m.type for m in res.motions} == {"rotation", "translation"}


def wait(node, what: str, done, procs, timeout: float = 120.0) -> None:
    """Spin the test's node until done(); fail with the nodes' logs if a node exits or time runs out."""
    deadline = time.monotonic() + timeout
    while not done():
        for p in procs:
            assert p.proc.poll() is None or p.argv[0] == "dmg-play-bag", p.output()
        if time.monotonic() > deadline:
            pytest.fail(f"{what} did not happen within {timeout} s:\n" + "\n".join(p.output() for p in procs))
        node.test_executor.spin_once(timeout_sec=0.1)


def test_the_player_feeds_perception_node_and_planner_node(
    truth, replayed, launch_node, ros_client_node, call, tmp_path
):
    """The same across processes, as the demo runs it: the bag played, perception_node's Pv and Po of its
    first frame are the offline ones, and planner_node answers CRITERION_CERTAINTY with the core's plan.
    Planted bugs caught: the player's messages altered (Pv differs from the offline one), perception_node
    completing with other settings or without the finger pads (Po differs), planner_node ignoring the
    request's parameters or criterion (another answer than the core's)."""
    pv, po = {}, []
    node = ros_client_node
    node.create_subscription(
        PointCloud2, "/perception/visible_cloud", lambda m: pv.setdefault(m.header.stamp.nanosec, m), 10
    )
    node.create_subscription(PointCloud2, "/perception/completed_cloud", po.append, 10)
    perception = launch_node(
        ["perception_node", "--ros-args", "-p", "object_class:=hammer", "-p", "completion_period:=0.0001"],
        ready_service=(CompleteShape, "/perception/complete_shape"),
        timeout=90.0,
    )
    planner = launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path / 'graphs'}"],
        ready_service=(PlanInHand, "/dmg_planner/plan"),
    )
    player = launch_node(["dmg-play-bag", str(BAG), "--wait-subscribers", "20", "--quiet"])
    procs = [perception, planner, player]
    wait(node, "the first completed cloud", lambda: po, procs)
    first = po[0]
    assert (first.header.stamp.sec, first.header.stamp.nanosec) == (1_700_000_000, 0)  # the bag's first frame
    assert first.header.frame_id == "gripper_r_tcp"
    wait(node, "the first frame's Pv", lambda: 0 in pv, procs)
    cols = msg_to_columns(pv[0])
    assert np.allclose(np.c_[cols["x"], cols["y"], cols["z"]], replayed.result.Pv, atol=1e-6)
    P, N, f = msg_to_arrays(first)  # the offline Po, completed with the node's defaults
    c = replayed.completion
    assert P.shape == c.Po.shape and np.allclose(P, c.Po, atol=1e-5) and np.allclose(f, c.f)

    Gi, Gd = demo_task()
    req = PlanInHand.Request(
        object_id="hammer", cloud=first, criterion=PlanInHand.Request.CRITERION_CERTAINTY
    )
    req.initial_grasp, req.desired_grasp = grasp_to_msg(Gi), grasp_to_msg(Gd)
    req.parameter_names, req.parameter_values = list(PARTIAL), [float(v) for v in PARTIAL.values()]
    answer = call(PlanInHand, "/dmg_planner/plan", req, timeout=120.0)
    # the node plans what the core plans on the cloud it got (float32 in the message: a tie between the
    # fingers may fall the other way on the float64 Po; validity of the core's plan: the test above)
    offline = plan(new_dmg(ObjectCloud(P, N, f), DMGParams().replace(**PARTIAL)), Gi, Gd, "certainty")
    assert (answer.success, answer.message) == (offline.success, offline.message)
    if offline.success:
        mine = motions_from_msgs(answer.motions)
        assert [m.type for m in mine] == [m.type for m in offline.motions]
        for m, o in zip(mine, offline.motions, strict=True):
            assert (
                m.angle == pytest.approx(o.angle)
                if m.type == "rotation"
                else np.allclose(m.finger1, o.finger1, atol=1e-6)
            )
        rr = replay(truth.cloud, GripperModel.from_config(), Gi, Gd, mine)
        assert rr.valid == replay(truth.cloud, GripperModel.from_config(), Gi, Gd, offline.motions).valid
    assert player.proc.wait(60) == 0, player.output()


def test_the_end_the_view_cut_open_is_sealed_where_the_view_says_the_object_ends(truth):
    """Bug it catches: the filled end's points that the camera saw through dropped and not moved back
    (CompletionSettings.seal_reach): the carving leaves the completed handle's end open, and slides
    along the handle find no face to push (on the demo's 40-frame recording half the frames had a
    few cap points or none). On the bag's 4 frames, rays along the handle from 5 heights across it
    hit a face turned along the ray (normal within 37 degrees) more often with the seal than without
    (measured 19 and 10 of 20), and the seal's hits lie within 12 mm of the true end (measured 5.9 to
    10.1 mm: as far as the view carves; the closed loop learns the rest as a late contact)."""
    robot = RobotView(skip_links=("table",))
    completer = ShapeCompleter()
    starts = np.array([[-0.03, 0.0, z] for z in (-0.006, -0.003, 0.0, 0.003, 0.006)])
    ray = np.tile([-1.0, 0.0, 0.0], (len(starts), 1))
    hits = {0.02: [], 0.0: []}
    for image, js, info in frames(list(read_bag(BAG))):
        camera = Camera.from_k(info.width, info.height, list(info.k))
        q = robot.configuration(js.name, js.position)
        world_T_camera, world_T_gripper, shapes = robot.poses(q)
        raw, encoding = image_to_depth(image)
        r = process_frame(
            raw, encoding, camera, world_T_camera, world_T_gripper, shapes, SelfFilter(camera), Segmenter()
        )
        seen = SeenFree(
            depth_to_meters(raw, encoding), camera, np.linalg.inv(world_T_gripper) @ world_T_camera
        )
        for reach, found in hits.items():
            c = completer.complete(r.Pv, "hammer", pads=robot.finger_pads(q), free=seen, seal_reach=reach)
            cloud = ObjectCloud(c.Po, c.normals, c.f)
            k = cloud.raycast(starts, ray, 0.0, cloud.diameter)
            k = k[k >= 0]
            found.extend(cloud.points[k[cloud.normals[k, 0] < -0.8]])
    assert len(hits[0.02]) > len(hits[0.0]), {r: len(h) for r, h in hits.items()}
    assert truth.distance(np.array(hits[0.02])).max() < 0.012

"""The YuMi description: joints and limits as in FACTS.md, kinematics, collisions, gripper and Kinect frames."""

from __future__ import annotations

import importlib.util
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import yumi_description as yd

ROOT = Path(__file__).resolve().parents[2]
D2R = math.pi / 180.0
# Transcribed by hand from shared/FACTS.md ("ABB YuMi"): joint -> (xyz, rpy, lower deg, upper deg, vel deg/s).
FACTS_JOINTS = {
    "1_r": ((0.05355, -0.0725, 0.41492), (-0.9795, -0.5682, -2.3155), -168.5, 168.5, 180),
    "1_l": ((0.05355, 0.0725, 0.41492), (0.9781, -0.5716, 2.3180), -168.5, 168.5, 180),
    "2": ((0.03, 0, 0.1), (math.pi / 2, 0, 0), -143.5, 43.5, 180),
    "7": ((-0.03, 0.17283, 0), (-math.pi / 2, 0, 0), -168.5, 168.5, 180),
    "3": ((-0.04188, 0, 0.07873), (math.pi / 2, -math.pi / 2, 0), -123.5, 80, 180),
    "4": ((0.0405, 0.16461, 0), (-math.pi / 2, 0, 0), -290, 290, 400),
    "5": ((-0.027, 0, 0.10039), (math.pi / 2, 0, 0), -88, 138, 400),
    "6": ((0.027, 0.029, 0), (-math.pi / 2, 0, 0), -229, 229, 400),
}
ABB_REACH = 0.559  # m, IRB 14000 arm reach (wrist flange)
FINGERTIP_FROM_FLANGE = 0.143  # m, FACTS.md


@pytest.fixture(scope="module")
def models():
    """(model, collision model, visual model)."""
    return yd.load_models()


@pytest.fixture(scope="module")
def model(models):
    """The kinematic model."""
    return models[0]


@pytest.fixture(scope="module")
def checker(models):
    """Collision checker with the table."""
    return yd.CollisionChecker(models[0], models[1])


def body_T(model, q, frame: str) -> np.ndarray:
    """yumi_body_T_frame at q."""
    return yd.relative_pose(model, model.createData(), q, yd.BODY_FRAME, frame)


def facts_key(name: str) -> str:
    """'yumi_joint_1_r' -> '1_r', 'yumi_joint_3_l' -> '3'."""
    number, side = name.split("_")[2:]
    return f"1_{side}" if number == "1" else number


def test_urdf_is_what_the_script_generates():
    spec = importlib.util.spec_from_file_location(
        "generate_urdf", ROOT / "robots/yumi/scripts/generate_urdf.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert yd.urdf_path().read_text() == module.generate()


def test_each_arm_is_a_chain_of_seven_revolute_joints_and_each_gripper_has_two_fingers(model):
    assert model.nq == 18 and model.nv == 18
    for side in yd.SIDES:
        names = yd.ARM_JOINTS[side]
        assert [n.split("_")[2] for n in names] == ["1", "2", "7", "3", "4", "5", "6"]
        ids = [model.getJointId(n) for n in names]
        assert all(model.joints[j].shortname() == "JointModelRZ" for j in ids)
        assert model.parents[ids[0]] == 0  # hangs from the body, fixed to the world
        assert [model.parents[j] for j in ids[1:]] == ids[:-1]  # chain order
        fingers = [model.getJointId(n) for n in yd.GRIPPER_JOINTS[side]]
        assert all(model.joints[j].shortname().startswith("JointModelP") for j in fingers)  # PY or -y axis
        assert all(model.parents[j] == ids[-1] for j in fingers)
    assert sum(model.joints[j].nq for j in range(1, model.njoints)) == 2 * 7 + 2 * 2


def test_second_finger_mimics_the_first_in_the_urdf():
    mimics = {
        j.get("name"): j.find("mimic").get("joint")
        for j in ET.parse(yd.urdf_path()).getroot().iter("joint")
        if j.find("mimic") is not None
    }
    assert mimics == {"gripper_r_joint_m": "gripper_r_joint", "gripper_l_joint_m": "gripper_l_joint"}


def test_limits_match_facts(model):
    for side in yd.SIDES:
        for name in yd.ARM_JOINTS[side]:
            _, _, lo, hi, vel = FACTS_JOINTS[facts_key(name)]
            i = model.idx_qs[model.getJointId(name)]
            assert model.lowerPositionLimit[i] == pytest.approx(lo * D2R, abs=1e-6), name
            assert model.upperPositionLimit[i] == pytest.approx(hi * D2R, abs=1e-6), name
            assert model.velocityLimit[model.idx_vs[model.getJointId(name)]] == pytest.approx(
                vel * D2R, abs=1e-6
            )
        for name in yd.GRIPPER_JOINTS[side]:
            i = model.idx_qs[model.getJointId(name)]
            assert (model.lowerPositionLimit[i], model.upperPositionLimit[i]) == pytest.approx((0.0, 0.025))


def test_joint_origins_match_facts(model):
    for side in yd.SIDES:
        for name in yd.ARM_JOINTS[side]:
            xyz, rpy = FACTS_JOINTS[facts_key(name)][:2]
            placement = model.jointPlacements[model.getJointId(name)]
            if name.startswith("yumi_joint_1"):  # joint 1 hangs from the body, which sits on the table
                placement = model.frames[model.getFrameId(yd.BODY_FRAME)].placement.actInv(placement)
            assert placement.translation == pytest.approx(np.array(xyz), abs=1e-9), name
            assert placement.rotation == pytest.approx(pin.rpy.rpyToMatrix(*rpy), abs=1e-5), name


def test_every_moving_body_has_mass(model):
    assert all(model.inertias[j].mass > 0 for j in range(1, model.njoints))


@pytest.mark.parametrize("pose", ["zero", "neutral"])
def test_grippers_within_reach_of_their_shoulders(model, pose):
    q = yd.configuration(model) if pose == "zero" else yd.neutral_configuration(model)
    for side, s in (("right", "r"), ("left", "l")):
        shoulder = body_T(model, q, f"yumi_link_1_{s}")[:3, 3]
        flange = body_T(model, q, f"yumi_link_7_{s}")[:3, 3]
        tcp = body_T(model, q, yd.GRIPPER_FRAMES[side]["tcp"])[:3, 3]
        assert np.linalg.norm(flange - shoulder) < ABB_REACH
        assert np.linalg.norm(tcp - shoulder) < ABB_REACH + FINGERTIP_FROM_FLANGE
        assert np.linalg.norm(tcp - flange) == pytest.approx(FINGERTIP_FROM_FLANGE, abs=1e-3)


def test_zero_pose_reaches_forward(model):
    q = yd.configuration(model)
    for side in yd.SIDES:
        tcp = body_T(model, q, yd.GRIPPER_FRAMES[side]["tcp"])[:3, 3]
        assert tcp[0] > 0.5 and 0.2 < tcp[2] < 0.5  # both hands stretched out in front, above the table


def test_neutral_pose_right_hand_right_left_hand_left_pointing_down(model):
    q = yd.neutral_configuration(model)
    right = body_T(model, q, yd.GRIPPER_FRAMES["right"]["tcp"])
    left = body_T(model, q, yd.GRIPPER_FRAMES["left"]["tcp"])
    assert right[1, 3] < -0.3 and left[1, 3] > 0.3
    # FACTS.md's neutral puts the hands beside the body (|x| < 3 cm), not in front of it
    assert abs(right[0, 3]) < 0.03 and abs(left[0, 3]) < 0.03
    assert right[2, 2] < -0.9 and left[2, 2] < -0.9  # approach axes point down to the table


@pytest.mark.parametrize("finger", [0.0, 0.025])
def test_neutral_pose_is_free_of_collisions(model, checker, finger):
    q = yd.neutral_configuration(model, finger)
    assert checker.colliding_pairs(q) == []
    assert not checker.in_collision(q)
    assert not yd.in_self_collision(q)


def test_crossed_arms_at_zero_collide(model, checker):
    pairs = checker.colliding_pairs(yd.configuration(model))
    assert any("_r_" in a and "_l_" in b or "_l_" in a and "_r_" in b for a, b in pairs)
    assert checker.in_collision(yd.configuration(model))


def test_arm_folded_into_the_body_collides(model, checker):
    home_r = [0.0, -130 * D2R, -135 * D2R, 30 * D2R, 0.0, 40 * D2R, 0.0]  # tucked, hands at the belly: free
    assert not checker.in_collision(yd.configuration(model, home_r, yd.NEUTRAL["left"]))
    folded = [60 * D2R, *home_r[1:]]  # swing the shoulder inwards: the forearm goes into the torso
    pairs = checker.colliding_pairs(yd.configuration(model, folded, yd.NEUTRAL["left"]))
    assert pairs and all("yumi_body" in a + b for a, b in pairs)


def test_arm_through_the_table_collides_only_with_the_environment_on(model):
    reach_down = list(yd.NEUTRAL["right"])
    reach_down[0], reach_down[3] = 90 * D2R, -60 * D2R  # the hand dips into the table
    q = yd.configuration(model, reach_down, yd.NEUTRAL["left"])
    pairs = yd.CollisionChecker(include_environment=True).colliding_pairs(q)
    assert pairs and all("table" in a + b for a, b in pairs)
    assert not yd.CollisionChecker(include_environment=False).in_collision(q)


def test_no_checked_pair_is_within_two_joints(model, models):
    geom = models[1]
    pairs = yd.self_collision_pairs(model, geom)
    names = {(geom.geometryObjects[a].name, geom.geometryObjects[b].name) for a, b in pairs}
    links = {
        (
            model.frames[geom.geometryObjects[a].parentFrame].name,
            model.frames[geom.geometryObjects[b].parentFrame].name,
        )
        for a, b in pairs
    }
    assert ("yumi_link_2_r_0", "yumi_link_2_l_0") in names or ("yumi_link_2_l_0", "yumi_link_2_r_0") in names
    for a, b in links:
        assert a != b
        assert {a, b} not in (
            {"yumi_body", "yumi_link_1_r"},
            {"yumi_link_5_r", "yumi_link_7_r"},
            {"gripper_r_finger_r", "gripper_r_finger_l"},
            {"gripper_l_base", "gripper_l_finger_r"},
        )


@pytest.mark.parametrize("opening", [0.0, 0.012, 0.025])
def test_fingertip_frames_sit_where_the_gripper_numbers_say(model, opening):
    q = yd.neutral_configuration(model, opening)
    for side, s in (("right", "r"), ("left", "l")):
        for finger in ("finger_r", "finger_l"):
            joint = body_T(model, q, f"yumi_link_7_{s}") @ np.eye(4)
            flange_T_finger = np.linalg.solve(joint, body_T(model, q, f"gripper_{s}_{finger}"))
            flange_T_tip = np.linalg.solve(joint, body_T(model, q, f"gripper_{s}_{finger}_tip"))
            # finger slide: 0.007 + 0.0837 along the flange axis, 0.0065 + opening off it
            assert flange_T_finger[2, 3] == pytest.approx(0.007 + 0.0837, abs=1e-9)
            assert abs(flange_T_finger[1, 3]) == pytest.approx(0.0065 + opening, abs=1e-9)
            assert flange_T_finger[0, 3] == pytest.approx(0.0, abs=1e-9)
            # contact on the pad's inner face: 143 mm out, `opening` off the axis (closed pads touch)
            assert flange_T_tip[2, 3] == pytest.approx(FINGERTIP_FROM_FLANGE, abs=1e-9)
            assert abs(flange_T_tip[1, 3]) == pytest.approx(opening, abs=1e-9)
        tip1 = body_T(model, q, yd.GRIPPER_FRAMES[side]["finger1_tip"])[:3, 3]
        tip2 = body_T(model, q, yd.GRIPPER_FRAMES[side]["finger2_tip"])[:3, 3]
        tcp = body_T(model, q, yd.GRIPPER_FRAMES[side]["tcp"])
        assert np.linalg.norm(tip2 - tip1) == pytest.approx(2 * opening, abs=1e-9)
        assert tcp[:3, 3] == pytest.approx((tip1 + tip2) / 2, abs=1e-9)
        if opening > 0:  # DESIGN.md: y = grasp line finger 1 -> finger 2
            assert tcp[:3, 1] == pytest.approx((tip2 - tip1) / np.linalg.norm(tip2 - tip1), abs=1e-9)
        flange = body_T(model, q, f"yumi_link_7_{s}")
        assert tcp[:3, 2] == pytest.approx(flange[:3, 2], abs=1e-9)  # z = approach, palm -> fingertips


def test_finger_pads_do_not_overlap_when_closed(model, models):
    q = yd.neutral_configuration(model, 0.0)
    boxes = [s for s in yd.link_shapes(model, models[1], q) if s.link.startswith("gripper_r_finger")]
    assert len(boxes) == 2
    gap = np.linalg.norm(boxes[0].world_T_shape[:3, 3] - boxes[1].world_T_shape[:3, 3])
    assert gap == pytest.approx(boxes[0].size[1], abs=1e-9)  # two pads of this thickness, face to face


def test_kinect_optical_frame_follows_rep103_and_sees_the_grippers(model):
    q = yd.neutral_configuration(model, 0.02)
    data = model.createData()
    world_T_camera = yd.frame_pose(model, data, q, yd.CAMERA_FRAME)
    world_T_link = yd.frame_pose(model, data, q, "kinect_link")
    # optical z = body x (forward), optical x = -body y (right), optical y = -body z (down)
    assert world_T_camera[:3, 2] == pytest.approx(world_T_link[:3, 0], abs=1e-9)
    assert world_T_camera[:3, 0] == pytest.approx(-world_T_link[:3, 1], abs=1e-9)
    assert world_T_camera[:3, 1] == pytest.approx(-world_T_link[:3, 2], abs=1e-9)
    assert world_T_camera[2, 2] < -0.5  # looks down
    k = yd.load_config("kinect")
    for pose in (q, yd.configuration(model)):
        for side in yd.SIDES:
            for frame in yd.GRIPPER_FRAMES[side].values():
                p = np.linalg.solve(world_T_camera, yd.frame_pose(model, data, pose, frame))[:3, 3]
                u, v = k["fx"] * p[0] / p[2] + k["cx"], k["fy"] * p[1] / p[2] + k["cy"]
                assert 0 <= u < k["width"] and 0 <= v < k["height"], (frame, u, v)
                assert k["min_range"] < p[2] < k["max_range"]


def test_link_shapes_give_every_collision_primitive_in_the_world(model, models):
    geom = models[1]
    q = yd.neutral_configuration(model, 0.01)
    shapes = yd.link_shapes(model, geom, q)
    assert len(shapes) == len(geom.geometryObjects)
    assert {s.kind for s in shapes} <= {"box", "cylinder", "sphere", "capsule"}
    assert all(min(s.size) > 0 for s in shapes)
    palm = next(s for s in shapes if s.link == "gripper_r_base")
    world_T_base = yd.frame_pose(model, model.createData(), q, "gripper_r_base")
    assert palm.kind == "box" and palm.size == pytest.approx((0.069, 0.083, 0.0837))
    assert palm.world_T_shape[:3, 3] == pytest.approx(
        world_T_base[:3, :3] @ [0, 0, 0.0837 / 2] + world_T_base[:3, 3]
    )
    assert [s.link for s in shapes if s.link in yd.CAMERA_LINKS] == ["kinect_link"]
    without_table = yd.link_shapes(model, geom, q, skip_links=("table",))
    assert len(without_table) == len(shapes) - 1 and all(s.link != "table" for s in without_table)


def test_table_top_is_under_the_body(model, models):
    q = yd.configuration(model)
    table = next(s for s in yd.link_shapes(model, models[1], q) if s.link == "table")
    body = yd.frame_pose(model, model.createData(), q, yd.BODY_FRAME)
    assert table.world_T_shape[2, 3] + table.size[2] / 2 == pytest.approx(body[2, 3])
    assert 0.6 < body[2, 3] < 0.9  # a table of ordinary height


def urdf_box(root: ET.Element, link: str) -> tuple[float, float, float]:
    """The size of a link's collision box in the URDF."""
    box = root.find(f"./link[@name='{link}']/collision/geometry/box")
    return tuple(float(v) for v in box.get("size").split())


def urdf_origin(root: ET.Element, tag: str, name: str, under: str = "") -> np.ndarray:
    """xyz of a joint's origin (tag 'joint') or of a link's collision origin (tag 'link', under 'collision/')."""
    return np.array(
        [float(v) for v in root.find(f"./{tag}[@name='{name}']/{under}origin").get("xyz").split()]
    )


@pytest.mark.parametrize("s", ["r", "l"])
def test_gripper_config_agrees_with_the_urdf(model, s):
    """gripper.yaml (what the planner's and the executor's gripper models are built from) against the
    URDF's boxes. Planted bugs caught: a finger width, pad depth or palm size in the config that is not
    the URDF's (the old test only checked they were positive), the palm's width and depth swapped."""
    g = yd.load_config("gripper")
    root = ET.parse(ROOT / "robots" / "yumi" / "urdf" / "yumi.urdf").getroot()
    pad, palm = urdf_box(root, f"gripper_{s}_finger_r"), urdf_box(root, f"gripper_{s}_base")
    assert urdf_box(root, f"gripper_{s}_finger_l") == pad
    assert (g["finger_width"], g["finger_depth"]) == pytest.approx(
        pad[:2]
    )  # across the grasp plane, along the line
    assert (g["palm_width"], g["palm_depth"], g["palm_height"]) == pytest.approx(palm)
    # the fingers slide on the palm's face; the contact is 52.3 mm out on the pad, whose box is 54 mm
    # long: the executor's pad length (fingertip_to_palm; its 1.7 mm past the contact is a labelled
    # deviation of dmg_executor.world), and the planner's usable finger length is shorter than both
    slide = urdf_origin(root, "joint", f"gripper_{s}_joint")
    palm_face = urdf_origin(root, "link", f"gripper_{s}_base", "collision/")[2] + palm[2] / 2
    assert slide[2] == pytest.approx(palm_face)
    tip = urdf_origin(root, "joint", f"gripper_{s}_finger_r_tip_joint")[2]
    assert g["fingertip_to_palm"] == pytest.approx(pad[2]) and 0 <= pad[2] - tip < 0.002
    assert 0 < g["finger_length"] < tip
    i = model.idx_qs[model.getJointId(f"gripper_{s}_joint")]
    assert model.upperPositionLimit[i] == pytest.approx(g["stroke_per_finger"])
    assert 0 < g["min_opening"] < 2 * g["stroke_per_finger"] <= g["max_opening"]


def test_bad_input_is_refused(model):
    data = model.createData()
    with pytest.raises(yd.ConfigurationError):
        yd.frame_pose(model, data, np.full(model.nq, np.nan), "gripper_r_tcp")
    with pytest.raises(yd.ConfigurationError):
        yd.frame_pose(model, data, np.zeros(3), "gripper_r_tcp")
    with pytest.raises(yd.ConfigurationError):
        yd.configuration(model, right=[0.0] * 6)
    with pytest.raises(yd.UnknownFrameError):
        yd.frame_pose(model, data, yd.configuration(model), "no_such_frame")
    with pytest.raises(yd.ConfigNotFoundError):
        yd.load_config("no_such_config")


def test_joint_state_round_trip(model):
    q = yd.neutral_configuration(model, 0.013)
    names = list(reversed(yd.JOINT_STATE_NAMES))
    values = yd.joint_positions(model, q, names)
    assert len(set(yd.JOINT_STATE_NAMES)) == model.nq == len(values)
    assert yd.configuration_from_joint_positions(model, names, values) == pytest.approx(q)
    partial = yd.configuration_from_joint_positions(model, ["gripper_l_joint"], [0.02], base=q)
    assert yd.joint_positions(model, partial, ["gripper_l_joint", "gripper_r_joint"]) == pytest.approx(
        [0.02, 0.013]
    )
    with pytest.raises(yd.ConfigurationError):
        yd.configuration_from_joint_positions(model, ["yumi_joint_8_r"], [0.0])
    with pytest.raises(yd.ConfigurationError):
        yd.configuration_from_joint_positions(model, ["gripper_l_joint"], [float("nan")])


def test_package_is_found_through_the_ament_index(monkeypatch):
    from ament_index_python.packages import get_package_share_directory

    monkeypatch.setenv("AMENT_PREFIX_PATH", str(ROOT / ".venv"))
    share = Path(get_package_share_directory("yumi_description"))
    assert share.resolve() == (ROOT / "robots/yumi").resolve()
    assert (share / "urdf/yumi.urdf").is_file() and (share / "package.xml").is_file()
    assert os.path.samefile(share / "config/kinect.yaml", yd.config_path("kinect"))

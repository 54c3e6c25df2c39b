"""The executor is not YuMi code: Baxter from example-robot-data's URDF, with config/baxter.yaml, in the same sim.

The gelatin box (89 x 30 x 73 mm) is held across its 30 mm side by Baxter's left paddle gripper at
the config's holding pose, its faces along the holding tcp's axes (as tests/executor/test_executor.py
does on the YuMi): the object frame O is the holding tcp at the start, finger 1 at (0, -15, 0) mm.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dmg_executor.arms import DualArm
from dmg_executor.collision import SceneChecker
from dmg_executor.exceptions import NoIKSolution
from dmg_executor.executor import Executor
from dmg_executor.ik import DualArmIK
from dmg_executor.push import O_T_tcp, Phase, PushSettings, phase_targets, pusher_orientations, pushes_of
from dmg_executor.robot import RobotConfig, installed_file
from dmg_executor.sim import PushSim
from dmg_executor.world import SlipModel
from dmg_perception.shapes import make_box
from dmg_planner.cloud import ObjectCloud
from dmg_planner.geometry import err_o_percent
from dmg_planner.grasp import Grasp
from dmg_planner.motions import Motion

BOX = (0.0892, 0.0300, 0.0731)
GI = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])


@pytest.fixture(scope="module")
def arms():
    return DualArm.from_robot("baxter")


@pytest.fixture(scope="module")
def setup(arms):
    r = arms.robot
    ex = Executor(
        arms, settings=PushSettings.for_robot(arms, r.holder, r.pusher), holder=r.holder, pusher=r.pusher
    )
    shape = make_box(*BOX)
    P, N = shape.sample_surface(8000, rng=0)
    return ex, shape, ObjectCloud(P, N), arms.configuration(**r.hold_arms())


def slide(dx: float) -> Motion:
    """Fingertips dx along +x of O: the pusher presses the +x face and pushes the box by dx along -x."""
    return Motion(
        "translation",
        finger1=GI.g1 + [dx, 0, 0],
        finger2=GI.g2 + [dx, 0, 0],
        push_point=np.array([BOX[0] / 2, 0.0, 0.0]),
        push_direction=np.array([-1.0, 0.0, 0.0]),
    )


def test_baxter_loads_from_the_installed_example_robot_data(arms):
    """The URDF comes from the wheel's files (found through its distribution, no path written down),
    with 7 joints per arm, the electric grippers' fingers and the head camera."""
    urdf, share = installed_file(
        "example-robot-data", "example-robot-data/robots/baxter_description/urdf/baxter.urdf"
    )
    assert arms.robot.urdf == urdf and urdf.is_file() and "site-packages" in str(urdf)
    assert arms.nq == 19  # 14 arm joints, the head pan, 4 finger joints
    for side, prefix in (("right", "right_"), ("left", "left_")):
        arm = arms.arm(side)
        assert len(arm.joints) == 7 and all(j.startswith(prefix) for j in arm.joints)
        assert arm.tcp_frame == f"{side}_gripper"
    assert arms.model.existFrame(arms.robot.camera_frame)
    assert "table_0" in [g.name for g in arms.collision_model.geometryObjects]


@pytest.mark.parametrize("opening", [0.016, 0.03, 0.057])
def test_the_paddles_open_as_wide_as_asked(arms, opening):
    """with_opening puts the left paddles' inner faces `opening` apart, measured on the URDF's own
    collision boxes: catches a finger mimic set without its -1 (the second finger out of its range, or
    moving the wrong way) and a wrong closed_opening."""
    q = arms.with_opening(arms.configuration(), "left", opening)
    assert arms.opening(q, "left") == pytest.approx(opening)
    data, geom = arms.model.createData(), pin.GeometryData(arms.collision_model)
    pin.framesForwardKinematics(arms.model, data, q)
    pin.updateGeometryPlacements(arms.model, data, arms.collision_model, geom)
    tcp = data.oMf[arms.arm("left").tcp_frame_id]
    inner = []
    for name in ("l_gripper_l_finger_tip_0", "l_gripper_r_finger_tip_0"):
        k = arms.collision_model.getGeometryId(name)
        y = (tcp.inverse() * geom.oMg[k]).translation[1]
        inner.append(abs(y) - arms.collision_model.geometryObjects[k].geometry.halfSide[1])
    assert sum(inner) == pytest.approx(opening, abs=2e-4)


def test_the_holding_pose_is_where_the_config_says_and_free(arms):
    """hold: arms put the holder's tcp at hold: position / rotation (forward kinematics), collision-free."""
    r = arms.robot
    q = arms.configuration(**r.hold_arms())
    assert np.allclose(arms.tcp_pose(q, r.holder), r.hold_pose(), atol=1e-3)
    assert SceneChecker(arms, holder=r.holder).colliding_pairs(q) == []


def test_ik_reaches_a_push_pose(arms, setup):
    """The pusher's contact pose of the slide (pad flat on the +x face), for each of the executor's
    pusher orientations: IK from the holding pose; every solution it returns is checked by the full
    model's forward kinematics within 1 mm and 1 degree, the holder untouched, and some orientations
    are reached. Catches IK on another robot's joints or frames (a reduced model's joints written back
    to the wrong q entries) and a pusher that reaches none of them."""
    ex, shape, cloud, q0 = setup
    r = arms.robot
    p = pushes_of([slide(0.015)], GI, cloud, ex.settings)[0]
    world_T_O = arms.tcp_pose(q0, r.holder) @ np.linalg.inv(O_T_tcp(GI))
    ik = DualArmIK(arms)
    reached = 0
    for R, side in pusher_orientations(-world_T_O[:3, :3] @ p.normal_O, np.array([0.0, 0.0, -1.0])):
        target = phase_targets(p, world_T_O, R, side, r.pusher, r.holder, ex.settings)[Phase.CONTACT][-1]
        try:
            q = ik.solve(q0, target)
        except NoIKSolution:
            continue
        T = arms.tcp_pose(q, r.pusher)
        assert np.linalg.norm(T[:3, 3] - target[r.pusher][:3, 3]) <= 1e-3
        angle = np.arccos(np.clip((np.trace(T[:3, :3].T @ target[r.pusher][:3, :3]) - 1) / 2, -1, 1))
        assert np.degrees(angle) <= 1.0
        assert np.array_equal(arms.arm_q(q, r.holder), arms.arm_q(q0, r.holder))
        reached += 1
    assert reached >= 1  # (3 of the 16 from the holding pose in one solve; the executor walks there)


def test_a_translation_push_moves_the_true_box_as_planned(setup):
    """15 mm along +x: planned by the same executor, run on the exact sim, the grasp reached is the
    planned one within 1 mm. Catches the YuMi's finger depth used for Baxter's pusher (its outer faces
    lie 22.4 mm from its tcp, not 8: the pad would sink into the box) and a PushSim that closes the
    YuMi's gripper instead of Baxter's."""
    ex, shape, cloud, q0 = setup
    plan = ex.plan(q0, [slide(0.015)], GI, cloud)
    sim = PushSim(ex.arms, shape, q0, np.eye(4), slip=SlipModel.exact(), holder=ex.holder, pusher=ex.pusher)
    assert sim.obj.opening == pytest.approx(0.030, abs=1e-3)
    done = ex.run(sim, plan)
    assert len(done) == len(plan.phases) and [ph.phase for ph in plan.phases] == list(Phase)
    G = sim.grasp()
    assert sim.held
    assert np.allclose(G.g1, [0.015, -0.015, 0.0], atol=1e-3), G.g1
    assert err_o_percent(G.q_wxyz, GI.q_wxyz) < 1.0


def test_the_yumi_config_is_yumi_description():
    """The YuMi's RobotConfig names yumi_description's joints and frames (the executor's defaults)."""
    import yumi_description as yd

    r = RobotConfig.yumi()
    assert r.is_yumi and r.arm_joints["left"] == tuple(yd.ARM_JOINTS["left"])
    assert r.tcp_frames["right"] == yd.GRIPPER_FRAMES["right"]["tcp"]

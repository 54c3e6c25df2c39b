"""SceneChecker: the YuMi against itself, the table and the object held in one gripper (coal OcTree)."""

import coal
import numpy as np
import pinocchio as pin
import pytest

import yumi_description as yd
from dmg_executor.arms import FACING, DualArm
from dmg_executor.collision import HandScreen, SceneChecker, object_octree
from dmg_executor.exceptions import ExecutorError
from dmg_executor.ik import DualArmIK

OPENING = 0.015  # [m] each holding finger's travel: the 30 mm box below fits between the pads


@pytest.fixture(scope="module")
def arms():
    return DualArm.from_config()


@pytest.fixture(scope="module")
def q_hold(arms):
    """FACING pose: the right gripper holds, the left one 0.2 m to its left faces it (pads closed)."""
    return arms.with_finger(arms.configuration(**FACING, finger=0.0), "right", OPENING)


def box_surface(lo, hi, n=20000, seed=0):
    """n points on the surface of the axis-aligned box [lo, hi] [m]."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    P = rng.uniform(lo, hi, (n, 3))
    axis, upper = rng.integers(0, 3, n), rng.integers(0, 2, n).astype(bool)
    P[np.arange(n), axis] = np.where(upper, hi[axis], lo[axis])
    return P


def bar_to_the_left_tips(arms, q, beyond):
    """A 30 x 30 mm bar in the right tcp frame along its grasp line (y), around the left tcp's x and z,
    from y = OPENING to `beyond` [m] past the left gripper's fingertips (negative: short of them)."""
    right_T_left = np.linalg.solve(arms.tcp_pose(q, "right"), arms.tcp_pose(q, "left"))
    x, y, z = right_T_left[:3, 3]  # about (-0.02, -0.20, 0.03): the left tcp on the right's -y side
    return box_surface([x - 0.015, y - beyond, z - 0.015], [x + 0.015, OPENING, z + 0.015])


def test_free_pose_reports_nothing(arms, q_hold):
    """The bar ends 10 mm short of the left fingertips (more than the 4 mm voxels can add)."""
    checker = SceneChecker(arms, bar_to_the_left_tips(arms, q_hold, beyond=-0.010), holder="right")
    assert checker.colliding_pairs(q_hold) == []
    assert not checker.in_collision(q_hold)


def test_pusher_finger_inside_the_object_unless_allowed(arms, q_hold):
    checker = SceneChecker(arms, bar_to_the_left_tips(arms, q_hold, beyond=0.010), holder="right")
    pads = checker.finger_pads("left")
    assert pads == ("gripper_l_finger_r_0", "gripper_l_finger_l_0")
    assert sorted(checker.colliding_pairs(q_hold)) == sorted((pad, "object") for pad in pads)
    assert checker.in_collision(q_hold)
    assert checker.colliding_pairs(q_hold, allowed=set(pads)) == []
    assert not checker.in_collision(q_hold, allowed=set(pads))
    assert checker.colliding_pairs(q_hold, allowed={pads[0]}) == [(pads[1], "object")]
    assert checker.in_collision(q_hold)  # allowing is per call


def test_the_holders_pads_may_always_touch_the_object(arms, q_hold):
    """A 30 mm cube between the right fingers, squeezed to 5 mm each: the pads 10 mm deep in it."""
    cube = box_surface([-0.015, -0.015, -0.04], [0.015, 0.015, -0.01])
    checker = SceneChecker(arms, cube, holder="right")
    assert checker.colliding_pairs(arms.with_finger(q_hold, "right", 0.005)) == []
    # a cube reaching back to the palm (its face at tcp z = -52 mm) is a collision: palms are not pads
    deep = SceneChecker(arms, box_surface([-0.015, -0.015, -0.06], [0.015, 0.015, -0.01]), holder="right")
    assert deep.colliding_pairs(q_hold) == [("gripper_r_base_0", "object")]


@pytest.fixture(scope="module")
def q_table(arms, q_hold):
    """The right gripper pointing straight down with its fingertips 30 mm below the table top (0.75 m)."""
    world_T_target = np.eye(4)
    world_T_target[:3, :3] = np.diag([1.0, -1.0, -1.0])
    world_T_target[:3, 3] = [0.4, -0.3, 0.72]
    return DualArmIK(arms).solve(q_hold, {"right": world_T_target})


def test_arm_inside_the_table(arms, q_table):
    pairs = SceneChecker(arms).colliding_pairs(q_table)
    assert ("table_0", "gripper_r_finger_r_0") in pairs and ("table_0", "gripper_r_finger_l_0") in pairs
    assert all("table_0" in pair for pair in pairs)
    world_T_target = np.eye(4)
    world_T_target[:3, :3] = np.diag([1.0, -1.0, -1.0])
    world_T_target[:3, 3] = [0.4, -0.3, 0.80]  # lifted: fingertips 5 cm above the table top
    lifted = DualArmIK(arms).solve(q_table, {"right": world_T_target})
    assert SceneChecker(arms).colliding_pairs(lifted) == []


def test_held_object_against_the_table(arms, q_table):
    """A 30 mm cube held between the fingers (tcp z -40 to -10 mm: 0.73 to 0.76 m high) is in the table."""
    cube = box_surface([-0.015, -0.015, -0.04], [0.015, 0.015, -0.01])
    pairs = SceneChecker(arms, cube, holder="right").colliding_pairs(q_table)
    assert ("table_0", "object") in pairs


def test_robot_pairs_are_yumi_descriptions(arms):
    """All joints zero: the two wrists collide (docs/ROBOT.md); the same pairs as yd.CollisionChecker."""
    q = arms.configuration()
    expected = yd.CollisionChecker(arms.model, arms.collision_model).colliding_pairs(q)
    assert expected
    assert SceneChecker(arms).colliding_pairs(q) == expected
    assert len(SceneChecker(arms).geom_model.collisionPairs) == len(
        yd.self_collision_pairs(arms.model, arms.collision_model)
    )


def test_set_object_replaces_and_removes(arms, q_hold):
    checker = SceneChecker(arms, bar_to_the_left_tips(arms, q_hold, beyond=0.010))
    n_robot = len(yd.self_collision_pairs(arms.model, arms.collision_model))
    assert len(checker.geom_model.collisionPairs) == n_robot + len(arms.collision_model.geometryObjects)
    checker.set_object(None)
    assert len(checker.geom_model.collisionPairs) == n_robot
    assert checker.colliding_pairs(q_hold) == []
    checker.set_object(bar_to_the_left_tips(arms, q_hold, beyond=0.010), holder="right")
    assert checker.in_collision(q_hold)


def test_the_inside_of_the_object_is_filled():
    """A hollow sphere (points on its surface only) still collides with a small box at its centre."""
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(20000, 3))
    shell = 0.05 * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    tree = object_octree(shell, resolution=0.004)
    request, result = coal.CollisionRequest(), coal.CollisionResult()
    at_centre = coal.collide(
        tree, coal.Transform3s(), coal.Box(0.01, 0.01, 0.01), coal.Transform3s(), request, result
    )
    assert at_centre > 0
    far = coal.Transform3s(np.eye(3), np.array([0.0, 0.0, 0.08]))
    assert (
        coal.collide(
            tree, coal.Transform3s(), coal.Box(0.01, 0.01, 0.01), far, request, coal.CollisionResult()
        )
        == 0
    )


def test_the_object_rides_on_the_holders_tcp(arms, q_hold):
    checker = SceneChecker(arms, box_surface([-0.01] * 3, [0.01] * 3), holder="left")
    obj = checker.geom_model.geometryObjects[checker.geom_model.getGeometryId("object")]
    frame = arms.model.frames[arms.arm("left").tcp_frame_id]
    assert obj.parentJoint == frame.parentJoint
    data = arms.model.createData()
    pin.framesForwardKinematics(arms.model, data, q_hold)
    world_T_object = data.oMi[obj.parentJoint] * obj.placement
    assert world_T_object.homogeneous == pytest.approx(arms.tcp_pose(q_hold, "left"))


def test_bad_input_is_a_clear_error(arms, q_hold):
    checker = SceneChecker(arms, box_surface([-0.01] * 3, [0.01] * 3))
    with pytest.raises(ExecutorError, match="no geometry object"):
        checker.colliding_pairs(q_hold, allowed={"gripper_l_fnger_r_0"})
    with pytest.raises(ExecutorError, match=r"shape \(N >= 1, 3\)"):
        SceneChecker(arms, np.zeros((5, 2)))
    with pytest.raises(ExecutorError, match="NaN"):
        SceneChecker(arms, np.full((5, 3), np.nan))
    with pytest.raises(ExecutorError, match="side must be one of"):
        SceneChecker(arms, holder="middle")


def test_moving_the_held_object_in_the_grip_moves_its_collisions():
    """set_object_pose places the same points elsewhere in the holding tcp without rebuilding them."""
    from dmg_executor.sim import HOLD_ARMS, hold_pose

    arms = DualArm.from_config()
    checker = SceneChecker(arms)
    q = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    assert np.allclose(arms.tcp_pose(q, "right"), hold_pose(), atol=1e-3)
    cube = np.random.default_rng(0).uniform(-0.02, 0.02, (3000, 3))
    checker.set_object(cube, "right")
    assert not [p for p in checker.colliding_pairs(q) if "object" in p]
    down = np.eye(4)
    down[:3, 3] = [
        0.0,
        -0.29,
        0.0,
    ]  # the tcp's y axis points up at the hold pose: 29 cm down is the table top
    checker.set_object_pose(down)
    assert any("table" in a + b and "object" in a + b for a, b in checker.colliding_pairs(q))
    checker.set_object_pose(np.eye(4))
    assert not [p for p in checker.colliding_pairs(q) if "object" in p]


def test_moving_sides_check_only_their_pairs(arms, q_table):
    """With moving={"right"} the right gripper in the table is still found (and the held object in
    it: the object is the holder's); with moving={"left"} neither is, though both are there.
    Catches a moving-set that drops the pairs of the side that moves, or forgets the held object."""
    cube = box_surface([-0.015, -0.015, -0.04], [0.015, 0.015, -0.01])
    checker = SceneChecker(arms, cube, holder="right")
    everything = checker.colliding_pairs(q_table)
    assert checker.colliding_pairs(q_table, moving={"right"}) == everything
    assert ("table_0", "object") in checker.colliding_pairs(q_table, moving={"right"})
    assert checker.colliding_pairs(q_table, moving={"left"}) == []
    assert checker.in_collision(q_table, moving={"right"})
    assert not checker.in_collision(q_table, moving={"left"})
    assert checker.colliding_pairs(q_table) == everything  # each set of pairs is its own


def test_the_object_alone_can_be_the_moving_part(arms, q_table):
    """moving={"left", "object"} (the object moving in a still holder's grasp, as during a push)
    finds the object in the table but not the holder's fingers there. Catches an OBJECT member
    ignored (the object's pairs dropped) or taken for the whole holder."""
    from dmg_executor.collision import OBJECT

    cube = box_surface([-0.015, -0.015, -0.04], [0.015, 0.015, -0.01])
    checker = SceneChecker(arms, cube, holder="right")
    pairs = checker.colliding_pairs(q_table, moving={"left", OBJECT})
    assert ("table_0", "object") in pairs
    assert all("object" in pair for pair in pairs)


def test_hand_screen_agrees_with_the_full_check_at_the_hands_pose(arms, q_hold):
    """The left hand alone, at the left tcp pose of q_hold, against the bar held by the right gripper:
    the same pairs as the full check where the bar reaches 10 mm past the fingertips, none where it
    ends 10 mm short, none with the pads allowed; moved 5 cm back along its approach axis, free.
    Catches a hand placed at the wrong offset from its tcp, a missing object, a wrong allowed set."""
    world_T_left = arms.tcp_pose(q_hold, "left")
    for beyond, expected in ((0.010, True), (-0.010, False)):
        checker = SceneChecker(arms, bar_to_the_left_tips(arms, q_hold, beyond=beyond), holder="right")
        screen = HandScreen(checker, "left", q_hold)
        hit = screen.first_collision([world_T_left])
        assert (hit is not None) == expected
        if expected:
            assert hit[0] == 0 and hit[1] in checker.colliding_pairs(q_hold)
            pads = frozenset(checker.finger_pads("left"))
            assert screen.first_collision([world_T_left], allowed=pads) is None
            back = world_T_left.copy()
            back[:3, 3] -= 0.05 * world_T_left[:3, 2]
            assert screen.first_collision([back, world_T_left]) == (1, hit[1])
            # the object lifted 20 cm (out of the hand's reach) frees the hand
            away = np.eye(4)
            away[:3, 3] = [0.0, 0.0, 0.2]
            screen.set_object_pose(away @ arms.tcp_pose(q_hold, "right"))
            assert screen.first_collision([world_T_left]) is None


def test_the_broad_phase_answers_as_every_pair_tested(arms, q_hold):
    """SceneChecker finds collisions through coal's AABB tree; yd.CollisionChecker tests every pair
    of the same set: on 200 random configurations around the holding pose (about half colliding),
    the same answer each time. Catches a broad phase built on other pairs or stale placements."""
    ours, every_pair = SceneChecker(arms), yd.CollisionChecker(arms.model, arms.collision_model)
    rng = np.random.default_rng(3)
    answers = []
    for _ in range(200):
        q = np.clip(q_hold + rng.normal(0.0, 0.4, q_hold.shape), arms.lower, arms.upper)
        answers.append((ours.in_collision(q), every_pair.in_collision(q)))
    assert all(a == b for a, b in answers)
    assert 30 < sum(a for a, _ in answers) < 170

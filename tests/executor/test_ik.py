"""DualArmIK: tcp pose targets to joints with pink's differential IK, one arm or both, single targets and paths."""

import numpy as np
import pytest

from dmg_executor.arms import FACING, DualArm
from dmg_executor.exceptions import ExecutorError, NoIKSolution, PathDiscontinuityError
from dmg_executor.ik import DualArmIK

POS_TOL, ROT_TOL = 1e-3, np.radians(1.0)


@pytest.fixture(scope="module")
def arms():
    return DualArm.from_config()


@pytest.fixture(scope="module")
def ik(arms):
    return DualArmIK(arms)


@pytest.fixture(scope="module")
def q_ready(arms):
    """Both grippers in front of the body: the right at RIGHT_ARM_IN_VIEW, the left 0.2 m to its left."""
    return arms.configuration(**FACING, finger=0.01)


def random_targets(arms, q_ready, sides, n, sigma=0.3, seed=0):
    """Reachable targets: the tcp poses of random configurations around q_ready (sigma rad per joint)."""
    rng = np.random.default_rng(seed)
    targets = []
    for _ in range(n):
        q = q_ready.copy()
        for side in sides:
            q[arms.arm(side).q_idx] += rng.normal(0.0, sigma, 7)
        q = np.clip(q, arms.lower, arms.upper)
        targets.append({side: arms.tcp_pose(q, side) for side in sides})
    return targets


def translated(world_T_tcp, offset):
    """The pose moved by offset [m] in world."""
    T = world_T_tcp.copy()
    T[:3, 3] += offset
    return T


@pytest.mark.parametrize("sides", [("right",), ("left",), ("right", "left")])
def test_reachable_targets_within_1_mm_and_1_degree(arms, ik, q_ready, sides):
    for targets in random_targets(arms, q_ready, sides, n=20):
        q = ik.solve(q_ready, targets, POS_TOL, ROT_TOL)
        for side, (position_error, orientation_error) in ik.errors(q, targets).items():
            assert position_error <= POS_TOL and orientation_error <= ROT_TOL, side
        assert arms.within_limits(q)
        others = [s for s in ("right", "left") if s not in sides]
        for side in others:  # an arm without a target keeps its joints
            np.testing.assert_array_equal(arms.arm_q(q, side), arms.arm_q(q_ready, side))
        fingers = [*arms.arm("right").finger_q_idx, *arms.arm("left").finger_q_idx]
        np.testing.assert_array_equal(q[fingers], q_ready[fingers])  # fingers are not IK joints


def test_errors_are_measured_independently_of_the_solver(arms, ik, q_ready):
    """ik.errors against a hand computation: a 3 mm, 2 degree offset target."""
    target = translated(arms.tcp_pose(q_ready, "right"), [0.003, 0.0, 0.0])
    c, s = np.cos(np.radians(2)), np.sin(np.radians(2))
    target[:3, :3] = target[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    position_error, orientation_error = ik.errors(q_ready, {"right": target})["right"]
    assert position_error == pytest.approx(0.003)
    assert np.degrees(orientation_error) == pytest.approx(2.0)


def test_unreachable_target_raises_with_its_residuals(arms, ik, q_ready):
    far = translated(arms.tcp_pose(q_ready, "right"), [2.0, 0.0, 0.0])
    with pytest.raises(NoIKSolution) as error:
        ik.solve(q_ready, {"right": far})
    assert error.value.side == "right" and error.value.waypoint is None
    assert error.value.position_error > 1.0  # the arm reaches about 0.6 m: it stays over a metre short
    assert "mm" in str(error.value) and "deg" in str(error.value)


def test_a_side_without_a_target_keeps_its_tcp(arms, ik, q_ready):
    target = translated(arms.tcp_pose(q_ready, "left"), [0.0, -0.03, 0.02])
    q = ik.solve(q_ready, {"left": target})
    assert arms.tcp_pose(q, "right") == pytest.approx(arms.tcp_pose(q_ready, "right"), abs=1e-12)
    assert ik.solve(q_ready, {}) == pytest.approx(q_ready)


def straight_line(arms, q, side, direction, length=0.05, step=0.002):
    """Waypoints moving one tcp along a world direction every `step` m, the other tcp held."""
    start = {s: arms.tcp_pose(q, s) for s in ("right", "left")}
    n = round(length / step)
    unit = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    return [{**start, side: translated(start[side], unit * step * (k + 1))} for k in range(n)]


@pytest.mark.parametrize(
    "side, direction", [("left", [0, -1, 0]), ("right", [1, 0, -1]), ("left", [0, 0, -1])]
)
def test_straight_line_path_is_followed_continuously(arms, ik, q_ready, side, direction):
    waypoints = straight_line(arms, q_ready, side, direction)
    path = ik.solve_path(q_ready, waypoints)
    assert path.shape == (25, 18)
    for q, targets in zip(path, waypoints, strict=True):
        for position_error, orientation_error in ik.errors(q, targets).values():
            assert position_error <= POS_TOL and orientation_error <= ROT_TOL
    steps = np.abs(np.diff(np.vstack([q_ready, path]), axis=0))
    assert steps.max() < 0.05  # rad per 2 mm: no branch change anywhere (max_joint_step is 0.3)


def test_both_arms_follow_lines_together(arms, ik, q_ready):
    left = straight_line(arms, q_ready, "left", [0, -1, 0])
    right = straight_line(arms, q_ready, "right", [0, 0, 1])
    waypoints = [{"left": a["left"], "right": b["right"]} for a, b in zip(left, right, strict=True)]
    path = ik.solve_path(q_ready, waypoints)
    for q, targets in zip(path, waypoints, strict=True):
        errors = ik.errors(q, targets)
        assert set(errors) == {"right", "left"}
        assert all(p <= POS_TOL and r <= ROT_TOL for p, r in errors.values())
    assert np.abs(np.diff(np.vstack([q_ready, path]), axis=0)).max() < 0.05


def test_a_jump_in_the_path_is_a_discontinuity(arms, ik, q_ready):
    waypoints = straight_line(arms, q_ready, "left", [0, -1, 0], length=0.01)
    jump = translated(waypoints[-1]["left"], [0.0, 0.0, 0.25])  # reachable, but 25 cm from the last
    waypoints.append({"left": jump})
    with pytest.raises(PathDiscontinuityError) as error:
        ik.solve_path(q_ready, waypoints)
    assert error.value.waypoint == 5 and error.value.step > error.value.max_step
    assert "waypoint 5" in str(error.value) and "rad" in str(error.value)
    ik.solve(q_ready, {"left": jump})  # the jump target itself is reachable


def test_an_unreachable_waypoint_names_its_index(arms, ik, q_ready):
    waypoints = straight_line(arms, q_ready, "right", [1, 0, 0], length=0.01)
    waypoints[3] = {"right": translated(waypoints[3]["right"], [2.0, 0, 0])}
    with pytest.raises(NoIKSolution) as error:
        ik.solve_path(q_ready, waypoints)
    assert error.value.waypoint == 3 and error.value.side == "right"
    assert "at waypoint 3" in str(error.value)


def test_a_seed_slightly_outside_its_limits_is_clipped(arms, ik, q_ready):
    q0 = q_ready.copy()
    j2 = arms.arm("left").q_idx[1]
    q0[j2] = arms.upper[j2] + 1e-4  # a measured joint state a hair beyond the limit
    target = arms.tcp_pose(q_ready, "left")
    q = ik.solve(q0, {"left": target})
    assert arms.within_limits(q)


def test_malformed_targets_are_clear_errors(arms, ik, q_ready):
    with pytest.raises(ExecutorError, match="side must be one of"):
        ik.solve(q_ready, {"middle": np.eye(4)})
    with pytest.raises(ExecutorError, match="finite 4x4"):
        ik.solve(q_ready, {"right": np.eye(3)})
    with pytest.raises(ExecutorError, match="not a rotation"):
        ik.solve(q_ready, {"right": np.diag([2.0, 1.0, 1.0, 1.0])})
    with pytest.raises(ExecutorError, match="at least one waypoint"):
        ik.solve_path(q_ready, [])


def test_restarts_rescue_a_seed_that_stalls(arms, q_ready):
    """A far target (joints moved 1 rad at random) on which pink from q_ready alone stalls."""
    targets = random_targets(arms, q_ready, ("right",), n=7, sigma=1.0)[6]
    with pytest.raises(NoIKSolution):
        DualArmIK(arms, restarts=0).solve(q_ready, targets)
    ik = DualArmIK(arms)
    q = ik.solve(q_ready, targets)
    position_error, orientation_error = ik.errors(q, targets)["right"]
    assert position_error <= POS_TOL and orientation_error <= ROT_TOL


def _pink_step(ik, problem, q, targets, seed):
    """pink.solve_ik's displacement for one step of `problem` at the reduced q (the reference)."""
    import pink
    import pinocchio as pin

    for side, task in problem.tasks.items():
        task.set_target(pin.SE3(targets[side]))
    problem.posture.set_target(ik._posture(seed)[problem.q_idx])
    configuration = pink.Configuration(problem.model, problem.data, q)
    tasks = [*problem.tasks.values(), problem.posture]
    return ik.dt * pink.solve_ik(
        configuration, tasks, ik.dt, solver="daqp", limits=problem.limits, damping=1e-8
    )


@pytest.mark.parametrize("sides", [("right",), ("left",), ("right", "left")])
def test_the_qp_backend_takes_pinks_step(arms, q_ready, sides):
    """The QP built here (objective, limit box) gives pink.solve_ik's step: free, at the velocity
    limit (a far target) and against a joint limit (a joint 5 mrad from its upper limit, pushed past
    it). Catches a wrong sign or weight in H or c, a dropped posture term, a limit left out of the box."""
    import pinocchio as pin

    ik = DualArmIK(arms)
    problem = ik._problems[sides]
    near, past = q_ready.copy(), q_ready.copy()
    j = arms.arm(sides[0]).q_idx[3]
    near[j], past[j] = arms.upper[j] - 0.005, arms.upper[j] + 0.3
    cases = [
        (q_ready, random_targets(arms, q_ready, sides, n=1, sigma=0.05, seed=1)[0]),  # free
        (q_ready, random_targets(arms, q_ready, sides, n=1, sigma=1.0, seed=2)[0]),  # velocity limit
        (near, {s: arms.tcp_pose(past, s) for s in sides}),  # joint limit (the target lies past it)
    ]
    active = {"velocity": False, "position": False}
    for seed, targets in cases:
        q = seed[problem.q_idx]
        goals = {s: pin.SE3(targets[s]) for s in sides}
        H, c, _ = ik._objective(problem, q, goals, ik._posture(seed)[problem.q_idx])
        dq = ik._step(problem, q, H, c)
        np.testing.assert_allclose(dq, _pink_step(ik, problem, q, targets, seed), atol=1e-9)
        active["velocity"] |= bool(np.any(np.isclose(np.abs(dq), problem.velocity * ik.dt)))
        active["position"] |= bool(np.any(np.isclose(dq, 0.5 * (problem.upper - q))))
    assert all(active.values()), active  # both limits were met, so the box was tested


def test_both_backends_give_the_same_solutions(arms, q_ready):
    """Whole solves (iterations, convergence, restarts) agree between the backends."""
    qp, reference = DualArmIK(arms), DualArmIK(arms, backend="pink")
    for sides in [("right",), ("left",), ("right", "left")]:
        for targets in random_targets(arms, q_ready, sides, n=4, seed=3):
            np.testing.assert_allclose(
                qp.solve(q_ready, targets), reference.solve(q_ready, targets), atol=1e-7
            )


def test_an_unknown_backend_is_refused(arms):
    with pytest.raises(ExecutorError, match="backend must be one of"):
        DualArmIK(arms, backend="osqp")

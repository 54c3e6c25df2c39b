"""Time parametrisation with toppra, and the independent 1 kHz check of limits and collisions."""

import numpy as np
import pytest

from dmg_executor.arms import FACING, DualArm
from dmg_executor.collision import SceneChecker
from dmg_executor.exceptions import ExecutorError, TrajectoryLimitError
from dmg_executor.ik import DualArmIK
from dmg_executor.trajectory import Trajectory, check_trajectory, path_parameter, time_parametrize


@pytest.fixture(scope="module")
def arms():
    return DualArm.from_config()


@pytest.fixture(scope="module")
def q_ready(arms):
    return arms.configuration(**FACING, finger=0.01)


@pytest.fixture(scope="module")
def line_path(arms, q_ready):
    """q_ready, then the left tcp 5 cm along -y every 2 mm (IK), the right one held: (26, 18)."""
    start = {s: arms.tcp_pose(q_ready, s) for s in ("right", "left")}
    waypoints = []
    for k in range(1, 26):
        left = start["left"].copy()
        left[1, 3] -= 0.002 * k
        waypoints.append({**start, "left": left})
    return np.vstack([q_ready, DualArmIK(arms).solve_path(q_ready, waypoints)])


def random_paths(arms, q_ready, n, sigma, seed=0, max_waypoints=12):
    """Random walks in joint space from q_ready (sigma rad or m per step), clipped to the limits."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        K = int(rng.integers(2, max_waypoints + 1))
        steps = rng.normal(0.0, sigma, (K, arms.nq))
        yield np.clip(q_ready + np.cumsum(steps, axis=0), arms.lower, arms.upper)


def test_ik_line_is_parametrised_within_limits(arms, line_path):
    traj = time_parametrize(line_path, arms)
    assert check_trajectory(traj, arms) == []
    assert 0.1 < traj.duration < 2.0
    q, qd, qdd = traj.sample(0.0)
    np.testing.assert_allclose(q, line_path[0], atol=1e-9)
    np.testing.assert_allclose(qd, 0.0, atol=1e-9)  # from rest
    q, qd, _ = traj.sample(traj.duration)
    np.testing.assert_allclose(q, line_path[-1], atol=1e-9)
    np.testing.assert_allclose(qd, 0.0, atol=1e-6)  # to rest
    _, _, Qd, Qdd = traj.sample_rate(1000.0)
    binding = max((np.abs(Qd) / arms.velocity_limit).max(), (np.abs(Qdd) / arms.acceleration_limit).max())
    assert binding > 0.95  # time-optimal: a limit binds somewhere (5 cm: the accelerations)


def test_the_trajectory_follows_the_path(arms, line_path):
    """Every 1 kHz sample lies on the path: between two consecutive waypoints, joint by joint."""
    traj = time_parametrize(line_path, arms)
    _, Q, _, _ = traj.sample_rate(1000.0)
    lo, hi = np.minimum(line_path[:-1], line_path[1:]), np.maximum(line_path[:-1], line_path[1:])
    ss = path_parameter(line_path, arms.velocity_limit)
    for q in Q:
        s = path_parameter(np.vstack([line_path[0], q]), arms.velocity_limit)[-1]
        k = int(np.clip(np.searchsorted(ss, s) - 1, 0, len(ss) - 2))
        near = [max(k - 1, 0), k, min(k + 1, len(lo) - 1)]
        assert any(np.all((q >= lo[j] - 1e-9) & (q <= hi[j] + 1e-9)) for j in near)


def test_planted_too_fast_trajectory_fails_the_check(arms, line_path):
    traj = time_parametrize(line_path, arms)
    fast = traj.scaled(1.5)  # velocities x 1.5, accelerations x 2.25
    violations = check_trajectory(fast, arms)
    assert {v.kind for v in violations} >= {"acceleration"}
    worst = max(v.value / v.limit for v in violations)
    assert 1.5 < worst <= 2.25 * 1.001
    assert all(v.samples > 0 and 0.0 <= v.time <= fast.duration for v in violations)
    assert "beyond its limit" in str(violations[0])


def test_the_check_does_not_trust_the_trajectorys_own_derivatives(arms, line_path):
    """A trajectory whose velocities and accelerations read zero is still caught, by finite differences."""

    class Lying(Trajectory):
        def _at(self, t):
            t, Q, Qd, Qdd = super()._at(t)
            return t, Q, 0 * Qd, 0 * Qdd

    honest = time_parametrize(line_path, arms).scaled(3.0)
    lying = Lying(honest.path_q, honest._parametrized, honest.speed)
    assert np.abs(lying.sample_rate(100.0)[2]).max() == 0.0
    caught = {(v.kind, v.name) for v in check_trajectory(lying, arms)}
    assert caught == {(v.kind, v.name) for v in check_trajectory(honest, arms)}
    assert {kind for kind, _ in caught} == {"velocity", "acceleration"}


def test_scaled_limits_are_kept(arms, line_path):
    full = time_parametrize(line_path, arms)
    slow = time_parametrize(line_path, arms, v_scale=0.2, a_scale=0.3)
    assert slow.duration > full.duration
    _, _, Qd, Qdd = slow.sample_rate(1000.0)
    assert (np.abs(Qd) / arms.velocity_limit).max() <= 0.2
    assert (np.abs(Qdd) / arms.acceleration_limit).max() <= 0.3


def test_tcp_speed_limit(arms, line_path):
    traj = time_parametrize(line_path, arms, tcp_speed=0.1)
    t, Q, _, _ = traj.sample_rate(1000.0)
    left = np.array([arms.tcp_pose(q, "left")[:3, 3] for q in Q])
    speed = np.linalg.norm(np.diff(left, axis=0), axis=1) / np.diff(t)
    assert 0.09 < speed.max() <= 0.1 * 1.01  # enforced at toppra's gridpoints: within 1 % between them
    assert traj.duration > 0.05 / 0.1  # 5 cm at 0.1 m/s
    assert check_trajectory(traj, arms) == []


@pytest.mark.parametrize("sigma", [0.01, 0.05, 0.3])
def test_random_joint_paths_pass_the_check(arms, q_ready, sigma):
    """Sparse and dense paths, waypoints at the limits (clipped), at random scales of the limits."""
    rng = np.random.default_rng(1)
    for path in random_paths(arms, q_ready, n=15, sigma=sigma):
        traj = time_parametrize(path, arms, v_scale=rng.uniform(0.1, 1.0), a_scale=rng.uniform(0.1, 1.0))
        violations = check_trajectory(traj, arms)
        assert violations == [], [str(v) for v in violations]


def test_a_finger_that_closes_then_holds_never_goes_below_zero(arms, q_ready):
    """The arm keeps moving after the finger has closed: an interpolating spline would undershoot 0."""
    path = np.repeat(q_ready[None], 4, axis=0)
    right = arms.arm("right")
    path[:, right.q_idx[0]] += [0.0, 0.1, 0.3, 0.6]
    path[:, right.finger_q_idx] = np.array([0.02, 0.0, 0.0, 0.0])[:, None]
    traj = time_parametrize(path, arms)
    assert check_trajectory(traj, arms) == []
    _, Q, _, _ = traj.sample_rate(1000.0)
    assert Q[:, right.finger_q_idx].min() >= 0.0


def test_one_waypoint_or_repeated_waypoints_give_a_hold(arms, q_ready):
    for path in (q_ready[None], np.repeat(q_ready[None], 3, axis=0)):
        traj = time_parametrize(path, arms)
        assert traj.is_hold and traj.duration == 0.0
        q, qd, qdd = traj.sample(0.7)
        np.testing.assert_array_equal(q, q_ready)
        assert not qd.any() and not qdd.any()
        t, Q, _, _ = traj.sample_rate(1000.0)
        assert t.tolist() == [0.0] and Q.shape == (1, 18)
        assert check_trajectory(traj, arms) == []


def test_repeated_waypoints_inside_a_path_are_dropped(arms, q_ready, line_path):
    path = np.vstack([line_path[:1], line_path[:1], line_path[:10], line_path[9:10], line_path[10:]])
    traj = time_parametrize(path, arms)
    assert len(traj.path_q) == len(line_path)
    assert check_trajectory(traj, arms) == []


def test_sample_rate_covers_the_whole_trajectory(arms, line_path):
    traj = time_parametrize(line_path, arms)
    t, Q, Qd, Qdd = traj.sample_rate(250.0)
    assert t[0] == 0.0 and t[-1] == pytest.approx(traj.duration)
    assert np.diff(t).max() <= 1 / 250 + 1e-12
    assert Q.shape == Qd.shape == Qdd.shape == (len(t), 18)


def test_planted_position_violation_is_reported(arms, q_ready):
    """Parametrised for a robot with joint 2 of the left arm allowed 0.5 rad further, checked on the real one."""
    j2 = arms.arm("left").q_idx[1]
    wide = DualArm(arms.model, arms.collision_model)
    wide.upper = arms.upper.copy()
    wide.upper[j2] += 0.5
    path = np.vstack([q_ready, q_ready])
    path[1, j2] = arms.upper[j2] + 0.3
    violations = check_trajectory(time_parametrize(path, wide), arms)
    assert [(v.kind, v.name) for v in violations] == [("position", "yumi_joint_2_l")]
    assert violations[0].value == pytest.approx(arms.upper[j2] + 0.3)
    assert violations[0].limit == pytest.approx(arms.upper[j2])


def test_the_check_reports_collisions(arms, q_ready):
    """A hold in a pose where the two wrists collide (all joints zero, docs/ROBOT.md)."""
    traj = time_parametrize(arms.configuration()[None], arms)
    violations = check_trajectory(traj, arms, checker=SceneChecker(arms))
    assert violations and {v.kind for v in violations} == {"collision"}
    assert check_trajectory(time_parametrize(q_ready[None], arms), arms, checker=SceneChecker(arms)) == []


def test_bad_paths_are_clear_errors(arms, q_ready):
    outside = q_ready.copy()
    outside[arms.arm("right").q_idx[1]] = 1.0  # joint 2 goes to 0.76 rad at most
    with pytest.raises(TrajectoryLimitError, match="waypoint 1: yumi_joint_2_r at 1.0000 is outside"):
        time_parametrize(np.vstack([q_ready, outside]), arms)
    with pytest.raises(ExecutorError, match="shape"):
        time_parametrize(np.zeros((3, 14)), arms)
    with pytest.raises(ExecutorError, match="v_scale"):
        time_parametrize(q_ready[None], arms, v_scale=1.5)
    with pytest.raises(ExecutorError, match="NaN"):
        time_parametrize(np.full((2, 18), np.nan), arms)


def test_a_corner_is_passed_at_rest_and_every_waypoint_on_the_way(arms, q_ready):
    """A joint-space transit (straight, 21 waypoints) then a turn of about 70 degrees:
    the trajectory stops at the corner, goes through every waypoint (those the straight line makes
    redundant too) and stays within limits. Catches chaining pieces in the wrong place (the corner
    missed, or passed at speed) and dropping waypoints that are not on the line."""
    i, j = arms.arm("left").q_idx[:2]
    path = np.repeat(q_ready[None], 31, axis=0)
    path[:21, i] += np.linspace(0.0, 0.4, 21)
    path[:21, j] += np.linspace(0.0, 0.08, 21)
    path[21:, i] += 0.4 + np.linspace(0.0, 0.06, 11)[1:]  # (both joints keep going the same way:
    path[21:, j] += 0.08 + np.linspace(0.0, 0.3, 11)[1:]  # PCHIP alone would not stop there)
    traj = time_parametrize(path, arms, v_scale=0.5, a_scale=0.5)
    assert check_trajectory(traj, arms) == []
    t, Q, Qd, _ = traj.sample_rate(1000.0)
    at_corner = int(np.argmin(np.linalg.norm(Q - path[20], axis=1)))
    assert np.linalg.norm(Q[at_corner] - path[20]) < 1e-3
    assert np.abs(Qd[at_corner]).max() < 0.05  # at rest there (1 ms samples: nearly 0)
    assert 0.1 < t[at_corner] < traj.duration - 0.1
    for q in path:  # the line's inner waypoints are on the trajectory as well
        assert np.linalg.norm(Q - q, axis=1).min() < 2e-3

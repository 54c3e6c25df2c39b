"""Time parametrisation of joint paths within the YuMi's velocity and acceleration limits (toppra).

A path is a (K, nq) array of full configurations (the 14 arm joints and the 4 finger joints; the
fingers are interpolated like the others, within their own limits). It becomes a curve q(s) through
the waypoints, with s the cumulative time the waypoints are apart at full speed
(max_i |dq_i| / vmax_i), and TOPP-RA finds the fastest s(t) that starts and ends at rest.

Choices, each measured on random and IK paths (see tests/executor/test_trajectory.py):
- q(s) is PCHIP (shape-preserving, C1), not toppra's cubic spline: a spline overshoots between
  waypoints (by radians on sparse paths) and leaves the position limits; PCHIP stays between
  neighbouring waypoints. Its q'' jumps at waypoints, so the acceleration constraint evaluates each
  interval on its own polynomial piece (PiecewiseAccelerationConstraint) and the waypoints are
  gridpoints.
- Gridpoints every GRID_STEP at most, closer where the path bends (chord error under GRID_ERROR).
- Output by toppra's ParametrizeConstAccel, so q(t) stays exactly on q(s). toppra enforces the
  limits at the gridpoints only; check_trajectory verifies the samples in between at 1 kHz.
  Measured on 200 random joint paths (2 to 30 waypoints, steps of 3 mrad to 0.3 rad, waypoints
  clipped to the limits, random v_scale / a_scale): 0 broke a limit; with toppra's plain
  acceleration constraint 115 did (up to 4.7 x), without the curvature refinement 18 (up to 2 x).
  The plan uses (1 - LIMIT_MARGIN) of each limit all the same, for paths unlike those.

Parametrise one straight motion at a time (approach, push, retreat): each phase starts and ends at
rest anyway (contact is detected between phases), and a path through a corner turns it at speed.
Within a path, the trajectory also comes to rest where the path turns by more than CORNER_ANGLE
(the end of a joint-space transit, the lift before an approach): one toppra problem per piece, the
pieces chained (Chain). Waypoints on a straight joint-space line between their neighbours (a
transit's) shape nothing and are left out of toppra's problem. Both keep the gridpoints few (toppra's
time grows with them; a corner taken at speed needs many).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint
import toppra.interpolator
from scipy.interpolate import PchipInterpolator

from dmg_executor.arms import SIDES, DualArm
from dmg_executor.exceptions import ExecutorError, TrajectoryLimitError

LIMIT_MARGIN = 0.02  # the parametrisation plans at 98 % of each limit (a safety margin, see above)
# toppra's seidel LP solver fails now and then on a feasible stage (about 1 path in 200 of random
# ones); the same problem with s rescaled is conditioned differently and solves: try these scales.
S_SCALES = (1.0, 0.5, 0.25, 0.125)
REPEAT_TOL = 1e-9  # waypoints this close [s at full speed] are one waypoint
CORNER_ANGLE = np.radians(20.0)  # the path stops where consecutive joint steps turn by more than this
COLLINEAR_TOL = 1e-9  # [rad or m] a waypoint this close to the line between its neighbours is on it
GRID_STEP = 0.01  # [s at full speed] largest spacing of toppra's gridpoints along s
GRID_ERROR = 1e-4  # [rad] largest distance of the path from the chord between two gridpoints
POSITION_TOL = 1e-6  # [rad or m] check_trajectory's tolerance on position limits (rounding)
DERIVATIVE_TOL = 1e-3  # check_trajectory's relative tolerance on velocity and acceleration limits

logging.getLogger("toppra").setLevel(logging.ERROR)


class Trajectory:
    """A time-parametrised path q(t) of the full configuration, from rest to rest.

    Attributes:
        path_q: the waypoints it goes through, (K, nq), repeated waypoints removed.
        duration: [s]; 0 for a hold (one waypoint).
        speed: time scaling: 2.0 plays the same path twice as fast (velocities x 2, accelerations x 4).
    """

    def __init__(self, path_q: np.ndarray, parametrized=None, speed: float = 1.0) -> None:
        """Wrap toppra's output.

        Args:
            path_q: (K, nq) waypoints; with K = 1 (and parametrized None) a hold at path_q[0].
            parametrized: toppra's trajectory (callable t, order -> q, qd or qdd), None for a hold.
            speed: time scaling factor (> 0).
        """
        if not speed > 0:
            raise ExecutorError(f"speed must be positive, got {speed}")
        self.path_q = np.array(path_q, dtype=float)
        self._parametrized = parametrized
        self.speed = float(speed)
        self.duration = 0.0 if parametrized is None else float(parametrized.duration) / self.speed

    def __repr__(self) -> str:
        return f"Trajectory(duration={self.duration:.3f} s, waypoints={len(self.path_q)}, speed={self.speed})"

    @property
    def is_hold(self) -> bool:
        """True for a trajectory that stays at one configuration."""
        return self._parametrized is None

    def scaled(self, speed: float) -> Trajectory:
        """The same path played `speed` times as fast as this one (not checked against limits)."""
        return Trajectory(self.path_q, self._parametrized, self.speed * speed)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at time t [s] (clamped to [0, duration]); [rad, rad/s, rad/s^2] (fingers m)."""
        _, Q, Qd, Qdd = self._at(np.array([float(t)]))
        return Q[0], Qd[0], Qdd[0]

    def sample_rate(self, hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Samples every 1/hz s from 0, plus one at the end: (t (M,), Q, Qd, Qdd (M, nq))."""
        if not hz > 0:
            raise ExecutorError(f"the sample rate must be positive, got {hz} Hz")
        t = np.arange(0.0, self.duration, 1.0 / hz)
        if len(t) == 0 or t[-1] < self.duration:
            t = np.append(t, self.duration)
        return self._at(t)

    def _at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, Q, Qd, Qdd) at the times t (clamped to the duration)."""
        t = np.clip(t, 0.0, self.duration)
        if self._parametrized is None:
            Q = np.repeat(self.path_q[:1], len(t), axis=0)
            return t, Q, np.zeros_like(Q), np.zeros_like(Q)
        tau = np.minimum(t * self.speed, self._parametrized.duration)
        Q = np.atleast_2d(self._parametrized(tau))
        Qd = np.atleast_2d(self._parametrized(tau, 1)) * self.speed
        Qdd = np.atleast_2d(self._parametrized(tau, 2)) * self.speed**2
        return t, Q, Qd, Qdd


def path_parameter(path_q: np.ndarray, velocity_limit: np.ndarray) -> np.ndarray:
    """s at each waypoint: cumulative max_i |dq_i| / vmax_i [s], the time apart at full speed."""
    steps = np.abs(np.diff(path_q, axis=0)) / velocity_limit
    return np.concatenate([[0.0], np.cumsum(steps.max(axis=1))])


def time_parametrize(
    path_q: np.ndarray,
    arms: DualArm,
    v_scale: float = 1.0,
    a_scale: float = 1.0,
    tcp_speed: float | None = None,
) -> Trajectory:
    """The fastest rest-to-rest trajectory through the waypoints within the (scaled) limits.

    Args:
        path_q: (K, nq) full configurations [rad, m], K >= 1; repeated waypoints are dropped, and a
            path of one distinct waypoint gives a hold (duration 0).
        arms: the robot, for its position, velocity and acceleration limits.
        v_scale: fraction of the velocity limits to use, in (0, 1].
        a_scale: fraction of the acceleration limits to use, in (0, 1].
        tcp_speed: if given, the largest linear speed of either tcp [m/s] (enforced at the
            gridpoints, e.g. 0.1 m/s for a push as the DMG authors' push server moves).

    Returns:
        The Trajectory.

    Raises:
        TrajectoryLimitError: a waypoint outside the position limits, or toppra found no
            parametrisation.
        ExecutorError: a malformed path or scale.
    """
    path_q = _check_path(path_q, arms, v_scale, a_scale, tcp_speed)
    ss = path_parameter(path_q, arms.velocity_limit)
    keep = np.concatenate([[True], np.diff(ss) > REPEAT_TOL])
    path_q, ss = path_q[keep], ss[keep]
    keep = ~_on_line(path_q, ss)
    path_q, ss = path_q[keep], ss[keep]
    if len(path_q) == 1:
        return Trajectory(path_q)
    vlim = (1.0 - LIMIT_MARGIN) * v_scale * arms.velocity_limit
    alim = (1.0 - LIMIT_MARGIN) * a_scale * arms.acceleration_limit
    pieces = []
    stops = np.r_[0, _corners(path_q, arms), len(path_q) - 1]
    for a, b in zip(stops[:-1], stops[1:], strict=True):
        k = np.arange(a, b + 1)  # from one stop to the next, both included
        for scale in S_SCALES:
            parametrized = _toppra(path_q[k], scale * (ss[k] - ss[k[0]]), arms, vlim, alim, tcp_speed, scale)
            if parametrized is not None:
                pieces.append(parametrized)
                break
        else:
            raise TrajectoryLimitError(f"toppra found no parametrisation of the {len(path_q)}-waypoint path")
    return Trajectory(path_q, pieces[0] if len(pieces) == 1 else Chain(pieces))


def _corners(path_q: np.ndarray, arms: DualArm) -> np.ndarray:
    """Indices of the waypoints where the path turns by more than CORNER_ANGLE (in s, joint steps
    over their velocity limits): the trajectory comes to rest there. Through a corner at speed the
    path's curvature asks for many gridpoints and slows the motion anyway; a stop costs less."""
    d = np.diff(path_q, axis=0) / arms.velocity_limit
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    return np.flatnonzero(np.sum(n[1:] * n[:-1], axis=1) < np.cos(CORNER_ANGLE)) + 1


class Chain:
    """Parametrised pieces one after the other, each from rest to rest: called like one of toppra's
    (t, order) -> q, qd or qdd, with the pieces' durations added up."""

    def __init__(self, pieces: list) -> None:
        self.pieces = pieces
        self.starts = np.concatenate([[0.0], np.cumsum([p.duration for p in pieces])])
        self.duration = float(self.starts[-1])

    def __call__(self, t, order: int = 0) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        which = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.pieces) - 1)
        out = None
        for k in np.unique(which):
            at, piece = which == k, self.pieces[k]
            values = np.atleast_2d(piece(np.minimum(t[at] - self.starts[k], piece.duration), order))
            out = np.empty((len(t), values.shape[1])) if out is None else out
            out[at] = values
        return out


def _on_line(path_q: np.ndarray, ss: np.ndarray) -> np.ndarray:
    """True for each waypoint inside a straight joint-space segment, where q(s) interpolated between
    its two neighbours passes through it (a joint-space transit): it shapes nothing, toppra skips it."""
    on = np.zeros(len(path_q), bool)
    if len(path_q) > 2:
        w = ((ss[1:-1] - ss[:-2]) / (ss[2:] - ss[:-2]))[:, None]
        between = (1.0 - w) * path_q[:-2] + w * path_q[2:]
        on[1:-1] = np.abs(path_q[1:-1] - between).max(axis=1) <= COLLINEAR_TOL
    return on


def _toppra(path_q: np.ndarray, ss: np.ndarray, arms: DualArm, vlim, alim, tcp_speed, scale: float):
    """TOPP-RA on the PCHIP path through path_q at path parameters ss (s scaled by `scale`), or None."""
    path = PchipPath(ss, path_q)
    constraints = [
        _constraint(PiecewiseAccelerationConstraint, alim),
        _velocity_constraint(path, path_q, ss, arms, vlim, tcp_speed),
    ]
    gridpoints = _gridpoints(path, ss, GRID_STEP * scale)
    instance = toppra.algorithm.TOPPRA(
        constraints, path, gridpoints=gridpoints, parametrizer="ParametrizeConstAccel"
    )
    with np.errstate(divide="ignore"):
        parametrized = instance.compute_trajectory(0.0, 0.0)
    if parametrized is None or not np.isfinite(parametrized.duration):
        return None  # (a profile that stops inside the path has an infinite duration)
    return parametrized


def _check_path(
    path_q: np.ndarray, arms: DualArm, v_scale: float, a_scale: float, tcp_speed: float | None
) -> np.ndarray:
    """path_q as a float (K, nq) array inside the position limits, or an error naming what is wrong."""
    path_q = np.asarray(path_q, dtype=float)
    if path_q.ndim != 2 or path_q.shape[1] != arms.nq or len(path_q) == 0:
        raise ExecutorError(f"a path must have shape (K >= 1, {arms.nq}), got {path_q.shape}")
    if not np.all(np.isfinite(path_q)):
        raise ExecutorError("the path contains NaN or inf")
    for name, scale in (("v_scale", v_scale), ("a_scale", a_scale)):
        if not 0.0 < scale <= 1.0:
            raise ExecutorError(f"{name} must be in (0, 1], got {scale}")
    if tcp_speed is not None and not tcp_speed > 0:
        raise ExecutorError(f"tcp_speed must be positive [m/s], got {tcp_speed}")
    outside = (path_q < arms.lower - POSITION_TOL) | (path_q > arms.upper + POSITION_TOL)
    if outside.any():
        k, i = map(int, np.argwhere(outside)[0])
        joint = arms.model.names[_joint_of_q(arms, i)]
        raise TrajectoryLimitError(
            f"waypoint {k}: {joint} at {path_q[k, i]:.4f} is outside its limits "
            f"[{arms.lower[i]:.4f}, {arms.upper[i]:.4f}] (rad or m)",
            joint=joint, kind="position", value=float(path_q[k, i]),
        )  # fmt: skip
    return path_q


def _joint_of_q(arms: DualArm, i: int) -> int:
    """Joint id of the one-dof joint at q index i."""
    return 1 + int(np.flatnonzero(np.array(arms.model.idx_qs[1:]) == i)[0])  # joint 0 is the universe


def _gridpoints(path: PchipPath, ss: np.ndarray, grid_step: float) -> np.ndarray:
    """toppra gridpoints along s: the waypoints, and every segment between two split into pieces of
    at most grid_step, short enough that the path leaves its chord by less than GRID_ERROR
    (0.5 |q''| ds^2 <= GRID_ERROR, as toppra's own propose_gridpoints)."""
    ds = np.diff(ss)
    # |q''| is largest at one end of its piece (q'' is linear on each)
    curvature = np.maximum(np.abs(path(ss[:-1], 2)).max(axis=1), np.abs(path.left(ss[1:], 2)).max(axis=1))
    step = np.minimum(grid_step, np.sqrt(2.0 * GRID_ERROR / np.maximum(curvature, 1e-12)))
    fewest = 1 if len(ds) > 1 else 4  # (toppra fails on a path of one stage)
    pieces = np.maximum(fewest, np.ceil(ds / step)).astype(int)
    grid = [ss[k] + ds[k] * np.arange(n) / n for k, n in enumerate(pieces)]
    return np.concatenate([*grid, ss[-1:]])


_CONSTRAINTS: dict = {}


def _constraint(kind, limits: np.ndarray):
    """toppra's constant joint constraint of this kind and these limits, made once (toppra checks
    and formats the limits on every construction, which costs more than a short phase's solve)."""
    key = (kind, limits.tobytes())
    if key not in _CONSTRAINTS:
        _CONSTRAINTS[key] = kind(limits)
    return _CONSTRAINTS[key]


def _velocity_constraint(
    spline, path_q: np.ndarray, ss: np.ndarray, arms: DualArm, vlim: np.ndarray, tcp_speed
):
    """Joint velocity limits, tightened along s where a tcp would move faster than tcp_speed."""
    if tcp_speed is None:
        return _constraint(toppra.constraint.JointVelocityConstraint, vlim)
    positions = np.hstack([[arms.tcp_pose(q, side)[:3, 3] for q in path_q] for side in SIDES])
    tcp_path = PchipInterpolator(ss, positions, axis=0)

    def vlim_at(s: float) -> np.ndarray:
        dp_ds = tcp_path(s, 1).reshape(len(SIDES), 3)
        sd_max = tcp_speed / max(float(np.linalg.norm(dp_ds, axis=1).max()), 1e-12)
        bound = np.minimum(vlim, np.abs(spline(s, 1)) * sd_max + 1e-9)
        return np.column_stack([-bound, bound])

    return toppra.constraint.JointVelocityConstraintVarying(vlim_at)


class PchipPath(toppra.interpolator.AbstractGeometricPath):
    """q(s) through the waypoints by piecewise cubic Hermite interpolation (scipy's PCHIP).

    Shape-preserving: between two waypoints each joint stays between their values, so a path whose
    waypoints are inside the position limits stays inside them, and a joint that holds still between
    two waypoints (a closed finger) holds still. (A C2 cubic spline overshoots and rings instead.)
    q is C1; q'' may jump at a waypoint, so `left(s, order)` gives the limit from the left there.
    """

    def __init__(self, ss: np.ndarray, waypoints: np.ndarray) -> None:
        self._ss = np.asarray(ss, dtype=float)
        self._pchip = PchipInterpolator(self._ss, waypoints, axis=0)
        self._derivatives = [self._pchip, self._pchip.derivative(1), self._pchip.derivative(2)]
        self._dof = waypoints.shape[1]

    def __call__(self, path_positions, order: int = 0) -> np.ndarray:
        """q (order 0), dq/ds (1) or d2q/ds2 (2) at s."""
        return self._derivatives[order](np.clip(path_positions, self._ss[0], self._ss[-1]))

    def left(self, path_positions: np.ndarray, order: int) -> np.ndarray:
        """Like __call__, but at a waypoint the value of the piece that ends there (left limit)."""
        ppoly = self._derivatives[order]
        s = np.clip(np.asarray(path_positions, dtype=float), self._ss[0], self._ss[-1])
        piece = np.clip(np.searchsorted(ppoly.x, s, side="left") - 1, 0, len(ppoly.x) - 2)
        h = (s - ppoly.x[piece])[:, None]
        coefficients = ppoly.c[:, piece, :]  # (degree + 1, len(s), dof), highest power first
        value = np.zeros((len(s), self._dof))
        for c in coefficients:
            value = value * h + c
        return value

    @property
    def dof(self) -> int:
        return self._dof

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([self._ss[0], self._ss[-1]])

    @property
    def waypoints(self):
        return self._ss, self._pchip(self._ss)


class PiecewiseAccelerationConstraint(toppra.constraint.JointAccelerationConstraint):
    """toppra's joint acceleration constraint (interpolation scheme) on a path whose q'' jumps at
    waypoints: in each interval, the constraint at its end uses the interval's own piece (the left
    limit), not the next one's. With the waypoints among the gridpoints, every interval then lies on
    one polynomial piece."""

    def compute_constraint_params(self, path: PchipPath, gridpoints: np.ndarray, *args, **kwargs):
        a, b, c, F, g, ubound, xbound = super().compute_constraint_params(path, gridpoints, *args, **kwargs)
        d = path.dof
        ends = gridpoints[1:]
        b_end = path.left(ends, 2)
        a[:-1, d:] = path.left(ends, 1) + 2.0 * np.diff(gridpoints)[:, None] * b_end
        b[:-1, d:] = b_end
        return a, b, c, F, g, ubound, xbound


@dataclass(frozen=True)
class Violation:
    """A limit a trajectory breaks, or a collision in it.

    Attributes:
        kind: "position", "velocity", "acceleration" or "collision".
        name: the joint, or for a collision the pair "a|b".
        time: when the worst sample (the first, for a collision) is [s].
        value: the worst value [rad, rad/s, rad/s^2; m... for fingers] (0 for a collision).
        limit: the limit it breaks, same unit (0 for a collision).
        samples: how many samples break it.
    """

    kind: str
    name: str
    time: float
    value: float
    limit: float
    samples: int

    def __str__(self) -> str:
        if self.kind == "collision":
            return f"collision {self.name} from t = {self.time:.3f} s ({self.samples} samples)"
        return (
            f"{self.kind} of {self.name} {self.value:.4f} beyond its limit {self.limit:.4f} at t = "
            f"{self.time:.3f} s ({self.samples} samples; rad, rad/s, rad/s^2 or m for fingers)"
        )


def check_trajectory(
    traj: Trajectory,
    arms: DualArm,
    checker=None,
    rate: float = 1000.0,
    allowed: frozenset[str] = frozenset(),
    object_pose=None,
) -> list[Violation]:
    """Every limit the trajectory breaks when sampled at `rate`, and every collision.

    Independent of how the trajectory was made: it samples q at `rate` [Hz] on its own uniform grid
    from 0 to the duration, and takes velocities and accelerations both as the trajectory gives them
    and as finite differences of the sampled positions (the larger of the two counts, so
    derivatives that do not match the positions are caught too). Tolerances: POSITION_TOL [rad or m]
    on positions, DERIVATIVE_TOL (relative) on velocities and accelerations, for rounding and the
    finite-difference error.

    Args:
        traj: the trajectory.
        arms: the robot whose limits apply.
        checker: a SceneChecker (anything with colliding_pairs(q, allowed)), or None for no
            collision check.
        rate: sample rate [Hz].
        allowed: geometry names the checker lets touch the held object (a pusher's finger pads).
        object_pose: q -> the held object's pose in the holding tcp at q (checker.set_object_pose's
            argument), for a phase in which the object moves in the grasp (a push); None: it stays.

    Returns:
        One Violation per (kind, joint) and per colliding pair; empty when the trajectory is fine.
    """
    if not rate > 0:
        raise ExecutorError(f"the check rate must be positive, got {rate} Hz")
    n = max(2, int(np.ceil(traj.duration * rate)) + 1)
    t, Q, Qd, Qdd = traj._at(np.linspace(0.0, traj.duration, n))
    if traj.duration > 0:
        Qd = np.maximum(np.abs(Qd), np.abs(np.gradient(Q, t, axis=0)))
        Qdd = np.maximum(np.abs(Qdd), np.abs(np.gradient(np.gradient(Q, t, axis=0), t, axis=0)))
    violations = _limit_violations(arms, "position", t, Q, arms.upper, POSITION_TOL)
    violations += _limit_violations(arms, "position", t, -Q, -arms.lower, POSITION_TOL, sign=-1.0)
    for kind, values, limit in (
        ("velocity", Qd, arms.velocity_limit),
        ("acceleration", Qdd, arms.acceleration_limit),
    ):
        violations += _limit_violations(arms, kind, t, np.abs(values), limit, DERIVATIVE_TOL * limit)
    if checker is not None:
        violations += _collisions(checker, t, Q, allowed, object_pose)
    return violations


def _limit_violations(
    arms: DualArm, kind: str, t: np.ndarray, values: np.ndarray, limit: np.ndarray, tol, sign: float = 1.0
) -> list[Violation]:
    """One Violation per joint whose values exceed limit + tol somewhere (the worst sample).

    sign = -1 reports values and limit negated (lower position limits are checked as -q <= -lower).
    """
    excess = values - limit
    beyond = excess > tol
    violations = []
    for i in np.flatnonzero(beyond.any(axis=0)):
        k = int(np.argmax(excess[:, i]))
        name = arms.model.names[_joint_of_q(arms, int(i))]
        count = int(beyond[:, i].sum())
        violations.append(
            Violation(kind, name, float(t[k]), sign * float(values[k, i]), sign * float(limit[i]), count)
        )
    return violations


def _collisions(
    checker, t: np.ndarray, Q: np.ndarray, allowed: frozenset[str], object_pose=None
) -> list[Violation]:
    """One Violation per colliding pair: its first time and how many samples collide."""
    first: dict[tuple[str, str], float] = {}
    count: dict[tuple[str, str], int] = {}
    for time, q in zip(t, Q, strict=True):
        if object_pose is not None:
            checker.set_object_pose(object_pose(q))
        for pair in checker.colliding_pairs(q, allowed):
            first.setdefault(pair, float(time))
            count[pair] = count.get(pair, 0) + 1
    return [Violation("collision", f"{a}|{b}", first[(a, b)], 0.0, 0.0, count[(a, b)]) for a, b in first]

"""Dual-arm inverse kinematics, pink's differential IK: tcp pose targets for one or both arms to a full q.

Each call iterates pink's differential IK (one QP per step, solver daqp) from a seed: a `FrameTask` on
the tcp frame of every side with a target, a `PostureTask` towards the seed with every joint kept
limit_margin inside its range (it acts in the arms' null space: it keeps them away from their
limits and otherwise where they were, for continuity along a path), configuration limits and
velocity limits (the latter bound each step to velocity_limit x dt). The QP runs on a reduced model
that holds only the arm joints of the sides with a target (pin.buildReducedModel locks the other
arm and the fingers), so the fingers and an arm without a target never move. When a seed stalls or
runs out of iterations, it restarts from the seed perturbed at random; the first seed is always q0.

Two backends build and solve that same QP. backend="pink" calls pink.solve_ik with the tasks and
limits above. backend="qp" (the default) builds pink's objective itself, term for term (FrameTask:
H = (WJ)^T WJ, c = (We)^T WJ with J = -Jlog6(T_tb) J_b and e = log6(T_bt); PostureTask: cost^2 (q - q*);
Tikhonov damping), and gives daqp both limits as the one box they are (every YuMi arm joint is
revolute: lb = max(gain (q_min - q), -v_max dt), ub = min(gain (q_max - q), v_max dt)): the same
step, without pink's per-step Python (Configuration, task objects, qpsolvers' Problem). Tests check
that both give the same step and the same solutions; bench/bench_ik.py --backend compares their speed.
"""

from __future__ import annotations

import math
from ctypes import c_int
from dataclasses import dataclass

import daqp
import numpy as np
import pink
import pinocchio as pin
from pink.limits import ConfigurationLimit, VelocityLimit
from pink.tasks import FrameTask, PostureTask

from dmg_executor.arms import SIDES, DualArm
from dmg_executor.exceptions import ExecutorError, NoIKSolution, PathDiscontinuityError

CONVERGED = 0.1  # a seed stops once both residuals are under this fraction of the tolerances
STALL_RATIO = 0.995  # a seed stalls when its error has not shrunk below this ratio in STALL_ITERATIONS
STALL_ITERATIONS = 10
DAMPING = 1e-8  # Tikhonov damping of the QP [cost]^2 / [rad]
BACKENDS = ("qp", "pink")
_EYE3 = np.eye(3)


@dataclass
class _Problem:
    """The reduced model of one set of sides and the pink tasks and limits that act on it."""

    model: pin.Model
    data: pin.Data
    q_idx: np.ndarray  # for each reduced q entry, its index in the full q
    tasks: dict[str, FrameTask]
    posture: PostureTask
    limits: list
    frame_ids: dict[str, int]  # side -> tcp frame id in the reduced model
    lower: np.ndarray  # the reduced model's joint limits [rad] ...
    upper: np.ndarray
    velocity: np.ndarray  # ... and velocity limits [rad/s]
    config_limit_gain: float  # ConfigurationLimit's share of the distance to a limit allowed in one step
    W: np.ndarray  # FrameTask weights: position_cost x3, orientation_cost x3
    H_posture: np.ndarray  # the PostureTask's and the damping's share of H: (posture_cost^2 + DAMPING) I
    A_none: np.ndarray  # daqp's general constraints: none (0 x nv), every bound is a simple bound
    sense: np.ndarray  # daqp's constraint kinds: 0 (inequality) for each bound


class DualArmIK:
    """Solves tcp pose targets of the YuMi's arms, both together or one alone.

    Attributes:
        arms: the robot.
        position_cost: FrameTask weight of the tcp position [cost] / [m].
        orientation_cost: FrameTask weight of the tcp orientation [cost] / [rad].
        posture_cost: PostureTask weight [cost] / [rad]. Its target is the seed with every joint
            moved limit_margin inside its limits: it keeps the arms away from their limits, and
            otherwise where they were (so a path's null-space motion stays small).
        dt: pink's integration step [s]; a step moves each joint at most velocity_limit x dt.
        max_iterations: QP steps per seed.
        restarts: perturbed seeds tried after q0.
        restart_sigma: standard deviation of the perturbation of a restart [rad].
        max_joint_step: largest change of one joint between consecutive path waypoints [rad].
        limit_margin: how far inside its limits the posture target keeps each joint [rad].
        backend: "qp" (pink's QP built here and solved by daqp) or "pink" (pink.solve_ik); the same
            step either way (module docstring).
    """

    def __init__(
        self,
        arms: DualArm,
        position_cost: float = 1.0,
        orientation_cost: float = 0.5,
        posture_cost: float = 1e-3,
        dt: float = 0.05,
        max_iterations: int = 100,
        restarts: int = 8,
        restart_sigma: float = 0.5,
        max_joint_step: float = 0.3,
        limit_margin: float = 0.2,
        seed: int = 0,
        backend: str = "qp",
    ) -> None:
        if backend not in BACKENDS:
            raise ExecutorError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        for name, value in (("dt", dt), ("max_joint_step", max_joint_step), ("position_cost", position_cost)):
            if not value > 0:
                raise ExecutorError(f"{name} must be positive, got {value}")
        self.arms = arms
        self.position_cost, self.orientation_cost, self.posture_cost = (
            position_cost,
            orientation_cost,
            posture_cost,
        )
        self.dt, self.max_iterations, self.restarts = dt, int(max_iterations), int(restarts)
        self.restart_sigma, self.max_joint_step, self.limit_margin = (
            restart_sigma,
            max_joint_step,
            limit_margin,
        )
        self.rng = np.random.default_rng(seed)
        self._problems = {
            sides: self._build_problem(sides) for sides in (("right",), ("left",), ("right", "left"))
        }

    def __repr__(self) -> str:
        return (
            f"DualArmIK(dt={self.dt}, max_iterations={self.max_iterations}, restarts={self.restarts}, "
            f"backend={self.backend!r})"
        )

    def _build_problem(self, sides: tuple[str, ...]) -> _Problem:
        """Reduced model with the arm joints of `sides` only, its tasks and limits."""
        full = self.arms.model
        keep = {name for side in sides for name in self.arms.arm(side).joints}
        lock = [j for j in range(1, full.njoints) if full.names[j] not in keep]
        model = pin.buildReducedModel(full, lock, pin.neutral(full))
        q_idx = np.array([full.idx_qs[full.getJointId(model.names[j])] for j in range(1, model.njoints)])
        tasks = {
            side: FrameTask(self.arms.arm(side).tcp_frame, self.position_cost, self.orientation_cost)
            for side in sides
        }
        posture = PostureTask(cost=self.posture_cost)
        configuration_limit = ConfigurationLimit(model)
        limits = [configuration_limit, VelocityLimit(model)]
        if not all(model.joints[j].nq == model.joints[j].nv == 1 for j in range(1, model.njoints)):
            raise ExecutorError("the qp backend needs one-dof joints (q difference = subtraction)")
        frame_ids = {side: model.getFrameId(task.frame) for side, task in tasks.items()}
        return _Problem(
            model, model.createData(), q_idx, tasks, posture, limits, frame_ids,
            model.lowerPositionLimit.copy(), model.upperPositionLimit.copy(), model.velocityLimit.copy(),
            configuration_limit.config_limit_gain,
            np.r_[np.full(3, self.position_cost), np.full(3, self.orientation_cost)],
            (self.posture_cost**2 + DAMPING) * np.eye(model.nv),
            np.zeros((0, model.nv)),
            np.zeros(model.nv, dtype=c_int),
        )  # fmt: skip

    def solve(
        self,
        q0: np.ndarray,
        targets: dict[str, np.ndarray],
        pos_tol: float = 1e-3,
        rot_tol: float = np.radians(1.0),
    ) -> np.ndarray:
        """A configuration that puts each tcp at its target.

        Args:
            q0: the seed, full q (nq,) [rad, m]; joints outside their limits are clipped to them.
            targets: side -> world_T_tcp (4x4) target. A side left out keeps its joints (and so its tcp).
            pos_tol: largest tcp position error accepted [m].
            rot_tol: largest tcp orientation error accepted [rad].

        Returns:
            The full q (nq,): q0 with the arm joints of the targeted sides changed.

        Raises:
            NoIKSolution: no seed converged; it carries the residuals of the best one.
            ExecutorError: a malformed q0 or target.
        """
        q0, targets = self._check(q0, targets)
        if not targets:
            return q0
        best_error = None
        for attempt in range(1 + self.restarts):
            seed = q0 if attempt == 0 else self._perturbed(q0, targets)
            q, error = self._descend(seed, targets, pos_tol, rot_tol)
            if self._within(error, pos_tol, rot_tol):
                return q
            if best_error is None or _score(error, pos_tol, rot_tol) < _score(best_error, pos_tol, rot_tol):
                best_error = error
        side = max(best_error, key=lambda s: _score({s: best_error[s]}, pos_tol, rot_tol))
        raise NoIKSolution(side, *best_error[side])

    def solve_path(
        self,
        q0: np.ndarray,
        targets: list[dict[str, np.ndarray]],
        pos_tol: float = 1e-3,
        rot_tol: float = np.radians(1.0),
    ) -> np.ndarray:
        """Configurations for a sequence of tcp targets, each solved from the previous one.

        Args:
            q0: the configuration before the first waypoint, full q (nq,).
            targets: per waypoint, side -> world_T_tcp (4x4); a side left out keeps its joints.
            pos_tol: largest tcp position error accepted at each waypoint [m].
            rot_tol: largest tcp orientation error accepted at each waypoint [rad].

        Returns:
            (K, nq) array, one full q per waypoint.

        Raises:
            NoIKSolution: a waypoint not reached (its `waypoint` says which).
            PathDiscontinuityError: a joint moves more than max_joint_step between consecutive
                configurations (q0 to waypoint 0 included).
        """
        if len(targets) == 0:
            raise ExecutorError("solve_path needs at least one waypoint")
        path, q = [], self.arms.check_q(q0)
        for k, waypoint in enumerate(targets):
            try:
                q_next = self.solve(q, waypoint, pos_tol, rot_tol)
            except NoIKSolution as error:
                raise NoIKSolution(error.side, error.position_error, error.orientation_error, k) from None
            self._check_step(q, q_next, k)
            path.append(q_next)
            q = q_next
        return np.array(path)

    def errors(self, q: np.ndarray, targets: dict[str, np.ndarray]) -> dict[str, tuple[float, float]]:
        """side -> (position error [m], orientation error [rad]) of each tcp from its target at q."""
        errors = {}
        for side, world_T_target in targets.items():
            world_T_tcp = self.arms.tcp_pose(q, side)
            errors[side] = _pose_error(world_T_tcp, np.asarray(world_T_target, dtype=float))
        return errors

    def _descend(
        self, seed: np.ndarray, targets: dict[str, np.ndarray], pos_tol: float, rot_tol: float
    ) -> tuple[np.ndarray, dict[str, tuple[float, float]]]:
        """Iterate the differential IK from one seed; the final q and its errors per side."""
        if self.backend == "pink":
            return self._descend_pink(seed, targets, pos_tol, rot_tol)
        problem = self._problems[tuple(s for s in SIDES if s in targets)]
        goals = {side: pin.SE3(targets[side]) for side in problem.tasks}
        q = seed[problem.q_idx].copy()
        q_posture = self._posture(seed)[problem.q_idx]
        history: list[float] = []
        for _ in range(self.max_iterations):
            H, c, error = self._objective(problem, q, goals, q_posture)
            if self._stops(history, error, pos_tol, rot_tol):
                break
            q = q + self._step(problem, q, H, c)
        else:
            error = self._objective(problem, q, goals, q_posture)[2]
        out = seed.copy()
        out[problem.q_idx] = q
        return out, error

    def _stops(self, history: list[float], error: dict, pos_tol: float, rot_tol: float) -> bool:
        """Whether a seed stops at this error (appended to its history of scores): converged within
        CONVERGED of the tolerances, or stalled (not below STALL_RATIO of its score STALL_ITERATIONS ago)."""
        history.append(_score(error, pos_tol, rot_tol))
        if self._within(error, CONVERGED * pos_tol, CONVERGED * rot_tol):
            return True
        return len(history) > STALL_ITERATIONS and history[-1] > STALL_RATIO * history[-1 - STALL_ITERATIONS]

    def _objective(
        self, problem: _Problem, q: np.ndarray, goals: dict[str, pin.SE3], q_posture: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, dict[str, tuple[float, float]]]:
        """pink's QP objective (H, c) at the reduced q, and the errors per side, from one kinematics pass."""
        model, data = problem.model, problem.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        H = problem.H_posture.copy()
        c = self.posture_cost**2 * (q - q_posture)
        W = problem.W
        error = {}
        for side, fid in problem.frame_ids.items():
            b_T_t = data.oMf[fid].actInv(goals[side])
            e = pin.log6(b_T_t).vector
            WJ = W[:, None] * (pin.Jlog6(b_T_t.inverse()) @ pin.getFrameJacobian(model, data, fid, pin.LOCAL))
            H += WJ.T @ WJ  # J = -Jlog6 J_b: the signs of WJ cancel in H ...
            c -= (W * e) @ WJ  # ... not in c = (We)^T (W J)
            p, r = b_T_t.translation, e[3:]
            error[side] = (math.sqrt(p @ p), math.sqrt(r @ r))
        return H, c, error

    def _step(self, problem: _Problem, q: np.ndarray, H: np.ndarray, c: np.ndarray) -> np.ndarray:
        """The QP's minimiser dq within the box of the configuration and velocity limits."""
        reach = problem.velocity * self.dt
        upper = np.minimum(problem.config_limit_gain * (problem.upper - q), reach)
        lower = np.maximum(problem.config_limit_gain * (problem.lower - q), -reach)
        dq, _, exitflag, _ = daqp.solve(H, c, problem.A_none, upper, lower, problem.sense)
        if exitflag <= 0:
            raise ExecutorError(f"the IK's QP has no solution (daqp exit flag {exitflag})")
        return dq

    def _descend_pink(
        self, seed: np.ndarray, targets: dict[str, np.ndarray], pos_tol: float, rot_tol: float
    ) -> tuple[np.ndarray, dict[str, tuple[float, float]]]:
        """Iterate pink.solve_ik from one seed; the final q and its errors per side."""
        problem = self._problems[tuple(s for s in SIDES if s in targets)]
        for side, task in problem.tasks.items():
            task.set_target(pin.SE3(targets[side]))
        configuration = pink.Configuration(problem.model, problem.data, seed[problem.q_idx])
        problem.posture.set_target(self._posture(seed)[problem.q_idx])
        history: list[float] = []
        for _ in range(self.max_iterations):
            error = self._reduced_errors(problem, configuration, targets)
            if self._stops(history, error, pos_tol, rot_tol):
                break
            velocity = pink.solve_ik(
                configuration, [*problem.tasks.values(), problem.posture], self.dt, solver="daqp",
                limits=problem.limits, damping=DAMPING,
            )  # fmt: skip
            configuration.integrate_inplace(velocity, self.dt)
        else:
            error = self._reduced_errors(problem, configuration, targets)
        q = seed.copy()
        q[problem.q_idx] = configuration.q
        return q, error

    def _reduced_errors(self, problem: _Problem, configuration: pink.Configuration, targets) -> dict:
        """Errors per side read from the reduced model's frame placements (already up to date)."""
        return {
            side: _pose_error(
                configuration.get_transform_frame_to_world(task.frame).homogeneous, targets[side]
            )
            for side, task in problem.tasks.items()
        }

    def _posture(self, seed: np.ndarray) -> np.ndarray:
        """The seed with every joint moved at least limit_margin inside its limits (full q)."""
        margin = np.minimum(self.limit_margin, 0.25 * (self.arms.upper - self.arms.lower))
        return np.clip(seed, self.arms.lower + margin, self.arms.upper - margin)

    def _perturbed(self, q0: np.ndarray, targets: dict[str, np.ndarray]) -> np.ndarray:
        """q0 with the arm joints of the targeted sides moved at random, within limits."""
        q = q0.copy()
        for side in targets:
            idx = self.arms.arm(side).q_idx
            q[idx] += self.rng.normal(0.0, self.restart_sigma, len(idx))
        return np.clip(q, self.arms.lower, self.arms.upper)

    def _check(
        self, q0: np.ndarray, targets: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """q0 clipped into the limits and the targets as float 4x4 rigid transforms."""
        q0 = np.clip(self.arms.check_q(q0), self.arms.lower, self.arms.upper)
        checked = {}
        for side, world_T_target in targets.items():
            self.arms.arm(side)
            T = np.asarray(world_T_target, dtype=float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ExecutorError(f"the {side} target must be a finite 4x4 pose, got shape {T.shape}")
            R = T[:3, :3]
            if not np.abs(R.T @ R - _EYE3).max() <= 1e-6 or np.linalg.det(R) < 0:
                raise ExecutorError(f"the {side} target's rotation is not a rotation matrix:\n{R}")
            checked[side] = T
        return q0, checked

    def _check_step(self, q_prev: np.ndarray, q_next: np.ndarray, waypoint: int) -> None:
        """PathDiscontinuityError when one arm joint moves more than max_joint_step."""
        idx = self.arms.arm_q_idx
        steps = np.abs(q_next[idx] - q_prev[idx])
        worst = int(np.argmax(steps))
        if steps[worst] > self.max_joint_step:
            joint = _joint_name(self.arms, int(idx[worst]))
            raise PathDiscontinuityError(waypoint, joint, float(steps[worst]), self.max_joint_step)

    @staticmethod
    def _within(error: dict[str, tuple[float, float]], pos_tol: float, rot_tol: float) -> bool:
        """True when every side is within both tolerances."""
        return all(p <= pos_tol and r <= rot_tol for p, r in error.values())


def _joint_name(arms: DualArm, q_index: int) -> str:
    """Name of the one-dof joint at index q_index of q."""
    for side in SIDES:
        arm = arms.arm(side)
        hits = np.flatnonzero(arm.q_idx == q_index)
        if hits.size:
            return arm.joints[int(hits[0])]
    return f"q[{q_index}]"


def _pose_error(world_T_tcp: np.ndarray, world_T_target: np.ndarray) -> tuple[float, float]:
    """(distance [m], rotation angle [rad]) between two poses."""
    position = float(np.linalg.norm(world_T_tcp[:3, 3] - world_T_target[:3, 3]))
    R = world_T_target[:3, :3].T @ world_T_tcp[:3, :3]
    sin = 0.5 * np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    angle = float(np.arctan2(sin, 0.5 * (np.trace(R) - 1.0)))  # accurate near 0, unlike arccos
    return position, angle


def _score(error: dict[str, tuple[float, float]], pos_tol: float, rot_tol: float) -> float:
    """The worst residual in units of its tolerance."""
    return max(max(p / pos_tol, r / rot_tol) for p, r in error.values())

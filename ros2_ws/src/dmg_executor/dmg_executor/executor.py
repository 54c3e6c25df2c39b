"""The executor: a plan M becomes collision-checked dual-arm trajectories, phase by phase, then runs them.

`Executor.plan` turns every motion into a push (push.py), solves each phase's tcp waypoints with the
dual-arm IK (ik.py) warm-started along the path, checks every configuration for collisions (coal,
collision.py: the held object as its cloud, attached to the holding tcp; the pusher's finger pads may
touch it only while in contact), and time-parametrises each phase within the joint limits
(trajectory.py). Everything is planned before anything moves: a failed IK or a collision raises
PushPlanningError naming the motion and phase. `Executor.run` then sends the phases to a robot (the
simulator, or a real YuMi behind ros2_control through executor_node) and reports each phase.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
import pinocchio as pin

from dmg_executor.arms import DualArm
from dmg_executor.collision import OBJECT, HandScreen, SceneChecker
from dmg_executor.exceptions import CollisionError, ExecutorError, PushPlanningError
from dmg_executor.ik import DualArmIK
from dmg_executor.push import (
    MotionType,
    O_T_tcp,
    Phase,
    Push,
    PushSettings,
    phase_targets,
    pusher_orientations,
    pushes_of,
)
from dmg_executor.trajectory import Trajectory, time_parametrize
from dmg_planner.cloud import ObjectCloud
from dmg_planner.grasp import Grasp
from dmg_planner.motions import Motion

DOWN = np.array([0.0, 0.0, -1.0])  # the pusher comes from above first (world)
SPEED = {Phase.APPROACH: 0.5, Phase.CONTACT: 0.1, Phase.PUSH: 0.1, Phase.RELEASE: 0.2, Phase.RETREAT: 0.5}
PHASE_ORDER = [ph.value for ph in Phase]
TRANSIT_STEP = 0.005  # transit waypoints at most this far apart [m] ...
TRANSIT_TURN = np.radians(2.5)  # ... and turned [rad]
TRANSIT_JOINT_STEP = 0.02  # joint-space transit samples at most this far apart [rad]
NEAR_CHECK_STEP = 0.005  # [rad] configurations checked this densely in contact, push and release


@dataclass
class PhasePlan:
    """One phase of one push: its joint path, its trajectory and the links that may touch the object."""

    motion_index: int
    phase: Phase
    path: np.ndarray  # (K, nq) configurations
    trajectory: Trajectory
    allowed: frozenset[str]
    grasp: Grasp  # the planned grasp at the end of the phase [object frame]
    object_pose: Callable[[np.ndarray], np.ndarray] | None = None  # q -> H_T_O while the pusher carries it


@dataclass
class ExecutionPlan:
    """Every phase of every push, in order, from q_start."""

    pushes: list[Push]
    phases: list[PhasePlan]
    q_start: np.ndarray
    world_T_O: np.ndarray  # the object frame in the world at the start


class Robot(Protocol):
    """What the executor needs from a robot (the simulator, or ros2_control through a node)."""

    def joint_positions(self) -> np.ndarray: ...

    def run(self, trajectory: Trajectory, should_stop: Callable[[], bool]) -> bool: ...

    def set_opening(self, side: str, opening: float) -> float: ...

    def hold(self) -> None: ...


class Executor:
    """Plans and runs the pushes of a plan with `holder` holding the object and `pusher` pushing it."""

    def __init__(
        self,
        arms: DualArm,
        ik: DualArmIK | None = None,
        checker: SceneChecker | None = None,
        settings: PushSettings | None = None,
        holder: str = "right",
        pusher: str = "left",
    ) -> None:
        if {holder, pusher} != {"right", "left"}:
            raise ExecutorError(
                f"holder and pusher must be 'right' and 'left' (one each), got {holder!r}, {pusher!r}"
            )
        self.arms, self.holder, self.pusher = arms, holder, pusher
        self.ik = ik or DualArmIK(arms)
        self.checker = checker or SceneChecker(arms, holder=holder)
        self.settings = settings or PushSettings()
        self.pusher_pads = frozenset(self.checker.finger_pads(pusher))

        def carried_by(side: str) -> set[str]:  # the geometry objects on one arm's joints and fingers
            arm = arms.arm(side)
            joints = {arms.model.getJointId(n) for n in (*arm.joints, *arm.finger_joints)}
            return {g.name for g in arms.collision_model.geometryObjects if g.parentJoint in joints}

        self.pusher_geometries, self.holder_geometries = carried_by(pusher), carried_by(holder)

    @classmethod
    def from_config(cls, **kwargs) -> Executor:
        """An executor on the YuMi model of yumi_description."""
        return cls(DualArm.from_config(), **kwargs)

    def __repr__(self) -> str:
        return f"Executor(holder={self.holder}, pusher={self.pusher})"

    def plan(self, q0: np.ndarray, motions: list[Motion], Gi: Grasp, cloud: ObjectCloud) -> ExecutionPlan:
        """Plan every push of M from configuration q0, where the holder holds the object at Gi.

        Args:
            q0: the robot's configuration now (full q).
            motions: the plan M [object frame].
            Gi: the grasp the holder has now [object frame].
            cloud: the object cloud the plan was made on [object frame].

        Raises:
            PushPlanningError: a push whose IK fails or collides, with its motion and phase.
        """
        if not motions:
            raise ExecutorError("the plan has no motions")
        q = self.arms.with_finger(self.arms.check_q(q0), self.pusher, 0.0)
        world_T_O = self.arms.tcp_pose(q, self.holder) @ np.linalg.inv(O_T_tcp(Gi))
        pushes = pushes_of(motions, Gi, cloud, self.settings)  # PushPlanningError for a contact out of reach
        widest = self.arms.widest_opening(self.holder)
        for p in pushes:  # the planner's limit is the 2018 DMG's 70 mm; the holder's fingers open less
            for G in (p.before, p.after):
                if G.width > widest + 1e-4:
                    raise PushPlanningError(
                        p.index, "select contact",
                        f"a grasp of the plan is {1000 * G.width:.1f} mm wide; the {self.holder} gripper opens "
                        f"{1000 * widest:.1f} mm at most",
                    )  # fmt: skip
        phases: list[PhasePlan] = []
        world_T_O0 = world_T_O
        self.checker.set_object(cloud.points, self.holder)  # in O; placed at each grasp below
        self.checker.allow_overlap(self.held_overlap(q, Gi))
        screen = HandScreen(self.checker, self.pusher, q)  # (the pusher's hand: the same all plan long)
        for p in pushes:
            self.checker.set_object_pose(np.linalg.inv(O_T_tcp(p.before)))
            pairs = self.checker.colliding_pairs(q)
            if pairs:
                raise PushPlanningError(
                    p.index, "approach", f"at the start of the motion {pairs[0][0]} and {pairs[0][1]} collide"
                )
            screen.start_at(q)
            planned = self._plan_push(q, world_T_O, p, screen)
            phases += planned
            q = planned[-1].path[-1]
            world_T_O = self.arms.tcp_pose(q, self.holder) @ np.linalg.inv(O_T_tcp(p.after))
        return ExecutionPlan(pushes, phases, np.array(q0, float), world_T_O0)

    def _plan_push(
        self, q: np.ndarray, world_T_O: np.ndarray, p: Push, screen: HandScreen
    ) -> list[PhasePlan]:
        """The phases of one push, trying its contacts, then (rotations) the holder turning or the pusher
        turning the object, then the pusher orientations, in turn: first with a joint-space transit to
        each approach, then, if none worked, with a Cartesian one (slower to solve, seldom needed).

        Cheap checks go first: the pusher's hand alone at every tcp target (screen, placed at q), and, for the
        holder turning, whether its turn has an IK path at all (it does not depend on the pusher)."""
        tried: list[PushPlanningError] = []
        modes = [True] if p.type == MotionType.TRANSLATION else [True, False]
        world_T_H = self.arms.tcp_pose(q, self.holder)
        turn_path = None
        if p.type == MotionType.ROTATION:
            turn = phase_targets(p, world_T_O, np.eye(3), 1, self.pusher, self.holder, self.settings)
            try:
                turn_path = self.ik.solve_path(q, turn[Phase.PUSH])
                for k, q_turn in enumerate(turn_path):  # what collides wherever the pusher is
                    # the object stays where it is in the world (the pusher holds it), the holder turns
                    H_T_O = np.linalg.solve(self.arms.tcp_pose(q_turn, self.holder), world_T_O)
                    self.checker.set_object_pose(H_T_O)
                    pairs = self.checker.colliding_pairs(q_turn, self.pusher_pads)
                    pairs = [pair for pair in pairs if not set(pair) & self.pusher_geometries]
                    if pairs:
                        raise CollisionError(pairs[0], waypoint=k)
            except ExecutorError as e:
                tried.append(PushPlanningError(p.index, Phase.PUSH.value, f"(the holder turning) {e}"))
                modes = [False]
        for cartesian, c, turn_holder in itertools.product((False, True), [p, *p.alternatives], modes):
            face = -world_T_O[:3, :3] @ c.normal_O  # the pressing face lies flat on the surface
            for R, side in pusher_orientations(face, DOWN):
                targets = phase_targets(
                    c, world_T_O, R, side, self.pusher, self.holder, self.settings, turn_holder
                )
                holder_turns = turn_holder and c.type == MotionType.ROTATION
                try:
                    self._screen(screen, world_T_H, c, targets, turn_path if holder_turns else None)
                    return self._solve_phases(q, c, targets, cartesian)
                except PushPlanningError as e:
                    tried.append(e)
        if not tried:
            raise PushPlanningError(p.index, "approach", "no pusher orientation to try")
        best = max(tried, key=lambda e: PHASE_ORDER.index(e.phase))  # the one that got furthest
        raise PushPlanningError(
            p.index, best.phase, f"{len(tried)} contacts and pusher orientations tried: {_summary(tried)}"
        )

    def _screen(
        self,
        screen: HandScreen,
        world_T_H: np.ndarray,
        p: Push,
        targets: dict,
        turn_path: np.ndarray | None = None,
    ) -> None:
        """PushPlanningError when the pusher's hand alone, at a phase's tcp targets, collides with what
        holds still (HandScreen): the same object poses and allowed contacts as _solve_phases. With
        the holder turning (its configurations along the turn in turn_path), the hand at the contact
        is screened against the holder at each of them, and the phases after it are left to IK."""
        for phase, waypoints in targets.items():
            allowed = frozenset() if phase in (Phase.APPROACH, Phase.RETREAT) else self.pusher_pads
            if phase in (Phase.APPROACH, Phase.RELEASE):
                G = p.before if phase == Phase.APPROACH else p.after
                screen.set_object_pose(world_T_H @ np.linalg.inv(O_T_tcp(G)))
            if turn_path is not None and phase == Phase.PUSH:
                touch = [targets[Phase.CONTACT][-1][self.pusher]]
                try:  # the hand holds the object still at the contact: only the holder's parts move
                    for k, q_turn in enumerate(turn_path):
                        screen.place_still(q_turn)
                        hit = screen.first_collision(touch, frozenset(screen.object_pairs))
                        if hit is not None:
                            raise PushPlanningError(
                                p.index, phase.value, f"the holder turning, at waypoint {k}: collision "
                                f"between {hit[1][0]} and {hit[1][1]}",
                            )  # fmt: skip
                finally:
                    screen.place_still(screen.q)  # (the next screens start before the turn)
                return
            hit = screen.first_collision([w[self.pusher] for w in waypoints if self.pusher in w], allowed)
            if hit is not None:
                raise PushPlanningError(
                    p.index,
                    phase.value,
                    f"the hand at target {hit[0]}: collision between {hit[1][0]} and {hit[1][1]}",
                )

    def _solve_phases(
        self, q: np.ndarray, p: Push, targets: dict, cartesian: bool = False
    ) -> list[PhasePlan]:
        """IK and collision checks of every phase (the object where the plan has it in the holder:
        before the push until contact, after it from the release on), then their trajectories (only
        once every phase passed: a failing orientation costs no time parametrisation)."""
        paths = []
        for phase, waypoints in targets.items():
            allowed = frozenset() if phase in (Phase.APPROACH, Phase.RETREAT) else self.pusher_pads
            if phase in (Phase.APPROACH, Phase.RELEASE):
                G = p.before if phase == Phase.APPROACH else p.after
                self.checker.set_object_pose(np.linalg.inv(O_T_tcp(G)))
            carried = self._carried(q, p) if phase == Phase.PUSH else None
            try:
                path = (
                    self._approach(q, waypoints, allowed, cartesian)
                    if phase == Phase.APPROACH
                    else self.ik.solve_path(q, waypoints)
                )
                near = phase in (Phase.CONTACT, Phase.PUSH, Phase.RELEASE)
                self._check_collisions(path, allowed, q, NEAR_CHECK_STEP if near else None, carried)
            except ExecutorError as e:
                raise PushPlanningError(p.index, phase.value, str(e)) from None
            paths.append((phase, q, path, allowed, carried))
            q = path[-1]
        out = []
        for phase, q_start, path, allowed, carried in paths:
            try:
                traj = time_parametrize(
                    np.r_[q_start[None], path], self.arms, v_scale=SPEED[phase], a_scale=SPEED[phase]
                )
            except ExecutorError as e:
                raise PushPlanningError(p.index, phase.value, str(e)) from None
            grasp = p.after if phase in (Phase.PUSH, Phase.RELEASE, Phase.RETREAT) else p.before
            out.append(PhasePlan(p.index, phase, path, traj, allowed, grasp, carried))
        return out

    def _approach(
        self, q: np.ndarray, waypoints: list[dict], allowed: frozenset[str], cartesian: bool
    ) -> np.ndarray:
        """The approach from q: a joint-space transit to the (lifted) first waypoint, collision-checked
        along the way, then the Cartesian waypoints; with `cartesian`, a Cartesian transit instead."""
        if cartesian:
            start = self.arms.tcp_pose(q, self.pusher)
            transit = [{self.pusher: T} for T in _cartesian(start, waypoints[0][self.pusher])]
            return self.ik.solve_path(q, transit + waypoints)
        q_first = self.ik.solve(q, waypoints[0])
        transit = _transit(q, q_first)
        self._check_collisions(transit, allowed)
        return np.r_[transit, self.ik.solve_path(q_first, waypoints[1:])]

    def _carried(self, q_touch: np.ndarray, p: Push) -> Callable[[np.ndarray], np.ndarray]:
        """q -> H_T_O during a push: the object rides on the pusher's pad from the touch on (the pad
        sticks; the holder turning about it, or the pusher moving it, changes only H_T_O)."""
        world_T_O = self.arms.tcp_pose(q_touch, self.holder) @ np.linalg.inv(O_T_tcp(p.before))
        P_T_O = pin.SE3(np.linalg.solve(self.arms.tcp_pose(q_touch, self.pusher), world_T_O))

        def H_T_O(q: np.ndarray) -> np.ndarray:
            world_T = self.arms.tcp_poses(q)
            return world_T[self.holder].actInv(world_T[self.pusher] * P_T_O).homogeneous

        return H_T_O

    def _check_collisions(
        self,
        path: np.ndarray,
        allowed: frozenset[str],
        q_from: np.ndarray | None = None,
        step: float | None = None,
        object_pose: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        """CollisionError at the first colliding configuration: the first one with every pair, the
        rest with the pairs of the sides that move along the path (the others cannot change). With
        `step`, the configurations between waypoints (from q_from on) are checked too, at most `step`
        rad apart on every joint (near the object, where a 4 mm waypoint step could pass a graze)."""
        if step is not None:
            path = _densified(path if q_from is None else np.r_[q_from[None], path], step)
        moving = frozenset(
            side for side in (self.holder, self.pusher)
            if np.any(path[:, self.arms.arm(side).q_idx] != path[0, self.arms.arm(side).q_idx])
        )  # fmt: skip
        if object_pose is not None:  # the object moves in the grasp: every pair with it may change
            moving = moving | {OBJECT}
        for k, qk in enumerate(path):
            if object_pose is not None:
                self.checker.set_object_pose(object_pose(qk))
            pairs = self.checker.colliding_pairs(qk, allowed, None if k == 0 else moving)
            if pairs:
                raise CollisionError(pairs[0], waypoint=k)

    def push_on(
        self, q: np.ndarray, p: Push, rest: list[PhasePlan], extra: float, G_now: Grasp
    ) -> list[PhasePlan]:
        """The phases that push a translation p `extra` [m] further, from q, where its push phase ended
        with the pusher still on the object and the grasp measured at G_now: the push continued along
        its direction (the pad on the object, which it carries from G_now), then `rest` (p's own
        release and retreat) moved by the same, each solved by IK from q and collision-checked as
        plan() checks them. Raises PushPlanningError (nothing to run: rest as planned stays valid)."""
        if p.type != MotionType.TRANSLATION or not extra > 0:
            raise PushPlanningError(
                p.index, Phase.PUSH.value, "only a translation is pushed on, by a positive distance"
            )
        world_T_O = self.arms.tcp_pose(q, self.holder) @ np.linalg.inv(O_T_tcp(p.before))  # the holder stays
        shift = extra * (world_T_O[:3, :3] @ p.direction_O)
        T = self.arms.tcp_pose(q, self.pusher)
        steps = max(1, int(np.ceil(extra / self.settings.step)))
        targets = {Phase.PUSH: [{self.pusher: _moved(T, shift * (i / steps))} for i in range(1, steps + 1)]}
        for ph in rest:
            targets[ph.phase] = [
                {self.pusher: _moved(self.arms.tcp_pose(qk, self.pusher), shift)} for qk in ph.path
            ]
        self.checker.allow_overlap(self.held_overlap(q, G_now))
        return self._solve_phases(q, replace(p, before=G_now), targets)

    def held_overlap(self, q: np.ndarray, G: Grasp) -> frozenset[str]:
        """The holder's geometry objects that the cloud overlaps at the grasp G held now (q): where the
        robot holds the object, the real object is not, so the cloud is wrong there (a completed side
        a few mm too big; the planner's held_start reads a blocked initial grasp the same way). They
        may keep touching the cloud while this grasp's plan runs; every other pair is checked. Leaves
        the checker's object placed at G, with no overlap allowed."""
        self.checker.allow_overlap(frozenset())
        self.checker.set_object_pose(np.linalg.inv(O_T_tcp(G)))
        return frozenset(
            a for a, b in self.checker.colliding_pairs(q) if b == OBJECT and a in self.holder_geometries
        )

    def park(self, robot: Robot, q_park: np.ndarray, grasp: Grasp) -> bool:
        """Bring the pusher back to its joints in q_park (e.g. where it waited at the start, out of the
        camera's view of the tag) by a joint-space transit, collision-checked with the object at
        `grasp`; the holder stays. False (nothing moved) when the transit would collide."""
        return self._move_arm(robot, self.pusher, q_park, grasp)

    def show(self, robot: Robot, q_holder: np.ndarray, grasp: Grasp) -> bool:
        """Bring the holder to its joints in q_holder, carrying the object it holds at `grasp` (the
        grasp does not change: the object turns with the hand, e.g. to show the camera its tag), by a
        joint-space transit collision-checked with the object attached to the holding tcp; the
        pusher stays. False (nothing moved) when the transit would collide."""
        return self._move_arm(robot, self.holder, q_holder, grasp)

    def _move_arm(self, robot: Robot, side: str, q_goal: np.ndarray, grasp: Grasp) -> bool:
        """One arm (side) to its joints in q_goal, the other where it is, by a joint-space transit at
        the retreat's speed, collision-checked with the object held at `grasp` (attached to the
        holding tcp, so it moves with the holder); False (nothing moved) when it would collide."""
        q = robot.joint_positions()
        target = q.copy()
        idx = self.arms.arm(side).q_idx
        target[idx] = np.asarray(q_goal, float)[idx]
        path = _transit(q, target)
        self.checker.allow_overlap(self.held_overlap(q, grasp))  # (the object at grasp in the hand)
        try:
            self._check_collisions(path, frozenset())
            traj = time_parametrize(
                np.r_[q[None], path], self.arms, v_scale=SPEED[Phase.RETREAT], a_scale=SPEED[Phase.RETREAT]
            )
        except ExecutorError:
            return False
        return robot.run(traj, lambda: False)

    def run(
        self,
        robot: Robot,
        plan: ExecutionPlan,
        feedback: Callable[[PhasePlan], None] | None = None,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> list[PhasePlan]:
        """Run the phases on the robot; returns the phases completed (all, unless stopped).

        The pusher closes its fingers first. When should_stop() turns true the robot holds where it
        is and the phases done so far are returned.
        """
        robot.set_opening(self.pusher, 0.0)
        done = []
        for ph in plan.phases:
            if feedback is not None:
                feedback(ph)
            if should_stop() or not robot.run(ph.trajectory, should_stop):
                robot.hold()
                return done
            done.append(ph)
        return done


def _summary(tried: list[PushPlanningError], most: int = 3) -> str:
    """The commonest reasons among the failed tries, with their counts (numbers such as waypoint
    indices and residuals left out when grouping), the furthest phase's first: a few lines, not one
    per try (a rotation can try hundreds)."""
    groups: dict[str, list[PushPlanningError]] = {}
    for e in tried:
        key = f"{e.phase}: " + re.sub(r"\d+(\.\d+)?", "#", e.reason)
        groups.setdefault(key, []).append(e)
    ranked = sorted(groups.values(), key=lambda g: (-PHASE_ORDER.index(g[0].phase), -len(g)))
    parts = [f"{len(g)} x {g[0].phase}: {g[0].reason}" for g in ranked[:most]]
    if len(ranked) > most:
        parts.append(f"{sum(len(g) for g in ranked[most:])} more ({len(ranked) - most} other reasons)")
    return "; ".join(parts)


def _densified(path: np.ndarray, step: float) -> np.ndarray:
    """The path with configurations interpolated between its waypoints, at most `step` apart per joint."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        k = max(1, int(np.ceil(np.max(np.abs(b - a)) / step)))
        out.append(a + (b - a) * (np.arange(1, k + 1) / k)[:, None])
    return np.concatenate(out)


def _moved(T: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """The pose T translated by shift (world)."""
    out = np.array(T, float)
    out[:3, 3] += shift
    return out


def _transit(q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
    """A straight joint-space path from q_from (excluded) to q_to (included), TRANSIT_JOINT_STEP apart at most."""
    k = max(1, int(np.ceil(np.max(np.abs(q_to - q_from)) / TRANSIT_JOINT_STEP)))
    return np.array([q_from + (q_to - q_from) * (i / k) for i in range(1, k + 1)])


def _cartesian(a_T: np.ndarray, b_T: np.ndarray) -> list[np.ndarray]:
    """tcp poses from a_T (excluded) to b_T (excluded): straight line and slerp, TRANSIT_STEP [m] / TRANSIT_TURN apart."""
    from scipy.spatial.transform import Rotation, Slerp

    turn = Rotation.from_matrix(a_T[:3, :3].T @ b_T[:3, :3]).magnitude()
    k = int(
        max(np.ceil(np.linalg.norm(b_T[:3, 3] - a_T[:3, 3]) / TRANSIT_STEP), np.ceil(turn / TRANSIT_TURN))
    )
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix([a_T[:3, :3], b_T[:3, :3]]))
    out = []
    for s in np.arange(1, k) / max(k, 1):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = slerp(s).as_matrix(), a_T[:3, 3] + s * (b_T[:3, 3] - a_T[:3, 3])
        out.append(T)
    return out

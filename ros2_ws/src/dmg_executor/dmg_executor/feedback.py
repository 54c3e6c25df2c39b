"""The closed loop: after every motion the AprilTag says which grasp was reached, and the plan is
corrected from there (issue 13).

- `TagGrasp` measures the grasp held now from a colour image: the object frame O is anchored once,
  at the start (the tag's pose in the holding tcp at the initial grasp, `tag.anchor`); after a
  motion the tag and forward kinematics give O_T_H, the grasp reached (g1, g2, Q in O), and the
  holding gripper's opening its width (`tag.grasp_from_tag`, planar: the grip's own freedoms).
- `run_closed_loop` executes a plan one motion at a time. Before anything moves, every remaining
  push is planned from the grasp known now (a push that cannot be planned stops the loop with the
  arms at rest). After each motion the grasp is measured; when it is off the motion's planned grasp
  by more than a tolerance (measured with the pusher back where it waited at the start, out of the
  camera's view), the planner is asked again from the measured grasp to the desired one
  (`replan`: through the planner service the stored graph is reused, no cloud sent) and the loop
  goes on with the new motions; without a replan the plan in hand goes on from the measured grasp,
  its next rotation turned to the orientation the plan had (`retargeted`). The planner plans on its cloud, which a completed shape puts a few
  mm off the true surface: the measured grasp's fingertips are first slid along the grasp line onto
  the cloud (`onto_cloud`), as the planner's own grasps lie on it, and the new plan starts there. At the end, while the measured grasp is off the desired one by more
  than the goal tolerance, a last corrective plan is asked for and executed (at most
  `max_corrections` times). Without a tag in view a motion counts as planned (open loop) and says so.
  A measured translation shows how much travel the pusher lost before it met the object (the cloud's
  surface off the true one there: `ContactOffset`); the next translation pushed there runs that much
  longer. A replan or correction that cannot be planned or pushed is asked again with nearer
  targets the pushes can serve (`targets`: the desired grasp at the depth held, or on the line of a
  slide along the held face or an earlier push; a correction only to one that brings the grasp
  nearer the desired one, `correction_gain_m`), and a plan of more than `short_plan` motions is
  taken only when no target gives a shorter one (`_replanned`); a longer correction is not taken
  unless the grasp is off by more than the success tolerance (`long_correction_m`, `_pct`: a miss
  has no success to lose; then up to `long_correction` motions), nor a replan with more than one motion more than what is left of the plan in hand (then the plan
  in hand goes on from the measured grasp).
  A translation is measured at the end of its push too, the pusher still on the object, and one
  that slid the grasp less than planned is pushed on by what it lacks (`push_on`, `_pushed_on`).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from dmg_executor.exceptions import ExecutorError, TagNotVisible
from dmg_executor.executor import ExecutionPlan, Executor, PhasePlan, Robot
from dmg_executor.push import O_T_tcp, Phase, Push, grasp_after
from dmg_executor.tag import (
    DEFAULT_REFINE,
    REFINEMENTS,
    anchor,
    find_tag,
    grasp_from_corners,
    grasp_from_tag,
)
from dmg_planner.cloud import ObjectCloud
from dmg_planner.exceptions import PlannerError
from dmg_planner.geometry import angle_about, axis_angle_matrix, err_o_percent, err_p, matrix_to_quat, wrap_pi
from dmg_planner.grasp import Grasp
from dmg_planner.motions import Motion
from dmg_planner.params import DMGParams


@dataclass
class LoopSettings:
    """Tolerances of the closed loop [m, % of Huynh's metric's maximum]."""

    replan_tol_m: float = 0.002  # re-plan when a motion ends this far (err_p) off its planned grasp ...
    replan_tol_pct: float = 1.0  # ... or this far in orientation
    goal_tol_m: float = 0.002  # a corrective plan at the end while the grasp is this far off Gd ...
    goal_tol_pct: float = 1.5  # ... or this far in orientation
    max_replans: int = 5  # (3 before: 23 of 40 recorded frames reached the goal, 29 with 5 and 3)
    max_corrections: int = 3
    # a measurement this far (err_p) off the motion's planned grasp is not believed ...
    outlier_m: float = 0.02
    sense_tries: int = 3  # ... and the tag is looked at again, at most this many times in all
    agree_m: float = 0.005  # ... unless two looks agree within this (err_p): then it is a real slip
    # the tag not seen at all with the pusher parked where it waited: look again with the pusher's first
    # two joints turned by this much either way, in turn [rad] (0: never)
    park_turn: float = 0.5
    # ... nor from those parks: the holder turns the object towards the camera and back, its last two
    # joints turned by this much either way, in turn [rad] (0: never)
    show_turn: float = 0.4
    # ... nor so: the holder carries the object this far [m] away from the pusher, then up, then down
    # (its tcp moved by the IK, its orientation kept), looks, and comes back (0: never)
    show_shift: float = 0.06
    # a translation pushed near where an earlier one was (push points this close, directions within
    # ~25 deg) is lengthened by the travel that one lost: the pusher met the object that much later
    # than the cloud said (a completed end lies 5 to 9 mm off the true one); at most offset_max
    offset_reach_m: float = 0.015
    offset_max_m: float = 0.02
    # a replan or correction whose pushes cannot be made (or that finds no path) is asked again with the
    # desired grasp moved along its approach axis to the depth held now, when that is at most this far
    # [m] off: a few mm of depth need pushes beside the holding fingers, and the tag measures depth
    # (its in-plane angle times its lever) least well
    keep_depth_m: float = 0.0025
    # ... and then with the desired grasp moved onto the line through the grasp held now along the held
    # face's long axis (a handle's), or along where one of the last translations slid it, when that
    # moves it at most this far [m]: a slanted correction's push line leaves a bar held across its side
    # beside the holding fingers, while a slide along the bar is pressed at its end
    keep_line_m: float = 0.003
    # a replan or correction of at most this many motions is taken at once; a longer replan only when no
    # other target (keep_depth_m, keep_line_m) gives a shorter plan, a longer correction never
    short_plan: int = 2
    # ... but a correction from a grasp this far off Gd (err_p, or err_o %: the benchmarks' and the demo's
    # success tolerance) may take up to long_correction motions: a miss has no success to lose
    long_correction_m: float = 0.003
    long_correction_pct: float = 3.0
    long_correction: int = 4
    # a translation is measured with the pusher still on the object at the end of its push, and one that
    # slid the grasp less than planned (by more than replan_tol_m, at most offset_max_m) is pushed on by
    # what it lacks before the pad lets go (Executor.push_on): a completed end a few mm beyond the true
    # one is met late, and a corrective push later starts again from the standoff, beside a holder
    # the slide has brought nearer
    push_on: bool = True
    # a correction to a target other than Gd (keep_depth_m, keep_line_m) is made only when it brings the
    # grasp at least this much nearer Gd (err_p [m]), or the target is within goal_tol_m of Gd, or the
    # orientation is off by more than goal_tol_pct: a push's own error is about a millimetre
    correction_gain_m: float = 0.001

    def __post_init__(self):
        for name in ("replan_tol_m", "replan_tol_pct", "goal_tol_m", "goal_tol_pct"):
            if not getattr(self, name) > 0:
                raise ExecutorError(f"{name} must be positive, got {getattr(self, name)}")
        if self.max_replans < 0 or self.max_corrections < 0:
            raise ExecutorError("max_replans and max_corrections must be 0 or more")
        if not self.outlier_m > 0 or self.sense_tries < 1 or not self.agree_m >= 0:
            raise ExecutorError("outlier_m must be positive, agree_m 0 or more and sense_tries at least 1")
        if self.offset_reach_m < 0 or self.offset_max_m < 0:
            raise ExecutorError("offset_reach_m and offset_max_m must be 0 or more (0: not learned)")
        if not self.park_turn >= 0:
            raise ExecutorError(f"park_turn must be 0 or more, got {self.park_turn}")
        if not self.show_turn >= 0:
            raise ExecutorError(f"show_turn must be 0 or more, got {self.show_turn}")
        if not self.show_shift >= 0:
            raise ExecutorError(f"show_shift must be 0 or more, got {self.show_shift}")
        if self.short_plan < 0 or self.long_correction < 0:
            raise ExecutorError(
                f"short_plan and long_correction must be 0 or more, got {self.short_plan}, {self.long_correction}"
            )
        if not (self.long_correction_m > 0 and self.long_correction_pct > 0):
            raise ExecutorError("long_correction_m and long_correction_pct must be positive")
        if not self.correction_gain_m >= 0:
            raise ExecutorError(f"correction_gain_m must be 0 or more, got {self.correction_gain_m}")
        if not (self.keep_depth_m >= 0 and self.keep_line_m >= 0):
            raise ExecutorError(
                "keep_depth_m and keep_line_m must be 0 or more (0: the desired grasp always)"
            )


@dataclass(frozen=True)
class ContactOffset:
    """What a measured translation says of the surface where it pushed: the pusher travelled `lost`
    [m] before the object moved with it (planned slide minus measured slide, >= 0)."""

    push_point: np.ndarray  # [object frame]
    push_direction: np.ndarray  # unit
    lost: float

    @staticmethod
    def of(m: Motion, before: Grasp, after: Grasp, s: LoopSettings) -> ContactOffset | None:
        """The offset a translation m from `before`, measured to end at `after`, shows (None: a rotation)."""
        if m.type != "translation" or m.push_point is None:
            return None
        t = np.asarray(m.finger1, float) - before.g1
        run = float(np.linalg.norm(t))
        if run < 1e-9:
            return None
        moved = float(((after.g1 + after.g2) / 2 - (before.g1 + before.g2) / 2) @ (t / run))
        d = np.asarray(m.push_direction, float)
        return ContactOffset(
            np.asarray(m.push_point, float),
            d / np.linalg.norm(d),
            float(np.clip(run - moved, 0.0, s.offset_max_m)),
        )

    def lengthened(self, m: Motion, G: Grasp, s: LoopSettings) -> Motion:
        """m from G, its slide longer where it pushes near where this offset was seen: the true
        surface there is taken to be the plane square to the push `lost` beyond the planned contact,
        so a push point that much further along the push direction needs that much less (at most
        s.offset_max_m, never shorter than planned)."""
        if m.type != "translation" or m.push_point is None or self.lost <= 0:
            return m
        d, c = np.asarray(m.push_direction, float), np.asarray(m.push_point, float)
        near = np.linalg.norm(c - self.push_point) <= s.offset_reach_m
        if not (near and float(d @ self.push_direction) / np.linalg.norm(d) >= 0.9):
            return m
        t = np.asarray(m.finger1, float) - G.g1
        run = float(np.linalg.norm(t))
        more = float(np.clip(self.lost - (c - self.push_point) @ self.push_direction, 0.0, s.offset_max_m))
        if run < 1e-9 or more <= 0:
            return m
        extra = more * t / run
        return replace(
            m, finger1=np.asarray(m.finger1, float) + extra, finger2=np.asarray(m.finger2, float) + extra
        )


SNAP_REACH = 0.010  # [m] how far along the grasp line onto_cloud looks for the cloud's surface
SNAP_STEP = 0.0005  # [m] its sampling step


def onto_cloud(G: Grasp, cloud: ObjectCloud, reach: float = SNAP_REACH) -> Grasp:
    """G with each fingertip slid along the grasp line (within +-reach) to where the line passes
    closest to the cloud: the same line and Q, the contacts on the cloud's surface (a measured grasp
    on a cloud that is a few mm off the true surface, e.g. a completed shape)."""
    u = G.line
    s = np.arange(-reach, reach + SNAP_STEP / 2, SNAP_STEP)
    moved = []
    for g in (G.g1, G.g2):
        d, _ = cloud.nearest(g + s[:, None] * u)
        best = np.flatnonzero(d <= d.min() + 1e-9)
        moved.append(g + s[best[np.argmin(np.abs(s[best]))]] * u)  # the nearest such place to g
    return Grasp(moved[0], moved[1], G.q_wxyz)


def targets(G: Grasp, Gd: Grasp, s: LoopSettings, along: list[np.ndarray] = ()) -> list[Grasp]:
    """The desired grasps a replan from G asks for, in turn: Gd; G turned about its grasp line to Gd's
    approach (when G's contacts are within s.goal_tol_m of Gd's and its orientation is not within
    s.goal_tol_pct: a turn alone, where reaching Gd's contacts exactly takes slides and the turn);
    Gd at G's depth (when G's depth along Gd's approach axis differs from Gd's by at most
    s.keep_depth_m, and at all); for each direction in `along` (unit), Gd moved square to it onto the
    line through G along it (when that moves it at most s.keep_line_m, and at all)."""
    out = [Gd]
    e_p, e_o = grasp_errors(G, Gd)
    if e_p <= s.goal_tol_m and e_o > s.goal_tol_pct:
        turn = angle_about(G.line, G.R[:, 2], Gd.R[:, 2])
        out.append(Grasp(G.g1, G.g2, matrix_to_quat(axis_angle_matrix(G.line, turn) @ G.R)))
    z = Gd.R[:, 2]
    dz = float(((G.g1 + G.g2) / 2 - (Gd.g1 + Gd.g2) / 2) @ z)
    if 1e-5 <= abs(dz) <= s.keep_depth_m:
        out.append(Grasp(Gd.g1 + dz * z, Gd.g2 + dz * z, Gd.q_wxyz))
    c = (Gd.g1 + Gd.g2) / 2 - (G.g1 + G.g2) / 2
    for u in along:
        side = c - (c @ u) * u  # what a slide along u from G leaves off Gd
        if 1e-5 <= np.linalg.norm(side) <= s.keep_line_m:
            out.append(Grasp(Gd.g1 - side, Gd.g2 - side, Gd.q_wxyz))
    return out


def slide_lines(G: Grasp, cloud: ObjectCloud, pushed: list[np.ndarray]) -> list[np.ndarray]:
    """The directions a correction from G may keep to (targets' `along`): the long axis of the face
    finger 1 holds, when it is elongated (a handle: a slide along it is pushed at the handle's end,
    ObjectCloud.face_axis with the planner's patch of 2.5 le and zeta), then `pushed` (where the last
    translations slid the grasp)."""
    p = DMGParams()
    axis = cloud.face_axis(G.g1, G.line, 2.5 * p.le, p.zeta)
    return ([] if axis is None else [axis]) + list(pushed)


def without_small_last_turn(motions: list[Motion], G: Grasp, s: LoopSettings) -> list[Motion]:
    """motions without a last rotation that turns the grasp by less than s.replan_tol_pct (err_o):
    a turn the loop would not replan for is one more motion with its own error (a push that turns
    the object is never that precise), not a correction."""
    if not motions or motions[-1].type != "rotation":
        return motions
    before = G
    for m in motions[:-1]:
        before = grasp_after(before, m)
    if grasp_errors(grasp_after(before, motions[-1]), before)[1] < s.replan_tol_pct:
        return motions[:-1]
    return motions


def _replanned(
    ex: Executor,
    robot: Robot,
    replan: Callable[[Grasp, Grasp], list[Motion]],
    G: Grasp,
    Gd: Grasp,
    cloud: ObjectCloud,
    offset: ContactOffset | None,
    s: LoopSettings,
    pushed: list[np.ndarray] = (),
    at_most: int | None = None,
    useful: Callable[[Grasp], bool] = lambda T: True,
) -> tuple[list[Motion], tuple[ExecutionPlan, Motion] | None]:
    """(motions, their pushes planned) of the plan from G to one of `targets` that the arms can carry
    out: the first with at most s.short_plan motions, else the one with the fewest (the earliest of
    those); [] and None: G is the target. Each motion adds its own error, and a correction of a few mm
    whose straight push cannot be pressed can come back as turns and slides that undo each other.
    Raises the first target's PlannerError or ExecutorError when none can, ExecutorError when the
    plan has more than `at_most` motions. A target other than Gd is asked for only where
    `useful` says it is worth going to."""
    first: Exception | None = None
    best: tuple[list[Motion], tuple[ExecutionPlan, Motion] | None] | None = None
    for target in targets(G, Gd, s, slide_lines(G, cloud, pushed)):
        if target is not Gd and not useful(target):
            continue
        try:
            new = without_small_last_turn(list(replan(G, target)), G, s)
            made = (new, _pushes(ex, robot, new, G, cloud, offset, s) if new else None)
        except (PlannerError, ExecutorError) as e:
            first = first or e
            continue
        if best is None or len(new) < len(best[0]):
            best = made
        if len(new) <= s.short_plan:
            break
    if best is None:
        raise first
    if at_most is not None and len(best[0]) > at_most:
        raise ExecutorError(
            f"the shortest plan has {len(best[0])} motions, more than {at_most} (LoopSettings.short_plan)"
        )
    return best


def retargeted(motions: list[Motion], planned: Grasp, G: Grasp) -> list[Motion]:
    """The rest of a plan made from `planned`, as it runs from the grasp G measured instead: its first
    rotation turns to the orientation the plan had after it (its angle plus G's turn off `planned`
    about the grasp line). Translations need nothing here: the executor aims each at the plan's
    fingertips from wherever it starts (push.translation_push)."""
    out = list(motions)
    for i, m in enumerate(out):
        if m.type == "rotation":
            off = angle_about(G.line, G.R[:, 2], planned.R[:, 2])  # G's approach to the planned one
            out[i] = replace(m, angle=float(wrap_pi(m.angle + off)))
            break
    return out


def _measure(sense: Callable[[], Grasp], planned: Grasp, s: LoopSettings) -> tuple[Grasp, bool, int]:
    """(grasp, measured, measurements set aside): the first measurement within s.outlier_m of the
    planned grasp, or one further off that an earlier look agrees with within s.agree_m (a real
    slip: two images, one grasp); looking again (a new image) after one that is not seen or is far
    off and alone, at most s.sense_tries times; the planned grasp (not measured) when none is
    believed. A 6-DoF tag pose of a small tag can flip by tens of degrees (IPPE's two-fold
    ambiguity), which 15 cm from the grasp moves it by centimetres, but not to the same place twice."""
    far: list[Grasp] = []
    for _ in range(s.sense_tries):
        try:
            G = sense()
        except TagNotVisible:
            continue
        if grasp_errors(G, planned)[0] <= s.outlier_m:
            return G, True, len(far)
        if any(grasp_errors(G, F)[0] <= s.agree_m for F in far):
            return G, True, len(far) - 1  # the look it agrees with was right
        far.append(G)
    return planned, False, len(far)


def view_in_object_frame(
    P_H: np.ndarray, N_H: np.ndarray | None, G: Grasp
) -> tuple[np.ndarray, np.ndarray | None]:
    """A cloud seen now in the holding tcp frame (perception's Po after pushes), in the object frame O
    the plan uses, for the grasp G held now (measured): O_T_H = O_T_tcp(G) moves points and turns
    normals (a new view of the object for the planner's graph update)."""
    T = O_T_tcp(G)
    P_O = np.asarray(P_H, float) @ T[:3, :3].T + T[:3, 3]
    return P_O, None if N_H is None else np.asarray(N_H, float) @ T[:3, :3].T


def replanner(dmg, criterion: str = "shortest") -> Callable[[Grasp, Grasp], list[Motion]]:
    """replan(G, Gd) -> M for run_closed_loop, in process, as planner_node answers executor_node: dmg's
    graph reused and grown (a graph grown afresh where it finds no path, planner.plan_reusing, kept
    for the next replan), with held_start as executor_node asks (G is held now: where the cloud
    blocks the gripper at its own angle, the cloud is wrong there). PlannerError when no plan is found."""
    from dmg_planner.planner import plan_reusing  # here: executor_node asks planner_node, never imports it

    graph = [dmg]
    replanning = replace(dmg.params, held_start=True)

    def replan(G: Grasp, Gd: Grasp) -> list[Motion]:
        d = graph[0]
        kept, d.params = d.params, replanning
        try:
            r, graph[0] = plan_reusing(d, G, Gd, criterion)
        finally:
            d.params = kept
            graph[0].params = kept
        if not r.success:
            raise PlannerError(r.message)
        return r.motions

    return replan


def grasp_errors(G: Grasp, ref: Grasp) -> tuple[float, float]:
    """(err_p [m], err_o [%]) of G against ref (FACTS.md's definitions)."""
    return err_p(G.g1, G.g2, ref.g1, ref.g2), err_o_percent(G.q_wxyz, ref.q_wxyz)


class TagGrasp:
    """The grasp held now, measured by the object's AprilTag in a colour image and forward kinematics.

    Args:
        executor: for the robot model and which side holds.
        camera: the colour camera's intrinsics (rectified images).
        world_T_camera: q -> the colour camera's optical frame in the world (forward kinematics).
        tag_id, tag_size: the object's tag (36h11 by default) and the edge of its black square [m].
        planar: fit only the grip's own freedoms to the tag's corners (tag.grasp_from_corners);
            False: the corners' 6-DoF pose as it is (tag.grasp_from_tag).
        refine: the corner refinement (tag.REFINEMENTS; default tag.DEFAULT_REFINE, "photometric").
    """

    def __init__(
        self,
        executor: Executor,
        camera,
        world_T_camera: Callable[[np.ndarray], np.ndarray],
        tag_id: int,
        tag_size: float,
        family: str = "36h11",
        planar: bool = True,
        refine: str = DEFAULT_REFINE,
    ) -> None:
        if refine not in REFINEMENTS:
            raise ExecutorError(f"unknown corner refinement {refine!r}; known: {', '.join(REFINEMENTS)}")
        self.refine = refine
        self.arms, self.holder = executor.arms, executor.holder
        self.camera, self.world_T_camera = camera, world_T_camera
        self.tag_id, self.tag_size, self.family, self.planar = int(tag_id), float(tag_size), family, planar
        self.H0_T_tag: np.ndarray | None = None
        self.last = None  # the last TagDetection

    def _detect(self, image: np.ndarray, q: np.ndarray):
        self.last = find_tag(
            image, self.camera, self.tag_id, family=self.family, size=self.tag_size, refine=self.refine
        )
        return self.last.camera_T_tag, self.world_T_camera(q), self.arms.tcp_pose(q, self.holder)

    def anchor(self, image: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Fix the object frame: the tag's pose in the holding tcp now (the initial grasp). Returns it.

        Raises TagNotVisible when the tag is not in the image."""
        self.H0_T_tag = anchor(*self._detect(image, q))
        return self.H0_T_tag

    def measure(self, image: np.ndarray, q: np.ndarray) -> Grasp:
        """The grasp held at q, seen in image. Raises TagNotVisible, or ExecutorError before anchor()."""
        if self.H0_T_tag is None:
            raise ExecutorError("the tag has not been anchored: call anchor() at the initial grasp first")
        camera_T_tag, world_T_camera, world_T_H = self._detect(image, q)
        opening = 2 * self.arms.finger(q, self.holder)
        if not self.planar:
            return grasp_from_tag(camera_T_tag, world_T_camera, world_T_H, self.H0_T_tag, opening)
        G, _ = grasp_from_corners(self.last, self.camera, world_T_camera, world_T_H, self.H0_T_tag, opening)
        return G


@dataclass
class MotionReport:
    """One motion the loop executed."""

    index: int  # 0-based, over everything executed (corrections included)
    kind: str  # "rotation" or "translation"
    stage: str  # "plan", "replan" or "correction": where the motion came from
    planned: Grasp  # where it should have led from the grasp known before it
    measured: Grasp | None  # where the tag says it led (None: no tag in view)
    deviation_m: float  # err_p of the grasp known after it against `planned`
    deviation_pct: float
    err_p_m: float  # of the grasp known after it against the desired grasp
    err_o_pct: float


@dataclass
class LoopResult:
    """What the closed loop did."""

    reached: Grasp  # the last measured grasp (or planned, where no tag was seen)
    measured: bool  # whether `reached` was measured
    motions_done: int
    replans: int
    corrections: int
    stopped: bool  # cancelled (should_stop) on the way
    message: str
    reports: list[MotionReport] = field(default_factory=list)
    left: int = 0  # motions of the last plan not executed (they could not be planned from the grasp reached)


def _pushes(
    ex: Executor,
    robot: Robot,
    motions: list[Motion],
    G: Grasp,
    cloud: ObjectCloud,
    offset: ContactOffset | None,
    s: LoopSettings,
) -> tuple[ExecutionPlan, Motion]:
    """Every push of motions (not empty) from G planned from the robot's configuration now, and the
    first motion as it will run: longer where `offset` showed that the pusher meets the object late,
    as planned when the longer push cannot be made (its pusher would reach the holder). Raises
    ExecutorError when the motions' pushes cannot be planned."""
    m0 = motions[0]
    run0 = offset.lengthened(m0, G, s) if offset is not None else m0
    if run0 is not m0:
        try:
            return ex.plan(robot.joint_positions(), [run0, *motions[1:]], G, cloud), run0
        except ExecutorError:
            pass
    return ex.plan(robot.joint_positions(), motions, G, cloud), m0


def _pushed_on(
    ex: Executor,
    robot: Robot,
    sense: Callable[[], Grasp],
    push: Push,
    rest: list[PhasePlan],
    before: Grasp,
    planned: Grasp,
    run0: Motion,
    s: LoopSettings,
) -> tuple[list[PhasePlan], ContactOffset | None, float]:
    """(phases, offset, distance): the release and retreat of a translation whose push phase has just
    run from `before`, the pusher still on the object, measured now: pushed on first (Executor.push_on)
    by what the grasp's slide lacks of the one planned to `planned`, when that is more than
    s.replan_tol_m and at most s.offset_max_m, and the object has not turned off the planned
    orientation by more than s.replan_tol_pct (a pad pressing an end off its middle turns it, and
    more so the further it pushes); the travel the push lost before it met the object
    (ContactOffset) and the distance pushed on (0: rest as planned; not measured, or not short)."""
    G, measured, _ = _measure(sense, planned, s)
    if not measured:
        return rest, None, 0.0
    t = (planned.g1 + planned.g2 - before.g1 - before.g2) / 2
    run = float(np.linalg.norm(t))
    if run < 1e-9:
        return rest, None, 0.0
    short = float((planned.g1 + planned.g2 - G.g1 - G.g2) / 2 @ (t / run))
    lost = ContactOffset.of(run0, before, G, s)
    turned = grasp_errors(G, planned)[1] > s.replan_tol_pct  # the pad turns the object: on, it turns more
    if turned or not s.replan_tol_m < short <= s.offset_max_m:
        return rest, lost, 0.0
    try:
        return ex.push_on(robot.joint_positions(), push, rest, short, G), lost, short
    except ExecutorError:
        return rest, lost, 0.0


def _shown(
    ex: Executor, robot: Robot, sense: Callable[[], Grasp], planned: Grasp, s: LoopSettings
) -> tuple[Grasp, bool, int]:
    """_measure with the object shown to the camera: the tag not seen with the pusher at any park
    (the object turned behind the holding arm's own links, or behind the pusher arm's first links,
    say), the holder goes to each pose in turn: its last two joints turned by +-s.show_turn [rad],
    then those of _show_shifts (robot-agnostic, each transit collision-checked with the object in
    the hand by Executor.show), the loop looks, and the holder goes back to where it was. The grasp does not change with the hand's pose, so a
    look from any of them measures it."""
    q0 = robot.joint_positions()
    turns = _turned(q0, ex.arms.arm(ex.holder).q_idx[-2:][::-1], s.show_turn)  # the last joint first
    for q in itertools.chain(turns, _show_shifts(ex, q0, s)):
        if not ex.show(robot, q, planned):
            continue
        G, measured, rejected = _measure(sense, planned, s)
        if not ex.show(robot, q0, planned):  # (the way it came, checked again)
            raise ExecutorError("the holder cannot turn back from where it showed the object")
        if measured or rejected:
            return G, measured, rejected
    return planned, False, 0


def _turned(q0: np.ndarray, joints, turn: float) -> Iterator[np.ndarray]:
    """q0 with each of the joints turned by +turn, then -turn [rad], in turn (none when turn is 0)."""
    for j in joints if turn > 0 else []:
        for sign in (1.0, -1.0):
            q = np.array(q0, float)
            q[j] += sign * turn
            yield q


def _show_shifts(ex: Executor, q0: np.ndarray, s: LoopSettings) -> Iterator[np.ndarray]:
    """The holder's tcp moved s.show_shift [m] horizontally away from the pusher's tcp, then up,
    then down, its orientation kept (the IK from q0; the ones it cannot reach left out): the object
    carried out from behind the pusher arm's links, which no park moves."""
    if s.show_shift <= 0:
        return
    world_T_H = ex.arms.tcp_pose(q0, ex.holder)
    away = world_T_H[:3, 3] - ex.arms.tcp_pose(q0, ex.pusher)[:3, 3]
    away[2] = 0.0
    directions = [away / np.linalg.norm(away)] if np.linalg.norm(away) > 1e-6 else []
    for d in [*directions, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])]:
        target = world_T_H.copy()
        target[:3, 3] += s.show_shift * d
        try:
            yield ex.ik.solve(q0, {ex.holder: target})
        except ExecutorError:
            continue


def _other_parks(ex: Executor, q_rest: np.ndarray, s: LoopSettings) -> list[np.ndarray]:
    """Where else the pusher can wait when the tag is not seen with it parked at q_rest: its first
    two joints turned by +-s.park_turn [rad] in turn (the arm swung aside or raised; robot-agnostic,
    each park collision-checked by Executor.park)."""
    return list(_turned(q_rest, ex.arms.arm(ex.pusher).q_idx[:2], s.park_turn))


def run_closed_loop(
    ex: Executor,
    robot: Robot,
    motions: list[Motion],
    Gi: Grasp,
    Gd: Grasp,
    cloud: ObjectCloud,
    sense: Callable[[], Grasp],
    replan: Callable[[Grasp, Grasp], list[Motion]],
    settings: LoopSettings | None = None,
    on_phase: Callable[[int, int, PhasePlan], None] | None = None,
    on_motion: Callable[[MotionReport], None] | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> LoopResult:
    """Execute M with the grasp measured after every motion (see the module's docstring).

    Args:
        ex: the executor (plans and runs pushes).
        robot: the robot it drives (the simulator, or ros2_control through executor_node).
        motions: the plan M from Gi [object frame].
        Gi, Gd: the grasp held now and the desired grasp [object frame].
        cloud: the cloud M was planned on (the executor's collision object).
        sense: the grasp held now, measured (TagGrasp.measure on a fresh image); raises TagNotVisible.
        replan: (grasp now, Gd) -> motions from the grasp now (the planner); raises PlannerError or
            ExecutorError when it finds none.
        on_phase: called with (motion index, motions known so far, phase) before every phase runs.
        on_motion: called with each motion's report once it is done and measured.
        should_stop: True stops the robot where it is (cancel).

    Raises:
        PushPlanningError: the first plan's pushes cannot be planned (nothing has moved).
    """
    s = settings or LoopSettings()
    q_rest = robot.joint_positions()  # where the pusher waits between motions
    G, measured, remaining, stage = Gi, False, list(motions), "plan"
    done, replans, corrections, reports, message = 0, 0, 0, [], ""
    replan_failures: list[str] = []
    outliers = pushes_on = 0
    offset: ContactOffset | None = None  # the last translation's lost travel (LoopSettings.offset_reach_m)
    ready: tuple[ExecutionPlan, Motion] | None = None  # the pushes of a replan, planned when it was checked
    pushed: list[np.ndarray] = []  # where the last 3 distinct translations slid the grasp (keep_line_m)
    while True:
        if not remaining:
            e_p, e_o = grasp_errors(G, Gd)
            close = e_p <= s.goal_tol_m and e_o <= s.goal_tol_pct
            if close or not measured or corrections >= s.max_corrections:
                break
            # a correction's detour risks more than the few mm it would fix, unless the grasp is a miss
            missed = e_p > s.long_correction_m or e_o > s.long_correction_pct
            at_most = max(s.short_plan, s.long_correction) if missed else s.short_plan

            def nearer(T: Grasp, e_p: float = e_p, e_o: float = e_o) -> bool:
                """Whether reaching T (a target nearer than Gd) would improve on the grasp held: T within
                the goal tolerance, or nearer Gd by correction_gain_m, or the orientation is off (every
                target has Gd's). A correction that cannot improve is one more push's error."""
                t_p = grasp_errors(T, Gd)[0]
                return t_p <= s.goal_tol_m or t_p <= e_p - s.correction_gain_m or e_o > s.goal_tol_pct

            try:
                snapped = onto_cloud(G, cloud)
                remaining, ready = _replanned(
                    ex, robot, replan, snapped, Gd, cloud, offset, s, pushed, at_most=at_most, useful=nearer
                )
                stage = "correction"
            except (PlannerError, ExecutorError) as e:
                message = f"no corrective plan the arms can carry out from the measured grasp: {e}"
                break
            if not remaining:
                break
            G = snapped
            corrections += 1
        m0 = remaining[0]
        try:  # every remaining push, from the grasp known now, before anything moves
            ep, run0 = ready or _pushes(ex, robot, remaining, G, cloud, offset, s)
        except ExecutorError as e:
            if done == 0:
                raise
            message = (
                f"stopped after {done} motions: the rest cannot be executed from the measured grasp: {e}"
            )
            break
        ready = None
        first = [ph for ph in ep.phases if ph.motion_index == 0]
        index = done

        def feedback(ph: PhasePlan, index: int = index, total: int = done + len(remaining)) -> None:
            if on_phase is not None:
                on_phase(index, total, ph)

        planned = grasp_after(G, m0)  # where m0 itself leads
        split = next((i + 1 for i, ph in enumerate(first) if ph.phase == Phase.PUSH), len(first))
        head, tail = (first[:split], first[split:]) if s.push_on and m0.type == "translation" else (first, [])
        in_contact: ContactOffset | None = None
        ran = ex.run(
            robot, ExecutionPlan(ep.pushes[:1], head, ep.q_start, ep.world_T_O), feedback, should_stop
        )
        if len(ran) == len(head) and tail:  # the pusher still on the object: measured, pushed on if short
            tail, in_contact, more = _pushed_on(ex, robot, sense, ep.pushes[0], tail, G, planned, run0, s)
            pushes_on += more > 0
            ran += ex.run(
                robot, ExecutionPlan(ep.pushes[:1], tail, ep.q_start, ep.world_T_O), feedback, should_stop
            )
        if len(ran) < len(head) + len(tail):
            stopped = f"stopped after {done} motions"
            return LoopResult(G, measured, done, replans, corrections, True, stopped, reports, len(remaining))
        m, before = remaining.pop(0), G
        done += 1
        slid = (planned.g1 + planned.g2 - before.g1 - before.g2) / 2  # the grasp centre's slide
        if m0.type == "translation" and np.linalg.norm(slid) > 1e-6:
            u = slid / np.linalg.norm(slid)
            pushed = [u, *[v for v in pushed if v @ u < np.cos(np.radians(5))]][:3]  # distinct, latest first
        ex.park(robot, q_rest, planned)  # the pusher out of the camera's view of the tag
        G, measured, rejected = _measure(sense, planned, s)
        for q_other in [] if measured or rejected else _other_parks(ex, q_rest, s):
            # not seen at all: the parked pusher may hide the tag; look from another park
            if ex.park(robot, q_other, planned):
                G, measured, rejected = _measure(sense, planned, s)
                if measured or rejected:
                    break
        if not (measured or rejected) and (s.show_turn > 0 or s.show_shift > 0):  # the holder shows it
            ex.park(robot, q_rest, planned)
            G, measured, rejected = _shown(ex, robot, sense, planned, s)
        outliers += rejected
        if measured and s.offset_reach_m > 0:  # (pushed on: what the push lost before it was pushed on)
            offset = in_contact or ContactOffset.of(run0, before, G, s) or offset
        dev = grasp_errors(G, planned)
        report = MotionReport(
            index, m.type, stage, planned, G if measured else None, *dev, *grasp_errors(G, Gd)
        )
        reports.append(report)
        if on_motion is not None:
            on_motion(report)
        off = dev[0] > s.replan_tol_m or dev[1] > s.replan_tol_pct
        if remaining and measured and off and replans < s.max_replans:
            try:
                snapped = onto_cloud(G, cloud)
                longest = max(s.short_plan, len(remaining) + 1)  # a detour risks more than the plan in hand
                new, ready = _replanned(
                    ex, robot, replan, snapped, Gd, cloud, offset, s, pushed, at_most=longest
                )  # can be made
                remaining, stage, G = new, "replan", snapped
                replans += 1
                continue
            except (PlannerError, ExecutorError) as e:  # go on with the old plan from the measured grasp
                replan_failures.append(str(e))
        if measured:
            remaining = retargeted(remaining, planned, G)
    e_p, e_o = grasp_errors(G, Gd)
    how = "measured by the tag" if measured else "as planned (no tag in view)"
    summary = (
        f"{done} motions ({replans} replans, {corrections} corrections); grasp {how}: "
        f"err_p {100 * e_p:.2f} cm, err_o {e_o:.2f} %"
    )
    if replan_failures:
        summary += f"; {len(replan_failures)} replans failed (last: {replan_failures[-1][:200]})"
    if pushes_on:
        summary += f"; {pushes_on} translations pushed on"
    if offset is not None and offset.lost > 0.001:
        summary += f"; the last push met the object {1000 * offset.lost:.1f} mm later than the cloud said"
    if outliers:
        summary += (
            f"; {outliers} tag measurements more than {100 * s.outlier_m:.1f} cm off the plan not believed"
        )
    message = f"{summary}. {message}".strip()
    return LoopResult(G, measured, done, replans, corrections, False, message, reports, len(remaining))

"""A planner motion becomes a dual-arm push: holder, contact, direction, distance, and phases of tcp poses.

One arm holds the object (the holder); the other closes its fingers and presses the flat outer side
of its finger block on the object (the pusher, the paper's "other gripper" fixture, Sec. V-C: the
pusher's finger side aligned with the motion). The planner's object frame O is the holding tcp frame
at the initial grasp; a grasp G says where the holding tcp is in O (origin midway between g1 and g2,
orientation Q).

- A translation moves the fingertips by t over the object, so the object must move by -t in the
  holder: the pusher presses at the push point pp (outward normal along +t) and moves by -t while the
  holder stays still.
- A rotation phi turns the holder about its grasp line relative to the object: the holder turns by
  phi about its own y axis while the pusher holds the object still at a point off the axis, pressed
  against the way that point would go if it turned with the holder.

Phases: APPROACH (a joint-space transit to a pose `standoff` back from the contact and `lift` back along
the pusher's own approach axis, then straight in to `clearance` from the contact), CONTACT (onto the
surface, `preload` into it), PUSH, RELEASE (back off), RETREAT (back to the standoff, then lifted).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum, StrEnum

import numpy as np

from dmg_executor.exceptions import PushPlanningError
from dmg_perception.shapes import pose
from dmg_planner.cloud import ObjectCloud
from dmg_planner.geometry import axis_angle_matrix, unit
from dmg_planner.graph import motion_cone_ok
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import PAD_FLAT_MIN_F, GripperModel, pad_normal
from dmg_planner.motions import Motion
from dmg_planner.params import DMGParams

FINGER_DEPTH = 0.008  # pad thickness: closed pads' outer faces lie this far from the tcp along +-y [m]
# the holding gripper's pusher_can_reach: the band beside its fingers behind their tips no pusher reaches
REACH = GripperModel.from_config()
# a translation whose start G is this far off the plan's push direction (its fingertips' way to the
# plan's, a measured grasp) is pushed along that way instead, from its own push point
RETARGET_COS = float(np.cos(np.radians(1.0)))
X_AXIS, Z_AXIS = np.eye(3)[0], np.eye(3)[2]


class Phase(StrEnum):
    """Phases of one push, as the ExecutePlan feedback names them."""

    APPROACH = "approach"
    CONTACT = "contact"
    PUSH = "push"
    RELEASE = "release"
    RETREAT = "retreat"


class MotionType(int, Enum):
    """The motion types of dmg_msgs/InHandMotion."""

    ROTATION = 0
    TRANSLATION = 1


@dataclass
class PushSettings:
    """Distances of a push [m, rad] (defaults: slow, short moves near the object)."""

    standoff: float = 0.05  # approach start / retreat end, back from the contact along -direction
    clearance: float = 0.02  # pre-contact pose back from the contact
    preload: float = 0.0005  # how far the contact pose reaches into the surface
    release: float = 0.012  # back-off after the push
    pad_offset: float = 0.006  # the contact lies this far from the fingertip along the pad (towards the palm)
    lift: float = 0.08  # the approach starts (and the retreat ends) this far back along the pusher's z axis
    step: float = 0.004  # Cartesian waypoint spacing near the object (IK per waypoint; in between,
    # the joint-space interpolation stays within microns of the straight line)
    far_step: float = 0.008  # waypoint spacing of the lifts, away from the object
    angle_step: float = np.radians(3.0)  # rotation waypoint spacing
    lever_min: float = 0.025  # a rotation's contact lies at least this far from the grasp line
    lever_max: float = 0.12
    normal_min: float = 0.5  # a rotation's contact normal opposes its push direction at least this well
    rotation_candidates: int = 16  # contacts offered for a rotation, best first (most fail the hand screen)
    # a translation's pressing face lies flat on the cloud at the push point (against its normal there)
    # where the cloud's certainty f there is at least flat_min_f, and square to the push direction (the
    # paper's fixture: the pusher's finger side aligned with the motion) where it is less. A surface
    # seen or known (f = 1) has the right normal, and
    # on a face inclined to the push a square pad would touch with its edge and turn the object; the
    # normal of a reconstructed one (completion's f = 0.5) is often tens of degrees off the true
    # surface's, and a pad laid on it turned the demo's hammer by up to 12 degrees as it slid it
    flat_min_f: float = PAD_FLAT_MIN_F
    # the gripper's numbers (the YuMi's SmartGripper by default; another robot's: for_robot):
    # the pusher's closed pads' outer faces lie finger_depth from its tcp along +-y [m]; reach: the
    # holding gripper's pusher_can_reach
    finger_depth: float = FINGER_DEPTH
    reach: GripperModel = field(default_factory=lambda: REACH)

    @classmethod
    def for_robot(cls, arms, holder: str, pusher: str, **kwargs) -> PushSettings:
        """The settings with a robot's gripper numbers (DualArm.gripper): the pusher's outer faces at
        closed_opening / 2 + finger_depth from its tcp, the holder's GripperModel for the reach."""
        g = arms.gripper(pusher)
        depth = float(g.get("closed_opening", 0.0)) / 2 + float(g["finger_depth"])
        reach = GripperModel.from_config(config=arms.gripper(holder))
        return cls(finger_depth=depth, reach=reach, **kwargs)


@dataclass
class Push:
    """One motion as a push, in the object frame O at the start of the motion.

    Attributes:
        index: the motion's index in the plan.
        type: ROTATION or TRANSLATION.
        contact_O: where the pusher touches the object [m, O].
        direction_O: unit direction the pusher pushes the object in, relative to the holder [O].
        normal_O: the outward normal the pressing face meets at the contact [O]: the cloud's normal
            there, or (translations, PushSettings.flat_min_f) against the push direction.
        distance: how far the object moves in the holder [m] (translations).
        angle: the holder's turn about its grasp line [rad] (rotations).
        before, after: the planned grasps before and after the motion [O].
    """

    index: int
    type: MotionType
    contact_O: np.ndarray
    direction_O: np.ndarray
    normal_O: np.ndarray
    distance: float
    angle: float
    before: Grasp
    after: Grasp
    alternatives: list[Push] = field(default_factory=list)  # other contacts for the same motion

    def __repr__(self) -> str:
        what = (
            f"{1000 * self.distance:.1f} mm"
            if self.type == MotionType.TRANSLATION
            else f"{np.degrees(self.angle):.1f} deg"
        )
        return f"Push({self.index}, {self.type.name.lower()}, {what}, contact {np.round(self.contact_O, 4).tolist()})"


def O_T_tcp(G: Grasp) -> np.ndarray:
    """The holding tcp's pose in the object frame for grasp G (origin midway between the contacts)."""
    return pose((G.g1 + G.g2) / 2, G.R)


def grasp_after(G: Grasp, m: Motion) -> Grasp:
    """The grasp the motion m leads to from G (as the planner's kinematic replay computes it)."""
    if m.type == "rotation":
        return Grasp(G.g1, G.g2, _rotated_q(G, m.angle))
    return Grasp(m.finger1, m.finger2, G.q_wxyz)


def _rotated_q(G: Grasp, angle: float) -> np.ndarray:
    from dmg_planner.geometry import matrix_to_quat

    return matrix_to_quat(axis_angle_matrix(G.line, angle) @ G.R)


def check_reach(
    index: int,
    kind: str,
    c_O: np.ndarray,
    G: Grasp,
    reach: GripperModel = REACH,
    after: Grasp | None = None,
    normal_O: np.ndarray | None = None,
) -> None:
    """PushPlanningError when the contact lies where the pusher cannot get: beside the holding fingers
    behind their tips (the holding gripper's GripperModel.pusher_can_reach, in its tcp frame at G), or,
    for a translation to the grasp `after` pressing a face of normal normal_O, when the pusher's pad
    comes beside them on the way (GripperModel.pusher_can_push)."""
    centre = (G.g1 + G.g2) / 2
    c_H = (np.asarray(c_O, float) - centre) @ G.R
    t_H = np.zeros(3) if after is None else ((after.g1 + after.g2) / 2 - centre) @ G.R
    n_H = np.zeros(3) if normal_O is None else np.asarray(normal_O, float) @ G.R
    if not reach.pusher_can_push(c_H, t_H, n_H, X_AXIS, Z_AXIS):
        end = c_H - t_H
        where = (
            f"the push point lies {1000 * -c_H[2]:.0f} mm behind the holding fingertips and "
            f"{1000 * abs(c_H[0]):.0f} mm beside the grasp plane's centre"
        )
        if reach.pusher_can_reach(c_H, X_AXIS, Z_AXIS):
            where += (
                f", and the push carries it to {1000 * -end[2]:.0f} mm behind and {1000 * abs(end[0]):.0f} mm "
                "beside"
            )
        raise PushPlanningError(
            index,
            "select contact",
            f"({kind}) {where}, inside the holding gripper's reach: no pusher can press there",
        )


def translation_push(
    index: int, m: Motion, G: Grasp, cloud: ObjectCloud | None, s: PushSettings | None = None
) -> Push:
    """The push of a translation: press at the planner's push point along its push direction, the
    pressing face flat on the cloud or square to the push, as the cloud's certainty at the push point
    says (PushSettings.flat_min_f)."""
    s = s or PushSettings()
    t = np.asarray(m.finger1, float) - G.g1
    d = unit(np.asarray(m.push_direction, float))
    c = np.asarray(m.push_point, float)
    after = grasp_after(G, m)
    if cloud is not None and np.linalg.norm(t) > 1e-6 and -unit(t) @ d < RETARGET_COS:
        try:  # G is not where the plan has the motion start (a measured grasp): aim at its fingertips
            return _translation_push(index, -unit(t), _push_point(index, cloud, G, t), t, G, after, cloud, s)
        except PushPlanningError:
            pass  # that push cannot be pressed: the planned one, which ends beside the fingertips
    return _translation_push(index, d, c, t, G, after, cloud, s)


def _push_point(index: int, cloud: ObjectCloud, G: Grasp, t: np.ndarray) -> np.ndarray:
    """The planner's push point of the translation t from G (ObjectCloud.push_point: the ray from the
    grasp centre along t), or PushPlanningError where the ray meets no surface or the surface there
    fails the motion cone test (3) (graph.motion_cone_ok with the default parameters)."""
    pp = cloud.push_point(G.g1[None], G.g2[None], t[None])
    if not motion_cone_ok(cloud, DMGParams(), pp, t[None])[0]:
        raise PushPlanningError(
            index, "select contact", "the retargeted push has no push point that (3) accepts"
        )
    return cloud.points[int(pp[0])].copy()


def _translation_push(
    index: int,
    d: np.ndarray,
    c: np.ndarray,
    t: np.ndarray,
    G: Grasp,
    after: Grasp,
    cloud: ObjectCloud | None,
    s: PushSettings,
) -> Push:
    """The push of translation t from G pressed at c along d, its pad laid as PushSettings.flat_min_f
    says; PushPlanningError where no pusher can press there (check_reach)."""
    n = -d if cloud is None else pad_normal(cloud, cloud.nearest(c[None])[1][0], -d, s.flat_min_f)
    check_reach(index, "translation", c, G, s.reach, after=after, normal_O=n)
    return Push(index, MotionType.TRANSLATION, c, d, n, float(np.linalg.norm(t)), 0.0, G, after)


def rotation_push(index: int, m: Motion, G: Grasp, cloud: ObjectCloud, s: PushSettings) -> Push:
    """The push of a rotation: the cloud point that best blocks the turn, off the grasp line.

    If the object turned with the holder by angle phi about the line u through the grasp centre, a
    point c would move along sign(phi) u x (c - centre); the pusher holds it still by pressing the
    other way, so the push direction is d = -sign(phi) unit(u x r) and c must face the pusher
    (n . d <= -normal_min). Of those points, the one with the longest lever within [lever_min,
    lever_max] and outside the holding gripper's reach (|x| and z of the tcp frame) is chosen.
    """
    u, centre = G.line, (G.g1 + G.g2) / 2
    r = cloud.points - centre
    r_perp = r - (r @ u)[:, None] * u
    lever = np.linalg.norm(r_perp, axis=1)
    d = -np.sign(m.angle) * np.cross(u, r_perp) / np.maximum(lever, 1e-9)[:, None]
    facing = -np.sum(cloud.normals * d, axis=1)
    local = r @ G.R  # in the holding tcp frame: x across the pads, z the approach
    clear_of_holder = s.reach.pusher_can_reach(local, X_AXIS, Z_AXIS)
    ok = (facing >= s.normal_min) & (lever >= s.lever_min) & (lever <= s.lever_max) & clear_of_holder
    if not ok.any():
        raise PushPlanningError(
            index,
            "select contact",
            f"(rotation {np.degrees(m.angle):.1f} deg) no point of the cloud {1000 * s.lever_min:.0f} "
            f"to {1000 * s.lever_max:.0f} mm off the grasp line faces a pusher (|n . d| >= {s.normal_min})",
        )
    score = np.where(ok, lever * facing, -np.inf)
    picks: list[int] = []  # the best few, at least 1 cm apart (the executor tries them in turn)
    left = np.flatnonzero(ok)[np.argsort(-score[ok])]
    while len(left) and len(picks) < s.rotation_candidates:
        picks.append(int(left[0]))
        left = left[np.linalg.norm(cloud.points[left] - cloud.points[left[0]], axis=1) > 0.01]
    after = grasp_after(G, m)
    pushes = [
        Push(
            index, MotionType.ROTATION, cloud.points[k], d[k], cloud.normals[k], 0.0, float(m.angle), G, after
        )
        for k in picks
    ]
    pushes[0].alternatives = pushes[1:]
    return pushes[0]


def pushes_of(
    motions: list[Motion], Gi: Grasp, cloud: ObjectCloud, s: PushSettings | None = None
) -> list[Push]:
    """The pushes of a plan M from the initial grasp Gi, each in the object frame."""
    s = s or PushSettings()
    out, G = [], Gi
    for i, m in enumerate(motions):
        p = rotation_push(i, m, G, cloud, s) if m.type == "rotation" else translation_push(i, m, G, cloud, s)
        out.append(p)
        G = p.after
    return out


def pusher_orientations(face: np.ndarray, down: np.ndarray, n: int = 8) -> list[tuple[np.ndarray, int]]:
    """(R, side) pairs: pusher tcp orientations pressing with the outer face of finger 2 (side +1, the
    tcp's y axis along `face`) or finger 1 (side -1, y against it), the approach z turned about the
    face's normal in n steps; those whose z points most along `down` (from above) come first."""
    ref = down - (down @ face) * face
    ref = unit(ref if np.linalg.norm(ref) > 0.1 else np.cross(face, [1.0, 0.0, 0.0]))
    zs = [axis_angle_matrix(face, 2 * np.pi * k / n) @ ref for k in range(n)]
    zs.sort(key=lambda z: -float(z @ down))
    out = []
    for z in zs:
        for side in (1, -1):
            y = side * face
            out.append((np.c_[np.cross(y, z), y, z], side))
    return out


def _about(world_T_H: np.ndarray, angle: float) -> np.ndarray:
    """The world motion that turns by angle [rad] about the holding tcp's y axis (the grasp line)."""
    A = pose(R=axis_angle_matrix(world_T_H[:3, 1], angle))
    A[:3, 3] = world_T_H[:3, 3] - A[:3, :3] @ world_T_H[:3, 3]
    return A


def _apply(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    return T[:3, :3] @ x + T[:3, 3]


def _line(a: np.ndarray, b: np.ndarray, step: float) -> list[np.ndarray]:
    """Points from a (excluded) to b (included), at most step apart."""
    k = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
    return [a + (b - a) * (i / k) for i in range(1, k + 1)]


def _face_to_tcp(R: np.ndarray, side: int, s: PushSettings) -> np.ndarray:
    """Offset from the contact on the pressing face (outer face of finger 2: side +1, finger 1: -1) to
    the pusher's tcp, in world axes."""
    return -R @ np.array([0.0, side * s.finger_depth, -s.pad_offset])


def phase_targets(
    p: Push,
    world_T_O: np.ndarray,
    R_pusher: np.ndarray,
    side: int,
    pusher: str,
    holder: str,
    s: PushSettings,
    turn_holder: bool = True,
) -> dict[Phase, list[dict[str, np.ndarray]]]:
    """Waypoint targets {side: world_T_tcp} of each phase, for a pusher orientation R_pusher (world)
    whose pressing face lies flat on the surface at the contact (its normal along -normal_O).

    The pad comes in along the surface's outward normal, pushes along the push direction (within
    the motion cone of (3) the rubber pad sticks and carries the object along it; world.HeldObject's
    friction), and leaves along the normal.

    Only the arm that moves has a target (IK keeps the other arm's joints): the pusher, except in a
    rotation's PUSH phase, where the holder turns about its own grasp line (its y axis) by p.angle
    while the pusher stays pressed where it is.
    """
    world_T_H = world_T_O @ O_T_tcp(p.before)
    c = world_T_O[:3, :3] @ p.contact_O + world_T_O[:3, 3]
    d = world_T_O[:3, :3] @ p.direction_O
    n = world_T_O[:3, :3] @ p.normal_O  # the pad comes in and leaves along the surface's normal
    off = _face_to_tcp(R_pusher, side, s)

    def at(x: np.ndarray) -> dict[str, np.ndarray]:
        return {pusher: pose(x + off, R_pusher)}

    far, near, touch = c + s.standoff * n, c + s.clearance * n, c - s.preload * n
    lift = -s.lift * R_pusher[:, 2]  # back along the pusher's own approach axis
    approach = [far + lift] + _line(far + lift, far, s.far_step) + _line(far, near, s.step)
    phases = {Phase.APPROACH: [at(x) for x in approach]}
    phases[Phase.CONTACT] = [at(x) for x in _line(near, touch, s.step)]
    if p.type == MotionType.TRANSLATION:
        end = c + p.distance * d  # the preload counts: the object moves by distance from first touch
        phases[Phase.PUSH] = [at(x) for x in _line(touch, end, s.step)]
    elif turn_holder:  # the holder turns about its grasp line, the pusher holds the object still
        end = touch
        k = max(1, int(np.ceil(abs(p.angle) / s.angle_step)))
        y = np.array([0.0, 1.0, 0.0])
        turn = [world_T_H @ pose(R=axis_angle_matrix(y, p.angle * i / k)) for i in range(1, k + 1)]
        phases[Phase.PUSH] = [{holder: T} for T in turn]
    else:  # the holder stays, the pusher turns the object about the grasp line by -angle (an arc)
        k = max(1, int(np.ceil(abs(p.angle) / s.angle_step)))
        arcs = [_about(world_T_H, -p.angle * i / k) for i in range(1, k + 1)]
        phases[Phase.PUSH] = [{pusher: A @ pose(touch + off, R_pusher)} for A in arcs]
        end, n = _apply(arcs[-1], touch), arcs[-1][:3, :3] @ n
        R_pusher = arcs[-1][:3, :3] @ R_pusher
        off = _face_to_tcp(R_pusher, side, s)
    back = end + s.release * n
    away = back + (s.standoff - s.release) * n
    phases[Phase.RELEASE] = [at(x) for x in _line(end, back, s.step)]
    phases[Phase.RETREAT] = [
        at(x) for x in _line(back, away, s.far_step) + _line(away, away + lift, s.far_step)
    ]
    return phases

"""The object held in one gripper and pushed by the other: kinematic, quasi-static contact and slip.

Frames (docs/ROBOT.md, DESIGN.md):

- H: the holding gripper's tcp. y = grasp line finger 1 -> finger 2, z = approach (palm -> fingertips),
  origin midway between the fingertip contacts, which lie at (0, -+opening/2, 0).
- P: the pusher gripper's tcp, given at every step as H_T_P (the caller's forward kinematics:
  world_T_H^-1 world_T_P).
- mesh: the object's own frame; its pose in the holding gripper is H_T_mesh.
- O: the planner's object frame, the holding tcp at the initial grasp (O_T_mesh = H_T_mesh0).

The model, step by step (`HeldObject.step`, called at the 250 Hz control rate):

1. The pusher's finger pads are boxes in P (`PadGeometry`): x in [-width/2, width/2], y from the inner
   face at +-opening/2 outwards by the pad thickness, z from the fingertip contact (z = 0) towards the
   palm by the pad length. Fingers closer than MERGE_OPENING form one block.
2. Contact is one-sided. The object's surface is sampled once (SAMPLE_DENSITY); a sample inside a
   pad box is pushed out through the face it entered by, found from where it was at the previous step
   (a sample lying on a face and sliding in past its edge is pushed by that face). A sample whose
   surface runs parallel to its face (|n . m| < FACING_MIN: the side of an edge the pad presses) is
   not pushed, so that it does not drag the object sideways. A sample that was inside already (after
   a slip, or at the start) is pushed only while it moves deeper. With no sample to push, the object
   does not move: a pusher never pulls, and its friction, which needs a push, never drags a surface
   the pads only touch.
3. The holding fingers leave the object three freedoms in H: translation in the x-z plane and rotation
   about the grasp line (H's y axis through H's origin), never along y. Their friction is an
   ellipsoidal limit surface: in the scaled unknowns x = (vx, vz, c omega) a contact force f (x-z
   plane) at r moves the object by x = J^T f (up to scale), J the 2x3 contact Jacobian (x-z
   displacement of r per x; y x r = (r_z, 0, -r_x)), and x is the motion of least |x|^2 that makes
   the contact point move as it must. c = `pivot_radius` is the ratio T / F of the torque and the
   force the holding fingers resist; about the radius of their contact patches. Small c: turning
   about the grasp line is easy, so a push off the grasp line turns the object.
   a. Frictionless (mu = 0, or samples on more than one pad face or on both pads): the smallest
      motion that pushes every penetrating sample r_i out along its face's outward normal m_i by its
      depth d_i: m_i . (v + omega y x r_i) >= d_i, a QP in 3 unknowns solved with DAQP (a dual
      active-set solver, `daqp.solve`); infeasible (pads squeezing the object): least squares,
      `blocked`. A push through the grasp line slides the object along m only; a flat face pushed
      flat across the grasp line slides, whatever the pad does along the face.
   b. Coulomb friction at the pads (coefficient `mu`, PAD_FRICTION by default), when all the samples
      lie on one pad face: the usual case. In the x-z plane, m is the face's normal into the object
      and t the tangent; the patch, the samples' extent along the face (h m + s t, s in [s_lo, s_hi]),
      takes one force f anywhere on it (for a flat pad on a flat face that is exact). In turn:
      sticking, the object moves with the pusher (over the share of the sub-step spent in contact) if
      the force that takes lies in the cone (f . m > 0, |f . t| <= mu f . m) and its line crosses the
      patch: Mason's motion cone, Lynch and Mason's stable pushing; sliding flush, the object turns
      with the pusher while the patch slides along t under a force on the cone's edge m + sigma mu t
      whose line crosses the patch; otherwise the patch tilts against the face and acts at one point,
      its centre of pressure r (the depth-weighted centroid: a compliant pad presses in proportion to
      its compression), which sticks (J x = the pusher's displacement at r, f = (J J^T)^-1 J x) if f
      is in the cone, else slides: f = m + sigma mu t, scaled so that m . J x is the depth at r.
      What that motion leaves inside the pads (a patch's edge) is pushed out by the QP of a, so every
      penetrating sample ends outside; with no consistent friction motion, a applies.
   Faces pressed along the grasp line (|xz part of m_i| < GRIP_AXIS_MIN) are resisted by the grip:
   they do not move the object and the step says `blocked`.
4. When a push ends (release: no sample within `contact_margin` of a pad any more, after a contact
   that moved the object), `SlipModel` takes back a share of the motion accumulated since the push
   began (translation and turn), then adds a turn about the holding contacts' normal (the grasp line)
   and noise in x, z and about y. The object gives that back only as far as the pusher's pads let
   it: a spring-back towards a pad still at the surface is blocked by it, and the rest follows, step
   by step, as the pads leave (the largest share of what is left that leaves no sample inside a pad,
   by bisection). Before, the whole slip was applied at once and could carry the object deep into
   pads 0.2 mm away; pushed out again, a held hammer turned 37 degrees the wrong way. A new push
   drops what is left.
5. After every motion, each holding fingertip contact must lie within `drop_tol` of the surface; if
   one does not, the object drops: `held` is False for good and nothing moves it any more.

PAD_FRICTION = 0.7: dry rubber on wood, cardboard and hard plastic, the middle of the 0.6 to 0.8 that
handbook tables of friction coefficients give for these pairs; not measured on the SmartGripper's
pads. Its cone (35 deg) is a little narrower than the planner's tnp = 0.8 (36.9 deg): the steepest
planned pushes slide.

Deviations, labelled: the pad spans z in [-length, 0] (the URDF's pad box reaches 1.7 mm past the
contact); the object's union mesh keeps its inner faces (dmg_perception.shapes), which count as
surface for the drop test; no gravity. Friction is Coulomb's with one coefficient for sticking and
sliding, in the x-z plane about the x-z part of the face's normal (a pad moving along the grasp line
does not use up the cone; the grip takes forces along y); contacts on more than one pad face, or on
both pads, are frictionless (3a), and so is what a friction motion leaves inside (the patch's edge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import daqp
import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

import yumi_description as yd
from dmg_executor.exceptions import ExecutorError
from dmg_perception.render import make_scene
from dmg_perception.shapes import sample_mesh
from dmg_planner.geometry import axis_angle_matrix, matrix_to_quat
from dmg_planner.grasp import Grasp

__all__ = [
    "PAD_FRICTION",
    "HeldObject",
    "PadGeometry",
    "SlipModel",
    "StepResult",
    "WorldError",
    "check_pose",
    "close_gripper",
    "grasp_in_object_frame",
    "planar_motion",
    "planar_parts",
]

PIVOT_RADIUS = 0.01  # [m] c = T / F of the holding grip (torque over force it resists)
PAD_FRICTION = 0.7  # Coulomb coefficient of the pusher's rubber pads on the object (module doc: source)
DROP_TOL = 0.003  # [m] a holding fingertip contact farther than this from the surface: dropped
CONTACT_MARGIN = 2e-4  # [m] a sample this close to a pad touches it; release = none this close
SAMPLE_DENSITY = 1e6  # [1/m^2] surface samples for the contact test: one per mm^2 (spacing ~1 mm) ...
SAMPLE_RANGE = (10000, 40000)  # ... but no fewer and no more than these
# [m] samples are looked up this much beyond a pad's bounding sphere, and kept while it moves less
CANDIDATE_SLACK = 0.003
MERGE_OPENING = 1e-3  # [m] pusher fingers closer than this form one block
MAX_SUBSTEP = 1e-3  # [m] a step moving a pad corner farther than this is split into sub-steps
MAX_SUBSTEP_ANGLE = math.radians(0.5)  # [rad] ... or turning the pusher by more than this
MAX_SUBSTEPS = 500
GRIP_AXIS_MIN = 0.2  # |xz part| of a face normal below which the face presses along the grasp line
ENTRY_TOL = 1e-5  # [m] a sample this close inside a face at the previous step still enters through it
MIN_MOTION = 1e-9  # [m] per sub-step: slower relative motion is rounding, not entering
# |surface normal . face normal| below which a sample (on a side parallel to its face) is not pushed
FACING_MIN = 0.1
REST_MIN = 1e-12  # [m] a sample left less than this inside by the Coulomb contact's motion is out
DEEPER = 0.25  # an inside sample is pushed when it moves into its nearest face by this share of its motion
CLOSE_RAYS = (5, 12)  # rays across a pad's width (x) and along its length (z) when closing on the object
CLOSE_FAR = 1.0  # m: the closing check's rays start this far beyond a finger, outside any object held here

_FACE_NORMALS = np.vstack([-np.eye(3), np.eye(3)])  # box faces 0-2: low x, y, z; 3-5: high x, y, z
_Y = np.array([0.0, 1.0, 0.0])


class WorldError(ExecutorError, ValueError):
    """Bad input to the simulated world: a non-finite or non-rigid pose, an empty mesh, a bad parameter."""


def check_pose(T, name: str) -> np.ndarray:
    """T as a float 4x4 rigid transform; WorldError unless finite, orthonormal (1e-6) and right-handed."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise WorldError(f"{name} must be a finite 4x4 pose, got shape {T.shape} with values {T.tolist()}")
    R = T[:3, :3]
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if off > 1e-6 or np.linalg.det(R) < 0 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-12:
        raise WorldError(f"{name} is not a rigid transform (rotation off orthonormal by {off:.2e})")
    return T


def _number(x, name: str, lo: float = 0.0, strict: bool = False, unit: str = "m") -> float:
    """x as a finite float >= lo (> lo when strict); WorldError otherwise."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise WorldError(f"{name} must be a number [{unit}], got {x!r}") from None
    if not math.isfinite(v) or v < lo or (strict and v == lo):
        raise WorldError(f"{name} must be finite and {'>' if strict else '>='} {lo} {unit}, got {v}")
    return v


def _apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Points p (N, 3) mapped by the 4x4 transform T."""
    return p @ T[:3, :3].T + T[:3, 3]


def _inv(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def planar_motion(vx: float, vz: float, angle: float) -> np.ndarray:
    """The 4x4 motion in H: turn by `angle` [rad] about H's y axis (through H's origin), then move by (vx, 0, vz) [m]."""
    M = np.eye(4)
    M[:3, :3] = axis_angle_matrix(_Y, angle)
    M[0, 3], M[2, 3] = vx, vz
    return M


def planar_parts(M: np.ndarray) -> tuple[float, float, float]:
    """(vx [m], vz [m], angle [rad]) of a motion `planar_motion` made (the inverse of it)."""
    return float(M[0, 3]), float(M[2, 3]), float(math.atan2(M[0, 2], M[0, 0]))


@dataclass(frozen=True)
class PadGeometry:
    """A gripper's finger pads as boxes in its tcp frame (docs/ROBOT.md; robots/yumi/config/gripper.yaml).

    Attributes:
        width: pad extent along x of the tcp frame [m].
        thickness: pad extent along y, outwards of its inner face [m].
        length: pad extent along -z, from the fingertip contact towards the palm [m].
    """

    width: float
    thickness: float
    length: float

    def __post_init__(self):
        for name in ("width", "thickness", "length"):
            _number(getattr(self, name), f"pad {name}", strict=True)

    @classmethod
    def from_config(cls, config: dict | None = None) -> PadGeometry:
        """The SmartGripper's pads: finger_width, finger_depth, fingertip_to_palm of gripper.yaml."""
        c = yd.load_config("gripper") if config is None else config
        return cls(float(c["finger_width"]), float(c["finger_depth"]), float(c["fingertip_to_palm"]))

    def boxes(self, opening: float) -> tuple[np.ndarray, np.ndarray]:
        """Low and high corners (n, 3) [m, tcp frame] of the pads at `opening` [m]; one block when closed."""
        w, t, L, h = self.width / 2, self.thickness, self.length, opening / 2
        if opening < MERGE_OPENING:
            return np.array([[-w, -h - t, -L]]), np.array([[w, h + t, 0.0]])
        return np.array([[-w, -h - t, -L], [-w, h, -L]]), np.array([[w, -h, 0.0], [w, h + t, 0.0]])


@dataclass(frozen=True)
class SlipModel:
    """What a push loses, drawn at each release from a generator seeded with `seed`.

    Attributes:
        share_min, share_max: bounds of the share of the push's motion (translation and turn) taken
            back at release, drawn uniformly per push [1, in [0, 1)].
        turn_std: std of a turn about the holding contacts' normal (the grasp line) at release [rad].
        noise_std_m: std of a translation noise along x and z of H at release [m].
        noise_std_rad: std of a turn noise about y of H at release [rad].
        seed: seed of the generator.
    """

    share_min: float = 0.0
    share_max: float = 0.1
    turn_std: float = math.radians(1.0)
    noise_std_m: float = 0.5e-3
    noise_std_rad: float = math.radians(0.5)
    seed: int = 0

    def __post_init__(self):
        lo = _number(self.share_min, "share_min", unit="1")
        hi = _number(self.share_max, "share_max", unit="1")
        if not lo <= hi < 1.0:
            raise WorldError(f"slip shares must satisfy 0 <= share_min <= share_max < 1, got {lo}, {hi}")
        _number(self.turn_std, "turn_std", unit="rad")
        _number(self.noise_std_m, "noise_std_m")
        _number(self.noise_std_rad, "noise_std_rad", unit="rad")

    @classmethod
    def exact(cls, seed: int = 0) -> SlipModel:
        """No slip, no noise: the sim is exact."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, seed)

    def release(self, rng: np.random.Generator, D: np.ndarray) -> np.ndarray:
        """The motion S (4x4, in H) the object makes at release after a push that moved it by D.

        Args:
            rng: the generator (5 numbers are drawn whatever the settings, so runs stay in step).
            D: the push's motion in H: H_T_mesh(release) = D @ H_T_mesh(push start).

        Returns:
            S with H_T_mesh(after) = S @ H_T_mesh(release): (1 - share) of D kept, a turn and noise added.
        """
        share = rng.uniform(self.share_min, self.share_max)
        turn = rng.normal(0.0, self.turn_std) + rng.normal(0.0, self.noise_std_rad)
        nx, nz = rng.normal(0.0, self.noise_std_m, size=2)
        vx, vz, angle = planar_parts(D)
        kept = planar_motion((1 - share) * vx, (1 - share) * vz, (1 - share) * angle)
        return planar_motion(nx, nz, turn) @ kept @ _inv(D)


@dataclass(frozen=True)
class StepResult:
    """What one `HeldObject.step` did.

    Attributes:
        in_contact: some surface sample lies within the contact margin of a pusher pad (after the step).
        depth: deepest penetration of a pad into the object before it was pushed out [m].
        motion: the object's motion in H this step, slip included: H_T_mesh(after) = motion @ H_T_mesh(before).
        released: a push (a contact that moved the object) ended at this step; the slip model ran.
        dropped: the object dropped at this step.
        held: the object is still held after the step.
        blocked: some penetration could not be undone within the grip's freedom (a pad pressing along the
            grasp line, or pads squeezing the object from opposite sides).
        normal: mean outward surface normal of the object at the penetrating samples, in H (zeros if none).
    """

    in_contact: bool
    depth: float
    motion: np.ndarray
    released: bool
    dropped: bool
    held: bool
    blocked: bool
    normal: np.ndarray

    @property
    def translation(self) -> np.ndarray:
        """Translation part of `motion` [m, H] (its y entry is always 0)."""
        return self.motion[:3, 3].copy()

    @property
    def angle(self) -> float:
        """Turn of `motion` about H's y axis [rad]."""
        return planar_parts(self.motion)[2]


@dataclass
class _Contacts:
    """Penetrating samples of one sub-step: indices, face outward normals (P frame), depths [m], faces.

    face: 6 k + f for face f (_FACE_NORMALS) of pad box k; the samples of one patch share it.
    """

    idx: np.ndarray
    m_P: np.ndarray
    depth: np.ndarray
    touching: bool
    face: np.ndarray


def _entry_faces(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Face each inside sample entered by, its depth [m] behind it, and which samples to push.

    p0, p1: the samples at the previous and this (sub-)step, box frame (N, 3); p1 inside [lo, hi].
    A sample that lay on a face's plane (within ENTRY_TOL: in contact with it) and moves into it is
    pushed by that face, even when it slides in past an edge (the face presses, the sample slides
    along it); otherwise the entry face is the last face crossed on the way from p0 to p1 (slab
    test). A sample that was inside already gets its nearest face and is pushed only while it moves
    into it (DEEPER).
    """
    dp = p1 - p0
    on_lo, on_hi = np.abs(p0 - lo) < ENTRY_TOL, np.abs(p0 - hi) < ENTRY_TOL
    into_lo, into_hi = dp > MIN_MOTION, dp < -MIN_MOTION
    press = np.hstack([np.where(on_lo & into_lo, dp, -np.inf), np.where(on_hi & into_hi, -dp, -np.inf)])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo = np.where((p0 < lo + ENTRY_TOL) & into_lo, (lo - p0) / dp, -np.inf)
        t_hi = np.where((p0 > hi - ENTRY_TOL) & into_hi, (hi - p0) / dp, -np.inf)
    t = np.hstack([t_lo, t_hi])
    depths = np.hstack([p1 - lo, hi - p1])
    pressed, entered = np.isfinite(press).any(axis=1), np.isfinite(t).any(axis=1)
    face = np.where(pressed, press.argmax(axis=1), np.where(entered, t.argmax(axis=1), depths.argmin(axis=1)))
    into = -np.einsum("ij,ij->i", dp, _FACE_NORMALS[face])
    push = entered | (into > DEEPER * np.linalg.norm(dp, axis=1))
    return face[push], depths[np.arange(len(face)), face][push], push


def _min_push(A: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, bool]:
    """The smallest scaled twist u (|u|^2) with A u >= d (DAQP), and whether that is infeasible.

    Infeasible (pads squeezing the object from opposite sides): the least-squares u of A u = d.
    """
    u, _, exitflag, _ = daqp.solve(
        np.eye(3), np.zeros(3), A, np.full(len(d), 1e30), np.ascontiguousarray(d, dtype=float)
    )
    if exitflag not in (1, 2):
        return np.linalg.lstsq(A, d, rcond=None)[0], True
    return u, False


def _contact_jacobian(r: np.ndarray, c: float) -> np.ndarray:
    """J (2x3): the x-z displacement [m] of the object's point r = (x, z) [m, H] per scaled twist (vx, vz, c omega)."""
    return np.array([[1.0, 0.0, r[1] / c], [0.0, 1.0, -r[0] / c]])


@dataclass(frozen=True)
class _Patch:
    """The penetrating samples of one pad face over one sub-step, in the x-z plane of H.

    Attributes:
        r: contact point (x, z) [m]: the samples' depth-weighted centroid (the point minimising their
            depth-weighted squared spread).
        m: unit normal into the object (x, z): the face's outward normal's x-z part, normalised.
        t: unit tangent (-m_z, m_x).
        h: r . m [m]; the patch lies along the line h m + s t, s in [s_lo, s_hi] [m].
        s_lo, s_hi: the samples' extent along t [m].
        depth: the displacement along m at r that undoes the penetration [m] (depth-weighted mean).
        delta: the pusher's displacement at r over the sub-step (x, z) [m].
        share: the share of the sub-step spent in contact: the deepest sample's depth / (delta . m),
            within [0, 1]; 0 when the pusher does not move into the face at r.
        X: the pusher's planar motion over that share, as a scaled twist (vx, vz, c omega) [m].
        deepest: the deepest sample (x, z) [m], where the patch touches when it tilts against the face.
        depth_max: the displacement along m at `deepest` that undoes its penetration [m].
        delta_deepest: the pusher's displacement at `deepest` over the sub-step (x, z) [m].
    """

    r: np.ndarray
    m: np.ndarray
    t: np.ndarray
    h: float
    s_lo: float
    s_hi: float
    depth: float
    delta: np.ndarray
    share: float
    X: np.ndarray
    deepest: np.ndarray
    depth_max: float
    delta_deepest: np.ndarray


def _patch(r: np.ndarray, m: np.ndarray, depth: np.ndarray, D: np.ndarray, c: float) -> _Patch:
    """The patch of the samples r (N, 3) [m, H] behind a face with outward normal m (H) by depth (N,) [m].

    D: the pusher's motion over the sub-step in H (4x4: H_T_P H_T_P0^-1); c: pivot radius [m]. The
    depths grow by 1 / |m_xz| to be undone along the x-z normal.
    """
    n = float(np.hypot(m[0], m[2]))
    m2 = np.array([m[0], m[2]]) / n
    t = np.array([-m2[1], m2[0]])
    dn = depth / n
    w = dn / dn.sum()
    k = int(np.argmax(dn))  # the deepest sample
    at = np.stack([w @ r, r[k]])  # the depth-weighted centre r3 and the deepest sample
    delta, delta_k = (at - _apply(_inv(D), at))[:, [0, 2]]  # the pusher's displacement there [m, H]
    r2, d_c, into = at[0, [0, 2]], float(w @ dn), float(delta @ m2)
    # contact began when the deepest sample touched: the pad carries the object from then on (the
    # depth-weighted mean, less than the deepest where the pad meets the face a little tilted, left a
    # third of a slanted push's travel along the face behind at every sub-step)
    share = min(1.0, float(dn[k]) / into) if into > MIN_MOTION else 0.0
    omega = math.atan2(D[0, 2] - D[2, 0], D[0, 0] + D[2, 2])  # the pusher's turn about y [rad]
    X = share * np.array([delta[0] - omega * r2[1], delta[1] + omega * r2[0], c * omega])
    s_i = r[:, [0, 2]] @ t
    return _Patch(
        r2, m2, t, float(r2 @ m2), float(s_i.min()), float(s_i.max()), d_c, delta, share, X,
        r[k, [0, 2]], float(dn[k]), delta_k,
    )  # fmt: skip


def _patch_twist(p: _Patch, mu: float, c: float) -> np.ndarray | None:
    """The scaled twist (vx, vz, c omega) of a flat patch with Coulomb friction; None if none is consistent.

    The patch acts as one contact force f anywhere on its segment (h m + s t, s in [s_lo, s_hi]); the
    twist is J^T f (J = `_contact_jacobian` at that point: the grip's ellipsoidal limit surface).
    1. Sticking: the object follows the pusher (u = p.X); f = (u_x, u_z) must satisfy f . m > 0,
       |f . t| <= mu f . m, and its line must cross the patch: s = (c u_3 + h f . t) / f . m in range.
    2. Sliding flush: the object turns with the pusher (u_3 = X_3) and the patch slides along t, f on
       the cone's edge m + sigma mu t (sigma: the side sticking needed) scaled so that the object
       moves by `depth` along m at r; its line must cross the patch, the object lag the pusher.
    3. Otherwise the patch tilts against the face: one point contact at its deepest sample, pushed
       out by its depth (`_coulomb_twist`). (At the depth-weighted centre by the mean depth, the
       rest was pushed out without friction: a push along the normal that turned a face met off
       the pivot's foot further every sub-step, 5.8 degrees over a push 25 degrees off its normal.)
    """
    f = p.X[:2]
    fn, ft = float(f @ p.m), float(f @ p.t)
    if fn > 0 and abs(ft) <= mu * fn and p.s_lo <= (c * p.X[2] + p.h * ft) / fn <= p.s_hi:
        return p.X.copy()
    sigma = 1.0 if ft >= 0 else -1.0
    alpha = p.depth - p.X[2] * float(p.r @ p.t) / c  # f . m: so that m . (v + omega y x r) = depth
    if fn > 0 and alpha > 0:
        s = p.h * sigma * mu + c * p.X[2] / alpha
        # the object's displacement along t at r, less the pusher's [m]
        slip = alpha * sigma * mu - p.X[2] * p.h / c - p.share * float(p.delta @ p.t)
        if p.s_lo <= s <= p.s_hi and sigma * slip <= 0:
            return np.array([*(alpha * (p.m + sigma * mu * p.t)), p.X[2]])
    return _coulomb_twist(p.deepest, p.m, p.depth_max, p.delta_deepest, mu, c)


def _coulomb_twist(
    r: np.ndarray, m: np.ndarray, depth: float, delta: np.ndarray, mu: float, c: float
) -> np.ndarray | None:
    """The scaled twist (vx, vz, c omega) of a point contact with Coulomb friction; None if none is consistent.

    Args:
        r: the contact point (x, z) [m, H].
        m: unit normal into the object (x, z); t = (-m_z, m_x) is the tangent.
        depth: the displacement along m that undoes the penetration [m].
        delta: the pusher's displacement at r over the sub-step (x, z) [m, H].
        mu: friction coefficient (> 0); c: pivot radius [m].

    The twist is J^T f for the contact force f (the grip's ellipsoidal limit surface in the scaled
    unknowns), J = `_contact_jacobian`. Sticking: J u = depth m + s (delta . t) t, with s the share of
    the sub-step spent in contact (depth / (delta . m), within [0, 1]); it holds if f . m > 0 and
    |f . t| <= mu f . m. Otherwise the contact slides: f on the cone's edge m + sigma mu t, scaled so
    that m . J u = depth, with sigma such that the object lags the pusher along sigma t.
    """
    t = np.array([-m[1], m[0]])
    dn, dt = float(delta @ m), float(delta @ t)
    share = min(1.0, depth / dn) if dn > MIN_MOTION else 0.0
    J = _contact_jacobian(r, c)
    G = J @ J.T  # the contact's compliance in the grip: J u = G f
    f = np.linalg.solve(G, depth * m + share * dt * t)
    fn, ft = float(f @ m), float(f @ t)
    if fn > 0 and abs(ft) <= mu * fn:
        return J.T @ f
    side = 1.0 if ft >= 0 else -1.0
    for sigma in (side, -side):
        Gf = G @ (m + sigma * mu * t)
        if Gf @ m <= 0:
            continue
        alpha = depth / float(Gf @ m)
        if sigma * (alpha * float(Gf @ t) - share * dt) <= 0:  # the object lags the pusher
            return alpha * (J.T @ (m + sigma * mu * t))
    return None


def close_gripper(
    scene: o3d.t.geometry.RaycastingScene, H_T_mesh: np.ndarray, pads: PadGeometry, opening_max: float
) -> tuple[float, np.ndarray]:
    """Close a gripper from `opening_max` until its pads meet the object (rays along the grasp line).

    Both fingers move together (mimic); the object slides along y until both pads touch it, as a
    closing parallel gripper centres what it grasps.

    Args:
        scene: ray casting scene of the object's mesh, mesh frame.
        H_T_mesh: the object's pose in the gripper's tcp frame H (4x4).
        pads: the gripper's pads.
        opening_max: opening the fingers close from [m].

    Returns:
        (opening [m] at which both pads touch, H_T_mesh with the object centred between them).

    Raises:
        WorldError: a pad meets nothing, starts inside the object, or the object does not fit.
    """
    H_T_mesh = check_pose(H_T_mesh, "H_T_mesh")
    opening_max = _number(opening_max, "opening_max", strict=True)
    x, z = np.meshgrid(
        np.linspace(-pads.width / 2, pads.width / 2, CLOSE_RAYS[0]),
        np.linspace(-pads.length, 0, CLOSE_RAYS[1]),
    )
    grid = np.c_[x.ravel(), np.zeros(x.size), z.ravel()]
    mesh_T_H = _inv(H_T_mesh)
    travel = []
    for finger, sign in ((1, -1.0), (2, 1.0)):
        dirs = np.broadcast_to(mesh_T_H[:3, :3] @ [0.0, -sign, 0.0], grid.shape)
        # from outside everything first: the first surface met there is the outer one, where a ray from
        # the finger could meet a union's inner face first (a rounded box's core) and take it for the
        # surface of an object wider than the fingers open
        far = _apply(mesh_T_H, grid + [0.0, sign * (opening_max / 2 + CLOSE_FAR), 0.0])
        t_out = scene.cast_rays(o3d.core.Tensor(np.c_[far, dirs].astype(np.float32)))["t_hit"].numpy()
        if np.isfinite(t_out).any() and t_out.min() < CLOSE_FAR:
            width = 2 * (opening_max / 2 + CLOSE_FAR - float(t_out.min()))
            raise WorldError(
                f"finger {finger} starts inside the object: it is wider than {1000 * opening_max:.1f} mm at the grasp"
                f" (about {1000 * width:.1f} mm across the finger's side)"
            )
        origins = _apply(mesh_T_H, grid + [0.0, sign * opening_max / 2, 0.0])
        t = scene.cast_rays(o3d.core.Tensor(np.c_[origins, dirs].astype(np.float32)))["t_hit"].numpy()
        k = int(np.argmin(t))
        if not np.isfinite(t[k]) or t[k] > opening_max:
            raise WorldError(
                f"finger {finger} closing from {500 * opening_max:.1f} mm meets nothing: the object is not between the fingers"
            )
        travel.append(float(t[k]))
    opening = opening_max - sum(travel)
    if opening <= 0:
        raise WorldError(
            f"the pads meet the object {1000 * sum(travel):.1f} mm in, more than the {1000 * opening_max:.1f} mm opening"
        )
    centre = (travel[0] - travel[1]) / 2  # y [m, H] midway between the two surfaces the pads meet
    return opening, _shift_y(-centre) @ H_T_mesh


def _shift_y(dy: float) -> np.ndarray:
    T = np.eye(4)
    T[1, 3] = dy
    return T


def _substeps(H_T_P0: np.ndarray, H_T_P1: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """Pusher poses from H_T_P0 (excluded) to H_T_P1, each moving the pads by at most MAX_SUBSTEP / _ANGLE.

    The motion D = H_T_P1 H_T_P0^-1 (in H) is interpolated as a turn about its axis through H's origin
    and a straight translation, so a pusher turning about the grasp line follows its arc.
    """
    D = H_T_P1 @ _inv(H_T_P0)
    angle = math.acos(float(np.clip((np.trace(D[:3, :3]) - 1) / 2, -1.0, 1.0)))
    corners = np.array(
        [
            [a, b, c]
            for a in (lo[:, 0].min(), hi[:, 0].max())
            for b in (lo[:, 1].min(), hi[:, 1].max())
            for c in (lo[:, 2].min(), hi[:, 2].max())
        ]
    )
    c0 = _apply(H_T_P0, corners)
    move = float(np.linalg.norm(_apply(D, c0) - c0, axis=1).max())
    n = min(MAX_SUBSTEPS, max(1, math.ceil(move / MAX_SUBSTEP), math.ceil(angle / MAX_SUBSTEP_ANGLE)))
    if n == 1:
        return [H_T_P1]
    rotvec = Rotation.from_matrix(D[:3, :3]).as_rotvec()
    out = []
    for k in range(1, n):
        Ds = np.eye(4)
        if angle > 0:
            Ds[:3, :3] = axis_angle_matrix(rotvec, angle * k / n)
        Ds[:3, 3] = D[:3, 3] * k / n
        out.append(Ds @ H_T_P0)
    return [*out, H_T_P1]


@dataclass(eq=False)
class HeldObject:
    """The object held in one gripper (tcp frame H) and pushed by the other's pads.

    Attributes:
        mesh: the object's true surface, mesh frame [m].
        H_T_mesh: the object's pose in the holding tcp (4x4); `step` updates it.
        opening: distance between the holding fingertip contacts [m].
        pads: the pusher's finger pads (`PadGeometry.from_config()` for the SmartGripper).
        slip: what each push loses at release (`SlipModel.exact()`: nothing).
        pivot_radius: c [m]: the metric vx^2 + vz^2 + (c omega)^2 of the smallest motion (module doc).
        mu: Coulomb friction coefficient of the pusher's pads on the object [1, >= 0]; 0: frictionless,
            the model before friction (module doc, item 3).
        drop_tol: a holding fingertip contact farther than this from the surface drops the object [m].
        contact_margin: a sample this close to a pad touches it; release is when none does [m].
        n_points: number of surface samples for the contact test; None: SAMPLE_DENSITY x the mesh's
            area, within SAMPLE_RANGE.
        held: whether the holding fingers still hold it; False for good once it dropped.
        holder_pads: the holding gripper's pads, where they differ from the pusher's (another robot's
            grippers; None: the same as `pads`, as on the YuMi); close_on closes them on the object.
    """

    mesh: o3d.geometry.TriangleMesh
    H_T_mesh: np.ndarray
    opening: float
    pads: PadGeometry
    slip: SlipModel = field(default_factory=SlipModel)
    pivot_radius: float = PIVOT_RADIUS
    mu: float = PAD_FRICTION
    drop_tol: float = DROP_TOL
    contact_margin: float = CONTACT_MARGIN
    n_points: int | None = None
    held: bool = True
    holder_pads: PadGeometry | None = None

    def __post_init__(self):
        if not isinstance(self.mesh, o3d.geometry.TriangleMesh) or len(self.mesh.triangles) == 0:
            raise WorldError("the object's mesh must be an open3d TriangleMesh with triangles; it has none")
        self.H_T_mesh = check_pose(self.H_T_mesh, "H_T_mesh")
        self.opening = _number(self.opening, "opening")
        self.pivot_radius = _number(self.pivot_radius, "pivot_radius", strict=True)
        self.mu = _number(self.mu, "mu", unit="1")
        self.drop_tol = _number(self.drop_tol, "drop_tol", strict=True)
        self.contact_margin = _number(self.contact_margin, "contact_margin")
        if self.n_points is None:
            self.n_points = int(np.clip(round(self.mesh.get_surface_area() * SAMPLE_DENSITY), *SAMPLE_RANGE))
        if int(self.n_points) < 100:
            raise WorldError(f"n_points must be at least 100 surface samples, got {self.n_points}")
        self.points, self.normals = sample_mesh(self.mesh, int(self.n_points), rng=0)
        self._tree = cKDTree(self.points)
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}  # pad -> (centre, samples, radius)
        self._scene = make_scene([self.mesh])
        self._rng = np.random.default_rng(self.slip.seed)
        self._H_T_P_prev: np.ndarray | None = None  # the pusher at the previous step
        self._H_T_mesh_start: np.ndarray | None = None  # the object when the current push began
        self._give: np.ndarray | None = None  # the release's slip still to give back (4x4 in H; item 4)
        self._touching = False
        if self.held and self.finger_gaps().max() > self.drop_tol:
            gaps = ", ".join(f"{1000 * g:.1f}" for g in self.finger_gaps())
            raise WorldError(
                f"the holding fingertip contacts are {gaps} mm from the object's surface (at most {1000 * self.drop_tol:.1f} mm): it is not held"
            )

    @classmethod
    def from_config(
        cls,
        mesh,
        H_T_mesh,
        opening: float | None = None,
        config: dict | None = None,
        pusher_config: dict | None = None,
        **kwargs,
    ) -> HeldObject:
        """The object held by a SmartGripper (gripper.yaml; or the holding gripper of `config`, pushed
        by the pads of `pusher_config`, default the same); opening None: the gripper closes on it from
        fully open (closed_opening, 0 if absent, + 2 x stroke_per_finger)."""
        c = yd.load_config("gripper") if config is None else config
        pads = PadGeometry.from_config(c if pusher_config is None else pusher_config)
        if pusher_config is not None:
            kwargs = {"holder_pads": PadGeometry.from_config(c), **kwargs}
        if opening is not None:
            return cls(mesh, H_T_mesh, opening, pads, **kwargs)
        widest = float(c.get("closed_opening", 0.0)) + 2 * float(c["stroke_per_finger"])
        obj = cls(mesh, H_T_mesh, widest, pads, **{**kwargs, "held": False})
        obj.close_on(widest)
        return obj

    def __repr__(self) -> str:
        t = 1000 * self.H_T_mesh[:3, 3]
        return f"HeldObject(held={self.held}, opening={1000 * self.opening:.1f} mm, H_T_mesh t=({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm, {len(self.points)} samples)"

    def close_on(self, opening_max: float) -> float:
        """Close the holding gripper from `opening_max` [m] on the object (see `close_gripper`); the opening [m].

        Sets `opening`, centres the object between the pads along y and holds it again.

        Raises:
            WorldError: the pads miss the object, or meet it away from the fingertip contacts.
        """
        pads = self.pads if self.holder_pads is None else self.holder_pads
        self.opening, self.H_T_mesh = close_gripper(self._scene, self.H_T_mesh, pads, opening_max)
        gaps = self.finger_gaps()
        if gaps.max() > self.drop_tol:
            raise WorldError(
                f"the pads meet the object away from the fingertip contacts ({1000 * gaps.max():.1f} mm off its surface): it would not be held"
            )
        self.held, self._H_T_mesh_start, self._touching = True, None, False
        return self.opening

    def finger_gaps(self) -> np.ndarray:
        """Distances [m] of the holding fingertip contacts (0, -+opening/2, 0) in H from the object's surface."""
        H_c = np.array([[0.0, -self.opening / 2, 0.0], [0.0, self.opening / 2, 0.0]])
        mesh_c = _apply(_inv(self.H_T_mesh), H_c).astype(np.float32)
        return self._scene.compute_distance(o3d.core.Tensor(mesh_c), nthreads=1).numpy().astype(float)

    def step(self, H_T_P: np.ndarray, pusher_opening: float = 0.0) -> StepResult:
        """One control step: the pusher's tcp is now at H_T_P (4x4, in H) with its fingers `pusher_opening` [m] apart.

        Returns:
            What happened (`StepResult`); `H_T_mesh` and `held` are updated.

        Raises:
            WorldError: H_T_P not a finite rigid pose, or a negative or non-finite opening.
        """
        H_T_P = check_pose(H_T_P, "H_T_P")
        lo, hi = self.pads.boxes(_number(pusher_opening, "pusher_opening"))
        before, was_held = self.H_T_mesh.copy(), self.held
        prev = H_T_P if self._H_T_P_prev is None else self._H_T_P_prev
        self._H_T_P_prev = H_T_P
        if not self.held:
            return StepResult(False, 0.0, np.eye(4), False, False, False, False, np.zeros(3))
        depth, blocked, normals, touching = 0.0, False, [], False
        for H_T_Ps in _substeps(prev, H_T_P, lo, hi):
            c = self._contacts(_inv(H_T_Ps) @ self.H_T_mesh, _inv(prev) @ self.H_T_mesh, lo, hi)
            if len(c.idx):
                depth = max(depth, float(c.depth.max()))
                blocked |= self._push(c, H_T_Ps, prev)
                normals.append(self.normals[c.idx].sum(axis=0))
            prev, touching = H_T_Ps, c.touching
            if not self.held:
                break
        released = self._touching and not touching and self._H_T_mesh_start is not None and self.held
        self._touching = touching
        if normals:  # pushed at this step: a slip still to give back is overtaken
            self._give = None
        if released:
            self._release()
        if self._give is not None and self.held:
            self._give_back(H_T_P, lo, hi)
        if not self.held:
            self._H_T_mesh_start = None
        n = self.H_T_mesh[:3, :3] @ np.sum(normals, axis=0) if normals else np.zeros(3)
        n = n / np.linalg.norm(n) if np.linalg.norm(n) > 0 else n
        motion = self.H_T_mesh @ _inv(before)
        return StepResult(
            touching, depth, motion, released, was_held and not self.held, self.held, blocked, n
        )

    def _contacts(
        self, P_T_mesh: np.ndarray, P0_T_mesh: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> _Contacts:
        """The samples to push out of the pads (box frame P) and whether any touches a pad.

        P_T_mesh: the object in the pusher's frame now; P0_T_mesh: at the previous (sub-)step.
        """
        margin = self.contact_margin
        idx_all, m_all, d_all, f_all, touching = [], [], [], [], False
        for k, a, b, idx, p1 in self._near_pads(P_T_mesh, lo, hi):
            q = np.maximum(a - p1, p1 - b)
            out = np.maximum(np.maximum(q[:, 0], q[:, 1]), q[:, 2])  # > 0 outside the box, < 0 inside [m]
            touching |= bool(out.min() < margin)
            inside = out < 0
            if not inside.any():
                continue
            idx, p1 = idx[inside], p1[inside]
            face, depth, push = _entry_faces(_apply(P0_T_mesh, self.points[idx]), p1, a, b)
            idx, m = idx[push], _FACE_NORMALS[face]
            facing = np.abs(np.einsum("ij,ij->i", self.normals[idx] @ P_T_mesh[:3, :3].T, m)) >= FACING_MIN
            idx_all.append(idx[facing])
            m_all.append(m[facing])
            d_all.append(depth[facing])
            f_all.append(6 * k + face[facing])
        if not idx_all:
            empty = np.zeros(0, np.int64)
            return _Contacts(empty, np.zeros((0, 3)), np.zeros(0), touching, empty)
        cat = np.concatenate
        return _Contacts(cat(idx_all), cat(m_all), cat(d_all), touching, cat(f_all))

    def _near_pads(self, P_T_mesh: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        """(k, a, b, idx, p1) for each pad box k (corners a, b, box frame P) with candidate samples near it
        (`_candidates`): their indices and their positions in P with the object at P_T_mesh."""
        mesh_T_P = _inv(P_T_mesh)
        for k, (a, b) in enumerate(zip(lo, hi, strict=True)):
            centre = mesh_T_P[:3, :3] @ ((a + b) / 2) + mesh_T_P[:3, 3]
            idx = self._candidates(k, centre, float(np.linalg.norm(b - a) / 2 + self.contact_margin))
            if idx.size:
                yield k, a, b, idx, _apply(P_T_mesh, self.points[idx])

    def _inside_pads(self, P_T_mesh: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Whether some surface sample lies inside a pad box with the object at P_T_mesh (box frame P)."""
        return any(
            np.any(np.all((p1 > a) & (p1 < b), axis=1))
            for _, a, b, _, p1 in self._near_pads(P_T_mesh, lo, hi)
        )

    def _candidates(self, k: int, centre: np.ndarray, radius: float) -> np.ndarray:
        """Indices of the samples within `radius` [m] of pad box k's centre (mesh frame), and a few more.

        The query (radius + CANDIDATE_SLACK) is kept while the centre stays within the slack of where it
        was made: during a push the pad barely moves relative to the object.
        """
        cached = self._cache.get(k)
        if cached is None or cached[2] != radius or np.linalg.norm(centre - cached[0]) > CANDIDATE_SLACK:
            near = self._tree.query_ball_point(centre, radius + CANDIDATE_SLACK, return_sorted=False)
            cached = self._cache[k] = (centre, np.asarray(near, dtype=np.int64), radius)
        return cached[1]

    def _push(self, c: _Contacts, H_T_P: np.ndarray, H_T_P0: np.ndarray) -> bool:
        """Move the object out of the pads (at H_T_P, coming from H_T_P0) by the samples c; True if blocked.

        One patch on one face with mu > 0: the patch's Coulomb contact (`_patch_twist`), then the
        smallest motion that pushes out what it left inside. Otherwise (several faces, mu = 0, or no
        consistent Coulomb motion): the smallest motion that pushes every sample out (module doc, 3a).
        """
        r = _apply(self.H_T_mesh, self.points[c.idx])
        m = c.m_P @ H_T_P[:3, :3].T
        free = np.hypot(m[:, 0], m[:, 2]) >= GRIP_AXIS_MIN
        blocked = not bool(free.all())
        if not free.any():
            return blocked
        m, r, d, cr = m[free], r[free], c.depth[free], self.pivot_radius
        # scaled unknowns (vx, vz, c omega): the cost is |u|^2; y x r = (r_z, 0, -r_x)
        A = np.empty((len(d), 3))
        A[:, 0], A[:, 1], A[:, 2] = m[:, 0], m[:, 2], (m[:, 0] * r[:, 2] - m[:, 2] * r[:, 0]) / cr
        u = None
        if self.mu > 0 and not blocked and bool(np.all(c.face == c.face[0])):
            u = _patch_twist(_patch(r, m[0], d, H_T_P @ _inv(H_T_P0), cr), self.mu, cr)
        if u is None:
            u, squeezed = _min_push(A, d)
        else:
            rest, squeezed = d - A @ u, False  # what the Coulomb contact's motion left inside [m]
            scale = float(rest.max())
            if scale > REST_MIN:  # scaled to 1: DAQP's tolerance is absolute
                du, squeezed = _min_push(A, rest / scale)
                u = u + scale * du
        if self._H_T_mesh_start is None:
            self._H_T_mesh_start = self.H_T_mesh.copy()
        self.H_T_mesh = planar_motion(u[0], u[1], u[2] / cr) @ self.H_T_mesh
        self._check_held()
        return blocked or squeezed

    def _release(self) -> None:
        """A push ended: the slip model draws what the object gives back of the push's motion (given
        back by `_give_back`, as far as the pads let it)."""
        D = self.H_T_mesh @ _inv(self._H_T_mesh_start)
        self._give = self.slip.release(self._rng, D)
        self._H_T_mesh_start = None

    def _give_back(self, H_T_P: np.ndarray, lo: np.ndarray, hi: np.ndarray, halvings: int = 10) -> None:
        """Move the object by as much of the slip still to give back as leaves no sample inside the
        pads at H_T_P (all of it, or the largest share found by bisection); keep the rest for the next
        steps. The object may drop."""
        S = self._give
        vx, vz, angle = planar_parts(S)

        def part(f: float) -> np.ndarray:
            return planar_motion(f * vx, f * vz, f * angle)

        def free(f: float) -> bool:
            return not self._inside_pads(_inv(H_T_P) @ part(f) @ self.H_T_mesh, lo, hi)

        if free(1.0):
            f = 1.0
        else:
            ok, bad = 0.0, 1.0
            for _ in range(halvings):
                mid = (ok + bad) / 2
                ok, bad = (mid, bad) if free(mid) else (ok, mid)
            f = ok
        A = part(f)
        self.H_T_mesh = A @ self.H_T_mesh
        rest = S @ _inv(A)
        small = np.abs(rest[:3, 3]).max() < 1e-7 and abs(planar_parts(rest)[2]) < 1e-7
        self._give = None if f == 1.0 or small else rest
        self._check_held()

    def _check_held(self) -> None:
        """Drop the object for good when a holding fingertip contact is off its surface by more than drop_tol."""
        if self.finger_gaps().max() > self.drop_tol:
            self.held = False


def grasp_in_object_frame(H_T_mesh0: np.ndarray, H_T_mesh: np.ndarray, opening: float) -> Grasp:
    """The grasp actually held, in the planner's object frame O (the holding tcp at the initial grasp).

    Args:
        H_T_mesh0: the object's pose in the holding tcp at the initial grasp (= O_T_mesh), 4x4.
        H_T_mesh: its pose now, 4x4.
        opening: distance between the holding fingertip contacts now [m].

    Returns:
        Grasp(g1 = O_T_H (0, -opening/2, 0), g2 = O_T_H (0, +opening/2, 0), q_wxyz of O_T_H's rotation).
    """
    O_T_H = check_pose(H_T_mesh0, "H_T_mesh0") @ _inv(check_pose(H_T_mesh, "H_T_mesh"))
    w = _number(opening, "opening", strict=True)
    g = _apply(O_T_H, np.array([[0.0, -w / 2, 0.0], [0.0, w / 2, 0.0]]))
    return Grasp(g[0], g[1], matrix_to_quat(O_T_H[:3, :3]))

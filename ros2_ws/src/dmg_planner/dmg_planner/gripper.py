"""GripperModel: the YuMi SmartGripper as finger and palm boxes, and Theta(p) against a cloud.

Gripper frame at a grasp: origin at finger 1's contact g1, y along the grasp line towards finger 2,
z the approach direction (palm towards fingertips), x = y cross z. Finger i is a box of
finger_width (x) by finger_depth (y, outside the object) by finger_length (z, from the tip back
towards the palm). The palm (and the arm behind it) fills everything farther back than the usable
finger length minus palm_margin, palm_width wide in x and palm_depth deep in y (the 2018 DMG's rule:
an angle is lost when the object reaches farther than the finger length minus 2 mm).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dmg_planner.exceptions import ParameterError
from dmg_planner.geometry import cross_rows

NOISE_FACTOR = 2.5  # contact tolerance against a cloud's surface noise
MAX_CONTACT_TOL = 0.006  # never more: the finger pad is 8 mm deep
# at least this on a completed cloud (points with f < f_certain): its hidden side is 2 to 3 mm off
# the real surface (docs/BENCHMARKS.md, held hammers) while smooth, so its noise does not show it
RECONSTRUCTED_TOL = 0.0035


NOISY = 0.0005  # a cloud noisier than this [m] needs MIN_HITS_NOISY points to block an angle
MIN_HITS_NOISY = 3


def noise_min_hits(noise: float) -> int:
    """Points that must lie in the gripper to block an angle: 1, or 3 for a noisy cloud (outliers)."""
    return MIN_HITS_NOISY if noise > NOISY else 1


def noise_tolerance(contact_tol: float, noise: float, reconstructed: bool = False) -> float:
    """contact_tol, widened to NOISE_FACTOR times a cloud's surface noise (at most MAX_CONTACT_TOL),
    and to RECONSTRUCTED_TOL on a cloud with reconstructed points."""
    tol = max(contact_tol, min(NOISE_FACTOR * noise, MAX_CONTACT_TOL))
    return float(max(tol, RECONSTRUCTED_TOL) if reconstructed else tol)


# [m] a push point this close to the holding fingers' sides or behind their tips is out of reach (8 mm: 14
# plans on the first recorded bag, 8 valid; 15 mm: 6 and 2; docs/EXPERIMENTS.md)
PUSHER_MARGIN = 0.008
# [m] along a push (pusher_can_push) the pusher's pad reaches this far across the surface from the
# contact (PushSettings.pad_offset puts the contact 6 mm from the pusher's fingertip) and may not come
# beside a holding finger while less than PUSH_TIP_MARGIN (+ its reach) beyond its tip. Fitted on 144
# translations of plans on Table I's generator (seeds 0 and 5) and the demo's task on hammers without
# the handle's end, made with the start-only test and with a first form of this one, against the
# executor's collision check, which refused 45 of them (31 with the pusher against the holding
# gripper): the start-only test passes all 45, this rule 13 (2 with the pusher against the holding
# gripper, the rest IK, the arms or the table) and refuses 3 of the 99 the executor planned
# (docs/PLANNER.md, "The pusher's reach")
PUSH_PAD_REACH = 0.008
PUSH_TIP_MARGIN = 0.003
# the pusher's pad lies flat on the cloud where its certainty f is at least this (a surface seen or
# known), square to the push where it is less (a reconstructed normal is often tens of degrees off);
# dmg_executor's PushSettings.flat_min_f
PAD_FLAT_MIN_F = 0.9
# [m] the pad laid at a push point (pad_normal) needs room: no cloud point less than PAD_CLEAR_RADIUS
# from the contact across the pad may lie more than PAD_CLEAR_DEPTH in front of it (up to
# PAD_CLEAR_REACH). The pressing finger covers at least PAD_CLEAR_RADIUS round its contact whichever
# way it points (its tip is PushSettings.pad_offset, 6 mm, beyond it). A pad square to the push where
# the push's ray leaves a reconstructed side at a grazing angle lies inside the object. Fitted on the
# translations of the demo's closed loop on 20 frames of out/bags/hammer_40: of 28 the executor refused
# with the pusher in the object, this rule refuses 27; of 73 it planned, 5 (docs/PLANNER.md)
PAD_CLEAR_RADIUS = 0.006
PAD_CLEAR_DEPTH = 0.006
PAD_CLEAR_REACH = 0.02


def pad_normal(cloud, pp: int, t: np.ndarray, flat_min_f: float = PAD_FLAT_MIN_F) -> np.ndarray:
    """The outward normal the pusher's pad is laid against at push point pp of a translation by t:
    the cloud's where f >= flat_min_f, else square to the push (along t: the push direction is -t)."""
    if cloud.f[pp] >= flat_min_f:
        return cloud.normals[pp]
    return np.asarray(t, float) / max(float(np.linalg.norm(t)), 1e-12)


def pad_fits(cloud, pp: int, n: np.ndarray) -> bool:
    """Whether the pusher's pad laid at push point pp with outward normal n (pad_normal) has room
    there: no cloud point within PAD_CLEAR_RADIUS of the contact across the pad lies more than
    PAD_CLEAR_DEPTH (and less than PAD_CLEAR_REACH) in front of its face (beyond the paper)."""
    c = cloud.points[pp]
    near = cloud.points[cloud.within(c, PAD_CLEAR_REACH)] - c
    h = near @ np.asarray(n, float)
    across2 = np.einsum("ij,ij->i", near, near) - h * h
    return not bool(np.any((h > PAD_CLEAR_DEPTH) & (across2 < PAD_CLEAR_RADIUS**2)))


@dataclass
class GripperModel:
    """Parallel gripper sizes [m] (defaults: robots/yumi/config/gripper.yaml)."""

    finger_length: float = 0.040
    finger_width: float = 0.022
    finger_depth: float = 0.008
    max_opening: float = 0.070
    min_opening: float = 0.002
    palm_width: float = 0.069
    palm_depth: float = 0.083
    contact_tol: float = 0.002
    palm_margin: float = 0.002
    min_hits: int = 1  # cloud points needed in the gripper to block an angle (more for noisy clouds)

    @classmethod
    def from_config(
        cls, contact_tol: float = 0.002, palm_margin: float = 0.002, config: dict | None = None
    ) -> GripperModel:
        """The YuMi gripper as robots/yumi/config/gripper.yaml describes it (or another robot's gripper
        from a dict of the same keys, e.g. dmg_executor's config/baxter.yaml)."""
        from yumi_description import load_config

        cfg = load_config("gripper") if config is None else config
        keys = ("finger_length", "finger_width", "finger_depth", "max_opening", "min_opening")
        keys += ("palm_width", "palm_depth")
        missing = [k for k in keys if k not in cfg]
        if missing:
            raise ParameterError(f"gripper config lacks {missing}")
        return cls(**{k: float(cfg[k]) for k in keys}, contact_tol=contact_tol, palm_margin=palm_margin)

    def fitted_to(self, cloud, contact_tol: float, f_certain: float) -> GripperModel:
        """This gripper with its contact tolerance and outlier count fitted to a cloud (its .noise and
        certainty .f): noise_tolerance, reconstructed when some f is below f_certain; noise_min_hits."""
        reconstructed = bool(np.any(cloud.f < f_certain))
        return replace(
            self,
            contact_tol=noise_tolerance(contact_tol, cloud.noise, reconstructed),
            min_hits=noise_min_hits(cloud.noise),
        )

    def pusher_can_reach(self, c: np.ndarray, x: np.ndarray, z: np.ndarray, margin: float = PUSHER_MARGIN):
        """Whether a pusher can press at c (relative to the grasp centre [m]) with the gripper's axes x, z:
        not beside the fingers (|c . x| < finger_width / 2 + margin) while behind their tips (c . z < margin).
        Any leading dimensions broadcast (points, axes or both): a bool array of their shape."""
        c = np.asarray(c, float)
        return self.pusher_can_reach_at(np.sum(c * x, axis=-1), np.sum(c * z, axis=-1), margin)

    def pusher_can_reach_at(self, cx, cz, margin: float = PUSHER_MARGIN):
        """pusher_can_reach from the projections cx = c . x and cz = c . z of c on the gripper's axes."""
        return ~((np.abs(cx) < self.finger_width / 2 + margin) & (cz < margin))

    def pusher_can_push(
        self,
        c: np.ndarray,
        t: np.ndarray,
        n: np.ndarray,
        x: np.ndarray,
        z: np.ndarray,
        margin: float = PUSHER_MARGIN,
    ):
        """Whether a pusher can press at c (relative to the grasp centre [m]; pusher_can_reach with
        margin) on a surface of outward normal n and push all along a translation that moves the grasp
        by t over the object. Relative to the holding gripper the contact goes from c to c - t; the
        pusher's pad, flat on the surface, reaches PUSH_PAD_REACH from the contact across it (its
        extent along an axis e is PUSH_PAD_REACH sqrt(1 - (n . e)^2)), and nowhere along the way may
        it come beside a holding finger (within finger_width / 2 of the grasp plane) while less than
        PUSH_TIP_MARGIN beyond their tips: a push towards the grasp that ends beside the holding
        fingers runs the pusher into them. The pusher's hand trails behind its pad, away from the
        grasp. Broadcasts as pusher_can_reach."""
        c, t, n = np.asarray(c, float), np.asarray(t, float), np.asarray(n, float)
        dot = lambda v, w: np.sum(v * w, axis=-1)  # noqa: E731
        return self.pusher_can_push_at(
            dot(c, x), dot(c, z), dot(t, x), dot(t, z), dot(n, x), dot(n, z), margin
        )

    def pusher_can_push_at(self, cx, cz, tx, tz, nx, nz, margin: float = PUSHER_MARGIN):
        """pusher_can_push from the projections of c, t and n on the gripper's axes x and z: the
        contact at cx - s tx, cz - s tz (s from 0 to 1) never within finger_width / 2 + the pad's
        extent along x of the grasp plane while within PUSH_TIP_MARGIN + its extent along z of the
        tips, and pusher_can_reach_at(cx, cz, margin)."""
        cx, cz, tx, tz, nx, nz = np.broadcast_arrays(
            *(np.asarray(v, float) for v in (cx, cz, tx, tz, nx, nz))
        )
        w = self.finger_width / 2 + PUSH_PAD_REACH * np.sqrt(np.clip(1 - nx**2, 0, 1))
        tip = PUSH_TIP_MARGIN + PUSH_PAD_REACH * np.sqrt(np.clip(1 - nz**2, 0, 1))
        lo, hi = np.zeros(cx.shape), np.ones(cx.shape)  # the s at which the pad is in the band: (lo, hi)
        moving = np.abs(tx) > 1e-12
        sx = np.where(moving, tx, 1.0)
        s1, s2 = (cx - w) / sx, (cx + w) / sx  # |cx - s tx| < w between these
        lo = np.where(moving, np.maximum(lo, np.minimum(s1, s2)), np.where(np.abs(cx) < w, lo, 1.0))
        hi = np.where(moving, np.minimum(hi, np.maximum(s1, s2)), hi)
        s3 = (cz - tip) / np.where(np.abs(tz) > 1e-12, tz, 1.0)  # cz - s tz < tip beyond it
        lo = np.where(tz > 1e-12, np.maximum(lo, s3), lo)
        hi = np.where(tz < -1e-12, np.minimum(hi, s3), hi)
        hi = np.where((np.abs(tz) <= 1e-12) & (cz >= tip), 0.0, hi)
        return ~(lo < hi) & self.pusher_can_reach_at(cx, cz, margin)

    @property
    def palm_clearance(self) -> float:
        """How far behind the fingertip the object may reach before the palm collides [m]."""
        return self.finger_length - self.palm_margin

    def free_angles(
        self, P: np.ndarray, p: np.ndarray, a: np.ndarray, r: np.ndarray, width: float, n_theta: int
    ) -> np.ndarray:
        """Theta(p) on a grid of n_theta angles: True where the gripper is free of the points P.

        p is finger 1's contact, a the unit grasp line towards finger 2 (width away), r the angle-zero
        approach direction; angle theta has approach z = cos(theta) r + sin(theta) (a x r).
        """
        return self.free_angles_many(P, p[None], a[None], r[None], np.array([width]), n_theta)[0]

    def free_angles_many(
        self, P: np.ndarray, p: np.ndarray, a: np.ndarray, r: np.ndarray, width: np.ndarray, n_theta: int
    ) -> np.ndarray:
        """free_angles for m contacts at once (rows of p, a, r, width): an (m, n_theta) bool array.

        Each point blocks an interval of angles, found in closed form from its polar radius rho and
        angle psi about the grasp line: the palm where rho cos(alpha) > clearance and
        |rho sin(alpha)| < palm_width / 2 (alpha = psi - theta - pi), a finger where the point lies
        beside the pad within |rho sin(alpha)| < finger_width / 2; one difference array marks them.
        """
        m, N = len(p), len(P)
        step = 2 * np.pi / n_theta
        B = np.concatenate([a, r, cross_rows(a, r)])  # (3m, 3): the rows a_i, r_i, (a x r)_i
        Q = B @ P.T  # one matrix product, each row contiguous: (3m, N)
        Q -= np.sum(np.tile(p, (3, 1)) * B, axis=1)[:, None]
        y, u, v = Q[:m], Q[m : 2 * m], Q[2 * m :]  # (m, N) each: coordinates of P - p_i
        rho = np.sqrt(u * u + v * v)
        c, fl = self.palm_clearance, self.finger_length
        eps, fd = self.contact_tol, self.finger_depth
        w = np.asarray(width, float)[:, None]
        palm = (rho > c) & (np.abs(y - w / 2) < self.palm_depth / 2)
        slab = ((y < -eps) & (y > -fd)) | ((y > w + eps) & (y < w + fd))
        finger = slab & (rho <= np.hypot(fl, self.finger_width / 2))
        i_p, i_f = np.flatnonzero(palm), np.flatnonzero(finger)  # flat indices row * N + point
        rho, u, v = rho.ravel(), u.ravel(), v.ravel()
        rp, rf = np.maximum(rho[i_p], 1e-12), np.maximum(rho[i_f], 1e-12)
        beta = np.concatenate(
            (
                np.minimum(
                    np.arccos(np.clip(c / rp, -1, 1)), np.arcsin(np.clip(self.palm_width / 2 / rp, 0, 1))
                ),
                np.arcsin(np.clip(self.finger_width / 2 / rf, 0, 1)),
            )
        )
        free = np.ones((m, n_theta), bool)
        if len(beta) == 0:
            return free
        i = np.concatenate((i_p, i_f))
        row = i // N
        centre = np.arctan2(v[i], u[i]) + np.pi
        k_lo = np.ceil((centre - beta) / step - 1e-9).astype(np.intp)
        k_hi = np.floor((centre + beta) / step + 1e-9).astype(np.intp)
        keep = k_hi >= k_lo
        row, k_lo, k_hi = row[keep], k_lo[keep], k_hi[keep]
        wide = np.bincount(row[k_hi - k_lo + 1 >= n_theta], minlength=m)
        full = wide >= self.min_hits
        shift = np.floor_divide(k_lo, n_theta) * n_theta
        k_lo, k_hi = k_lo - shift, np.minimum(k_hi - shift, 2 * n_theta - 1)
        L = 2 * n_theta + 1  # one difference array per contact, as one flat bincount
        diff = np.bincount(row * L + k_lo, minlength=m * L) - np.bincount(row * L + k_hi + 1, minlength=m * L)
        blocked = np.cumsum(diff.reshape(m, L), axis=1)[:, : 2 * n_theta]
        free = (blocked[:, :n_theta] + blocked[:, n_theta:]) < self.min_hits
        free[full] = False
        return free

    def collisions(self, P: np.ndarray, g1: np.ndarray, R: np.ndarray, width: float) -> int:
        """Number of points P inside the gripper at finger-1 contact g1, orientation R (columns x y z)."""
        d = (P - g1) @ R
        x, y, z = d[:, 0], d[:, 1], d[:, 2]
        eps, fl = self.contact_tol, self.finger_length
        in_finger = (np.abs(x) < self.finger_width / 2) & (z > -fl) & (z < 0)
        f1 = in_finger & (y < -eps) & (y > -self.finger_depth)
        f2 = in_finger & (y > width + eps) & (y < width + self.finger_depth)
        palm = (
            (np.abs(x) < self.palm_width / 2)
            & (np.abs(y - width / 2) < self.palm_depth / 2)
            & (z < -self.palm_clearance)
        )
        return int(np.count_nonzero(f1 | f2 | palm))


def roll_bins(mask: np.ndarray, k: int) -> np.ndarray:
    """np.roll(mask, k) of a 1-D angle mask, for 0 <= k < len(mask) (a copy either way)."""
    return np.concatenate((mask[len(mask) - k :], mask[: len(mask) - k])) if k else mask.copy()


def theta_runs(free: np.ndarray) -> list[np.ndarray]:
    """Split a circular boolean angle set into its disjoint runs (each a bool mask)."""
    n = len(free)
    f = free.tolist()  # a few dozen bins: faster as a list than as numpy calls
    if all(f):
        return [free.copy()]
    start = f.index(False)  # a blocked bin: no run wraps past it
    runs, s0 = [], None
    for i in range(start + 1, start + n + 1):  # every bin once, ending at the blocked one
        if f[i % n] and s0 is None:
            s0 = i
        elif not f[i % n] and s0 is not None:
            m = np.zeros(n, bool)
            m[np.arange(s0, i) % n] = True
            runs.append(m)
            s0 = None
    return runs

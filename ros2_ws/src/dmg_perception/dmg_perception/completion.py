"""Shape completion with the learned prior: pose search, equation (2), then latent search, equation (1).

    T* = argmax_T [max_z p(z | T(Pv))] with z_init = enc(T(Pv))          (2)
    z* = argmin_z Diff(T*(Pv), dec(z)) - beta log p(z)                      (1)

Diff is the one-way Chamfer distance from the transformed visible points to the decoded cloud.
T is a rotation from the PCA main axes of Pv (every order and direction of the axes, the 24 proper
rotations among them), optionally refined (refine_pose) by an axis-angle vector through Rodrigues' formula and a
translation; each candidate is scored by the energy of (1) at its own z_init (the expansion at
z_init as the surrogate of the inner maximisation), and the best is kept. Pr is decoded densely
from z* and brought back into the object frame; Po = Pv + Pr with certainty f and outward normals.
Beyond the paper, Pv in Po is resampled by moving least squares (mls_k): each visible point moved
onto a local quadric fit, and points added between the sensor's pixels, so that the visible side is
less noisy and as dense as the reconstructed one. Also beyond the paper, the grasp's finger pads
(contacts.py), when given, are observations of the hidden side: their contact patch C joins Diff in
(2) and (1) with weight contact_weight, E(z) = Diff(T(Pv), dec(z)) + w_c Diff(T(C), dec(z)) - beta
log p(z), and Po gets C as measured points and loses the decoded points inside a finger. With the
pads, the visible side mirrored about the grasp (the plane midway between the fingertips) joins Pr
where the prior agrees (mirror_tol). Po's holes (the decoder's open handle end, the gaps between its
patches) are filled from a watertight Poisson surface through it (close_depth). Given the depth view
(free_space.SeenFree), no completed point stays where the camera saw through; filled points it carved
are moved back to where the view says the object ends (seal_reach), and an end of an elongated Po in
the holding gripper's shadow is drawn on along its axis while the view hides it (extend_reach).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d
import torch
from scipy.spatial import cKDTree

from dmg_perception.contacts import contact_patch, inside_fingers
from dmg_perception.dataset import resample
from dmg_perception.exceptions import CompletionCancelledError, WeightsError
from dmg_perception.geometry import (
    axis_rotations,
    check_cloud,
    mls_resample,
    one_way_chamfer_t,
    outward_normals,
    pca_axes,
    rodrigues,
)
from dmg_perception.shape_prior import ShapePrior, grid_uv

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "shape_prior.pt"
F_VISIBLE = 0.9
F_RECONSTRUCTED = 0.5
# the Poisson surface's cube, in diameters of Po's bounding cube: room to close an open end at Po's own
# extreme (Open3D's 1.1 cuts a tube there; 1.4 caps it, and valid plans on the first 20 frames of the
# second hammer recording went 16 -> 18 of 20)
POISSON_SCALE = 1.4


@dataclass
class CompletionSettings:
    """Parameters of completion (the node's ROS parameters carry the same names)."""

    beta: float = 1e-5  # weight of -log p(z) against the one-way Chamfer distance in metres
    iterations: int = 10  # Adam steps of equation (1)
    lr_z: float = 0.005  # small steps: (1) helps in its first steps, larger ones overfit the noisy Pv
    lr_pose: float = 0.001  # for the axis-angle vector (rad) and the translation (m)
    pose_search: bool = True  # equation (2) over the PCA axes; off: Pv is taken as it comes, centred
    refine_pose: bool = False  # also optimise T (axis-angle, translation) in (1); off: T of (2) kept
    n_in: int = 512  # points of Pv given to the encoder (as in training)
    n_fit: int = 512  # points of Pv in the Chamfer term of (1)
    search_grid: int = (
        2  # (u, v) grid per coarse point when scoring the poses of (2) (3: no better, 1.7x slower)
    )
    pose_top: int = 2  # best PCA candidates of (2) refined by the local rotation search (0: none)
    pose_steps: tuple[float, ...] = (30.0, 20.0, 10.0, 5.0)  # its step angles (deg), coarse to fine
    n_score: int = 512  # points of Pv in the energy that scores the poses of (2)
    fit_grid: int = 6  # ... while optimising (1): dense, so that decoded points need not crowd onto Pv
    dense_grid: int = 6  # (u, v) grid per coarse point for Pr: 256 * 36 = 9216 decoded points
    trim: float = 0.0  # share of the largest Pv distances left out of Diff (robustness to flying pixels)
    visible_gap: float = 0.003  # decoded points closer than this to Pv are left to Pv
    mls_k: int = 24  # neighbours of the moving least squares fit of Pv in Po (below 12, e.g. 0: as measured)
    mls_upsample: float = 0.5  # ... points added at this share of Pv's spacing around each (0: none)
    mls_decoded: int = 0  # neighbours of a moving least squares fit of Pr too (below 12: Pr as decoded)
    contact_weight: float = 1.0  # weight of the finger pads' contact patch C in (2) and (1) (0: unused)
    # radius of C around each fingertip [m] (0: no patch, in (1) nor in Po): 7 mm, where a can of 27 mm
    # radius lies 0.9 mm off the pad plane; 4 mm left the handle beside the fingers unknown and the
    # demo's slide unplanned on 8 of 40 frames of a recording (docs/BENCHMARKS.md, "Perception to plan")
    contact_radius: float = 0.007
    finger_margin: float = 0.002  # with the pads: Pv points deeper than this inside a finger are dropped
    # with the pads: Pv mirrored about the grasp, where within this of dec(z*), and the decoded points
    # within this of the mirrored side give way to it
    mirror_tol: float = 0.005
    close_depth: int = 6  # octree depth of the Poisson surface filling Po's holes, given the view (0: none)
    # ... and its points the view carved away (a completed end longer than the true one, whose cap the
    # camera saw through) moved towards Po's centre until they are not free, at most this far [m]: the
    # opening the carving cut is closed where the view says the object ends (0: left open)
    seal_reach: float = 0.02
    # an elongated Po (long axis at least 2.5 times its next) whose end along that axis lies in space
    # the camera did not see (behind the holding gripper) is drawn on along the axis, its end slice
    # moved out in 1 mm steps while three quarters of it lie behind what the camera saw
    # (SeenFree.hidden), at most this far [m]: the view bounds the end where the prior made it short
    # (0: as completed)
    extend_reach: float = 0.06
    min_points: int = 10
    seed: int = 0


def settings_with(items: list[str], base: CompletionSettings | None = None) -> CompletionSettings:
    """Completion settings with NAME=VALUE overrides (the benchmarks' --set), ValueError on unknown names."""
    s = CompletionSettings(**(base or CompletionSettings()).__dict__)
    for item in items:
        name, _, value = item.partition("=")
        if name not in s.__dict__:
            raise ValueError(f"unknown completion setting {name!r}; known: {', '.join(s.__dict__)}")
        kind = type(getattr(s, name))
        if kind is bool:
            setattr(s, name, value.lower() in ("1", "true", "yes"))
        elif kind is tuple:
            setattr(s, name, tuple(float(v) for v in value.split(",")))
        else:
            setattr(s, name, kind(value))
    return s


@dataclass
class Completion:
    """Po = Pv + Pr in the object frame with normals and certainty f, and how it was found.

    Po's first n_visible points are the visible side: the n_measured finite points of the given Pv
    (with the pads: those not inside a finger),
    row for row (moved onto the moving least squares fit when mls_k >= 12), then the points added
    between them, then the n_contact points of the finger pads' contact patch; the rest is Pr.
    """

    Po: np.ndarray
    normals: np.ndarray
    f: np.ndarray
    n_visible: int
    n_measured: int
    object_T_prior: np.ndarray  # noqa: N815 (where the decoder's frame lies in the object frame)
    z: np.ndarray
    energy: float
    energy_init: float
    seconds: float
    decoded: np.ndarray = field(
        repr=False
    )  # the dense dec(z*) in the object frame, before removing Pv's part
    n_contact: int = 0

    @property
    def Pv(self) -> np.ndarray:
        return self.Po[: self.n_visible]

    @property
    def Pr(self) -> np.ndarray:
        return self.Po[self.n_visible :]


def certainty(points: np.ndarray, Po: np.ndarray, f: np.ndarray) -> np.ndarray:
    """f at arbitrary points: the value of the nearest point of Po (the paper's rule off Po)."""
    return f[cKDTree(Po).query(np.atleast_2d(points), k=1)[1]]


def mirror_about_grasp(P: np.ndarray, pads) -> np.ndarray:
    """P reflected in the plane midway between the two fingertip contacts, normal to the grasp axis."""
    a, b = pads[0].tip, pads[1].tip
    n = (b - a) / np.linalg.norm(b - a)
    return P - 2.0 * ((P - (a + b) / 2) @ n)[:, None] * n


def holes_filled(Po: np.ndarray, depth: int, gap: float) -> np.ndarray:
    """The points of a watertight surface through Po (Open3D's screened Poisson reconstruction at
    this octree depth in a cube POISSON_SCALE times Po's, from Po's outward normals) that lie
    farther than gap from Po: Po's holes,
    such as the end of a handle that the decoder leaves open, closed. As many surface samples as Po
    has points are drawn (seeded); a surface far from the object is left to the free-space test.
    A cloud no wider than gap has no holes: none (Open3D's Poisson crashes the process on a cloud
    of coincident points)."""
    if len(Po) == 0 or np.ptp(Po, axis=0).max() <= gap:
        return np.zeros((0, 3))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(Po))
    pc.normals = o3d.utility.Vector3dVector(outward_normals(Po))
    mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        pc, depth=depth, scale=POISSON_SCALE, linear_fit=True, n_threads=1
    )  # (one thread: the same surface every time, as the node and the benchmarks must agree)
    o3d.utility.random.seed(0)
    S = np.asarray(mesh.sample_points_uniformly(len(Po)).points)
    return S[cKDTree(Po).query(S, k=1)[0] > gap]


def sealed(P: np.ndarray, free, centre: np.ndarray, reach: float, step: float = 0.001) -> np.ndarray:
    """The points of P (in space the view saw through, free_space.SeenFree) each moved towards centre in
    steps of `step` until the view no longer says it is free, those that get there within `reach`:
    where a surface that bulged past the object's end (a cap the camera saw through) meets what the
    camera did not see through, i.e. where the view says the object ends."""
    P = np.asarray(P, float).reshape(-1, 3)
    d = centre - P
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    u = d / np.maximum(dist, 1e-12)
    out, todo = np.zeros_like(P), np.arange(len(P))
    done = np.zeros(len(P), bool)
    for k in range(1, int(np.floor(reach / step + 1e-9)) + 1):
        if len(todo) == 0:
            break
        Q = P[todo] + (k * step) * u[todo]
        stop = ~free.contains(Q) & (k * step < dist[todo, 0])
        out[todo[stop]], done[todo[stop]] = Q[stop], True
        todo = todo[~stop]
    return out[done]


def extended(
    P: np.ndarray, seen: np.ndarray, free, reach: float, step: float = 0.001, slice_w: float = 0.005
) -> np.ndarray:
    """Points continuing an elongated P (long axis at least 2.5 times the next) beyond each end along its
    long axis, where the camera saw none of it (no point of `seen`, the measured Pv, within slice_w of
    the end): the end slice (the points within slice_w of the end) moved out in steps of `step` while
    three quarters of it lie behind what the camera saw (free_space.SeenFree.hidden: in the holding gripper's
    shadow), at most `reach`. An end the camera saw, saw past or has no reading beyond stays where it
    is; one in the gripper's shadow goes on to where the view says the object ends."""
    P = np.asarray(P, float).reshape(-1, 3)
    c, axes = pca_axes(P)
    u = (P - c) @ axes.T
    span = np.ptp(u, axis=0)
    if reach <= 0 or len(P) < 10 or span[0] < 2.5 * span[1]:
        return np.zeros((0, 3))
    out = []
    for sign in (1.0, -1.0):
        a, along = sign * axes[0], sign * u[:, 0]
        if np.count_nonzero((seen - c) @ a > along.max() - slice_w) >= 3:
            continue
        S = P[along > along.max() - slice_w]
        reached = 0.0
        for k in range(1, int(np.floor(reach / step + 1e-9)) + 1):
            if free.hidden(S + (k * step) * a).mean() < 0.75:
                break
            reached = k * step
        # copies of the slice a slice apart (they tile the new part), the last one at the end reached
        out += [S + d * a for d in np.r_[np.arange(slice_w, reached, slice_w), reached] if d > 0]
    return np.concatenate(out) if out else np.zeros((0, 3))


class ShapeCompleter:
    """Completes partial clouds of the classes the shape prior knows."""

    def __init__(self, model: ShapePrior | None = None, weights: str | Path | None = None, settings=None):
        if model is None:
            path = Path(weights or DEFAULT_WEIGHTS)
            if not path.exists():
                raise WeightsError(
                    f"shape prior weights not found: {path} (train them: dmg-train-shape-prior --ship)"
                )
            model = ShapePrior.load(path)
        self.model = model.eval().requires_grad_(False)  # (1) differentiates z and T only
        self.settings = settings or CompletionSettings()

    @property
    def classes(self) -> tuple[str, ...]:
        return self.model.cfg.classes

    def warm_up(self) -> float:
        """One completion of a synthetic cloud, so that torch's one-time set-up (about 1 s) is not paid
        by the first real request; returns its seconds."""
        rng = np.random.default_rng(0)
        u = rng.normal(size=(600, 3))
        P = u / np.linalg.norm(u, axis=1, keepdims=True) * (0.1, 0.03, 0.02)
        return self.complete(P[P[:, 2] > 0], self.classes[0]).seconds

    def _energy(
        self,
        X: torch.Tensor,
        z: torch.Tensor,
        onehot: torch.Tensor,
        uv: torch.Tensor,
        beta: float,
        trim: float,
        C: torch.Tensor | None = None,
        w_c: float = 0.0,
    ):
        _, fine = self.model.decode(z, onehot, uv)
        e = one_way_chamfer_t(X, fine, trim) + beta * self.model.neg_log_prior(z)
        if C is not None and w_c > 0:  # the finger pads' contact patch, in the same frame as X
            e = e + w_c * one_way_chamfer_t(C, fine)
        return e

    def _score(self, P_in, P_fit, R, onehot, uv, beta, trim, C=None, w_c=0.0):
        """Energy of (1) at z_init = enc(R Pv) for each rotation of R (K, 3, 3), and those z_init."""
        oh = onehot.expand(len(R), -1)
        z_init, _ = self.model.encode(P_in[None] @ R.transpose(1, 2), oh)
        CR = None if C is None else C[None] @ R.transpose(1, 2)
        return self._energy(P_fit[None] @ R.transpose(1, 2), z_init, oh, uv, beta, trim, CR, w_c), z_init

    def _refine_rotation(self, P_in, P_fit, R0, scores, z_init, onehot, uv, beta, s, C=None):
        """Equation (2) beyond the PCA axes: the PCA axes of a partial view of a box or a can are often
        20 to 50 degrees off the object's own, so the best pose_top candidates are refined by a local
        search (turns of +-step about each axis, the rotation through Rodrigues, coarse to fine),
        keeping any turn whose z_init scores better. Returns the best rotation and its z_init."""
        order = torch.argsort(scores)[: max(1, s.pose_top)]
        R, best, z = R0[order], scores[order], z_init[order]
        if not (s.pose_search and s.pose_top > 0):
            return R[0], z[0]
        rows = torch.arange(len(R))
        axes = torch.cat([torch.eye(3), -torch.eye(3)])  # turn about +x, +y, +z, -x, -y, -z
        for step in s.pose_steps:
            turns = torch.stack([rodrigues(w) for w in axes * np.radians(step)])
            cand = turns[None] @ R[:, None]  # (top, 6, 3, 3): each candidate turned six ways
            e, zc = self._score(
                P_in, P_fit, cand.reshape(-1, 3, 3), onehot, uv, beta, s.trim, C, s.contact_weight
            )
            e, zc = e.reshape(len(R), 6), zc.reshape(len(R), 6, -1)
            j = e.argmin(dim=1)
            better = e[rows, j] < best
            R = torch.where(better[:, None, None], cand[rows, j], R)
            z = torch.where(better[:, None], zc[rows, j], z)
            best = torch.where(better, e[rows, j], best)
        k = int(best.argmin())
        return R[k], z[k]

    def complete(
        self,
        Pv: np.ndarray,
        object_class: str,
        beta: float | None = None,
        iterations: int | None = None,
        pads=None,
        free=None,
        stop=None,
        **overrides,
    ) -> Completion:
        """Complete the visible points Pv (N, 3, object frame, any orientation) of an object of `object_class`.

        pads: the holding gripper's finger pads (contacts.FingerPad, object frame) at this grasp, or None.
        free: the depth view Pv comes from (free_space.SeenFree), or None: completed points in the space
        it saw through are dropped.
        stop: a threading.Event (anything with is_set()), or None: once set, CompletionCancelledError is
        raised at the next step (after the pose search, between iterations of (1), before the surface).
        """

        def go_on(stage: str) -> None:
            if stop is not None and stop.is_set():
                raise CompletionCancelledError(f"completion cancelled {stage}")

        t0 = time.perf_counter()
        s = self.settings if not overrides else type(self.settings)(**{**self.settings.__dict__, **overrides})
        beta = s.beta if beta is None or beta <= 0 else float(beta)
        iterations = s.iterations if iterations is None else int(iterations)
        onehot = self.model.onehot(object_class)
        Pv = check_cloud(Pv, "Pv", s.min_points)
        if pads is not None:  # a point inside a finger is the finger itself (its edge pixels) or noise
            Pv = check_cloud(
                Pv[~inside_fingers(Pv, pads, s.finger_margin)], "Pv outside the fingers", s.min_points
            )
        rng = np.random.default_rng(s.seed)
        torch.manual_seed(s.seed)
        c, axes = pca_axes(Pv)
        rotations = axis_rotations(axes) if s.pose_search else [np.eye(3)]
        P_in = torch.as_tensor(resample(Pv, s.n_in, rng) - c, dtype=torch.float32)
        P_fit = torch.as_tensor(resample(Pv, min(s.n_fit, len(Pv)), rng) - c, dtype=torch.float32)
        R0 = torch.as_tensor(np.asarray(rotations), dtype=torch.float32)
        uv_search, uv_fit = grid_uv(s.search_grid), grid_uv(s.fit_grid)
        patch = contact_patch(pads, s.contact_radius) if pads is not None else np.zeros((0, 3))
        C = torch.as_tensor(patch - c, dtype=torch.float32) if len(patch) and s.contact_weight > 0 else None
        w_c = s.contact_weight
        with torch.no_grad():  # equation (2): score every candidate at its own z_init
            P_score = P_fit[: s.n_score]
            scores, z_init = self._score(P_in, P_score, R0, onehot, uv_search, beta, s.trim, C, w_c)
            R_k, z_k = self._refine_rotation(P_in, P_score, R0, scores, z_init, onehot, uv_search, beta, s, C)
        go_on("after the pose search")
        z = z_k[None].clone().requires_grad_(True)
        omega = torch.zeros(3, requires_grad=True)
        t = torch.zeros(3, requires_grad=True)
        groups = [{"params": [z], "lr": s.lr_z}]
        if s.refine_pose:
            groups.append({"params": [omega, t], "lr": s.lr_pose})
        opt = torch.optim.Adam(groups)
        X_fit = P_fit @ R_k.T
        C_fit = None if C is None else C @ R_k.T
        with torch.no_grad():
            energy_init = self._energy(X_fit[None], z, onehot, uv_fit, beta, s.trim, C_fit, w_c).item()
        energy = energy_init

        def moved(X):  # X in the prior's frame: x_prior = Rodrigues(omega) X + t (refine_pose)
            return None if X is None else (X @ rodrigues(omega).T + t)[None]

        for i in range(iterations):  # equation (1), from the encoder's z
            go_on(f"at iteration {i} of {iterations}")
            e = self._energy(moved(X_fit), z, onehot, uv_fit, beta, s.trim, moved(C_fit), w_c)
            opt.zero_grad()
            e.sum().backward()
            opt.step()
        with torch.no_grad():
            if iterations > 0:
                energy = self._energy(moved(X_fit), z, onehot, uv_fit, beta, s.trim, moved(C_fit), w_c).item()
            _, dense = self.model.decode(z, onehot, grid_uv(s.dense_grid))
            R = rodrigues(omega) @ R_k  # prior_T_object rotation: x_prior = R (p - c) + t
            decoded = ((dense[0] - t) @ R).numpy().astype(float) + c
        go_on("before the surface")
        object_T_prior = np.eye(4)
        object_T_prior[:3, :3] = R.detach().numpy().T
        object_T_prior[:3, 3] = c - R.detach().numpy().T @ t.detach().numpy()
        visible = np.concatenate(mls_resample(Pv, s.mls_k, s.mls_upsample))  # mls_k < 12: Pv as given
        visible = np.concatenate([visible, patch])  # the contact patch: measured by touch

        def possible(P):  # not inside a finger, not where the camera saw through
            out = np.ones(len(P), bool)
            if pads is not None:
                out &= ~inside_fingers(P, pads)
            if free is not None:
                out &= ~free.contains(P)
            return P[out]

        mirrored = np.zeros((0, 3))  # the visible side mirrored about the grasp, where the prior agrees
        if pads is not None and s.mirror_tol > 0:
            mirrored = mirror_about_grasp(visible[: len(visible) - len(patch)], pads)
            ok = cKDTree(decoded).query(mirrored, k=1)[0] <= s.mirror_tol
            ok &= cKDTree(visible).query(mirrored, k=1)[0] > s.visible_gap
            mirrored = possible(mirrored[ok])
        left = cKDTree(visible).query(decoded, k=1)[0] > s.visible_gap
        if len(mirrored):  # where the mirror is, it is the hidden side: the decoded points near it give way
            left &= cKDTree(mirrored).query(decoded, k=1)[0] > s.mirror_tol
        decoded_left = possible(decoded[left])
        Pr = np.concatenate([mirrored, mls_resample(decoded_left, s.mls_decoded, 0.0)[0]])
        if s.extend_reach > 0 and free is not None:
            Pr = np.concatenate(
                [Pr, possible(extended(np.concatenate([visible, Pr]), Pv, free, s.extend_reach))]
            )
        if s.close_depth > 0 and free is not None:  # only where the view can carve what bulges out
            H = holes_filled(np.concatenate([visible, Pr]), s.close_depth, s.visible_gap)
            carved = free.contains(H)
            kept = possible(H[~carved])
            if s.seal_reach > 0 and carved.any():
                centre = np.concatenate([visible, Pr]).mean(axis=0)
                moved = possible(sealed(H[carved], free, centre, s.seal_reach))
                near = cKDTree(np.concatenate([visible, Pr, kept])).query(moved, k=1)[0] if len(moved) else []
                kept = np.concatenate([kept, moved[np.asarray(near) > s.visible_gap]])
            Pr = np.concatenate([Pr, kept])
        Po = np.concatenate([visible, Pr])
        f = np.r_[np.full(len(visible), F_VISIBLE), np.full(len(Pr), F_RECONSTRUCTED)]
        return Completion(
            Po=Po,
            normals=outward_normals(Po),
            f=f,
            n_visible=len(visible),
            n_measured=len(Pv),
            object_T_prior=object_T_prior,
            z=z.detach().numpy()[0],
            energy=energy,
            energy_init=energy_init,
            seconds=time.perf_counter() - t0,
            decoded=decoded,
            n_contact=len(patch),
        )

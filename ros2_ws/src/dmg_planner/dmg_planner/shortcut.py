"""Beyond the paper: M with the fewest motions along a found path (`params.shortcut`).

A path of the DMG (Sec. IV-F) visits grasps W_0 = Gi, W_1, ..., W_K (the principal finger on the
path's nodes, the other finger on its line along Q's y, as `search.to_motions` places them). Every
grasp of a plan shares Gi's grasp line (a translation keeps Q, a rotation turns about the grasp
line), so a grasp along the plan is (k, phi): the path grasp W_k and the angle phi about Gi's grasp
line, measured from Gi's approach. Here M is a shortest sequence, in motions, of

- translations W_i -> W_j (j > i) at a fixed phi: an edge of the path (j = i + 1), where phi lies in
  Theta of both nodes (and, when some such phi lets a pusher reach the edge's push point, at such a
  phi, as `to_motions` turns to), or a straight shortcut (j > i + 1) whose swept contacts stay on the
  object: both fingertips, every le / 2 along the way, within check_grasp's tolerance of the cloud,
  the surface there within zeta of the start contact's plane (4) (the other finger may leave it
  where f < f_relax, as `SecondaryFinger` lets it) and no less certain (f) than the least certain
  contact of the path grasps it replaces, the opening in the gripper's range, the gripper free at
  phi there (Theta, `GripperModel.free_angles`), its push point (the ray from the grasp centre
  along +t) passing (3), no less certain than the replaced edges' and reachable by a pusher at phi
  all along the push;
- rotations at a W_k from phi to phi' inside one run of Theta of W_k's node (the sweep stays free),

from (0, 0) to (K, the desired angle, or the nearest free one when it is not free at the goal node).
The search is breadth first over the number of motions on bit masks of the Theta grid (plus the
exact desired angle); among plans with as few motions it keeps a rotation as late as possible and
turns by the smaller angle. The path's nodes and edges stay those Algorithms 1 and 2 built: this
only chooses which of its grasps M stops at and where it turns.
"""

from __future__ import annotations

import numpy as np

from dmg_planner.dmg import OnlineDMG, motion_cone_ok
from dmg_planner.geometry import (
    angle_about,
    axis_angle_matrix,
    cross3,
    matrix_to_quat,
    reference_direction,
    unit,
)
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import PAD_FLAT_MIN_F, pad_fits, pad_normal, theta_runs
from dmg_planner.motions import Motion

CHUNK = 4  # grasps along a shortcut whose Theta is computed at once (the search stops at a blocked one)


def waypoints(dmg: OnlineDMG, path, Gi: Grasp) -> list[tuple[np.ndarray, np.ndarray]]:
    """The contacts (g1, g2) M passes through: Gi's, then after each edge of the path the principal
    finger on its node and the other finger on the principal's line along Q's y (Q is Gi's: a
    rotation turns about that line and keeps it)."""
    y = Gi.R[:, 1] if path.principal == 1 else -Gi.R[:, 1]
    out = [(Gi.g1.copy(), Gi.g2.copy())]
    for n, sec in zip(path.nodes[1:], path.secondary[1:], strict=True):
        pb = dmg.nodes[n].p
        sb = pb + float((sec - pb) @ y) * y
        out.append((pb.copy(), sb) if path.principal == 1 else (sb, pb.copy()))
    return out


class _Angles:
    """The angles a plan may hold: the Theta grid's phi_b = b step about Gi's grasp line from Gi's
    approach, and (last) the exact desired angle phi_d; their approaches z and x, as bit masks."""

    def __init__(self, n_theta: int, Gi: Grasp, Gd: Grasp):
        self.n, self.step = n_theta, 2 * np.pi / n_theta
        self.u = unit(Gi.g2 - Gi.g1)
        self.R0 = Gi.R
        phi_d = angle_about(self.u, Gi.R[:, 2], Gd.R[:, 2])
        self.phi = np.r_[np.arange(n_theta) * self.step, phi_d]
        self.bins = np.r_[np.arange(n_theta), int(np.round(phi_d / self.step)) % n_theta]
        Rs = axis_angle_matrix(self.u, self.phi) @ self.R0
        self.x, self.z = Rs[:, :, 0], Rs[:, :, 2]
        on_grid = abs((phi_d - self.bins[-1] * self.step + np.pi) % (2 * np.pi) - np.pi) < 1e-9
        self.desired = int(self.bins[-1]) if on_grid else n_theta  # the state of phi_d

    def R(self, phi: float) -> np.ndarray:
        return axis_angle_matrix(self.u, phi) @ self.R0

    def bits(self, ok) -> int:
        """A bit mask over the states from a bool per state (bit s: state s)."""
        return int.from_bytes(np.packbits(np.asarray(ok, bool), bitorder="little").tobytes(), "little")

    def bins_in(self, a: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The Theta grid bin of every state's approach in the frame (a, r) of a node or a finger
        (OnlineDMG.angle_bin): the desired angle's own bin there, not that of the grid state nearest
        to it, which lies up to half a bin further on and may be blocked where phi_d is free."""
        return _bins(a, r, self.z, self.step, self.n)

    def of_bins(self, mask: np.ndarray, bins: np.ndarray) -> int:
        """States whose bin (bins_in) is set in a Theta grid mask of that frame."""
        return self.bits(mask[bins])


def fewest_motions(dmg: OnlineDMG, path, Gi: Grasp, Gd: Grasp) -> tuple[list[Motion], Grasp] | None:
    """M with the fewest motions along path (module docstring), or None when no plan holds Theta at
    every grasp (then `to_motions`, which may turn through a blocked angle, is the answer)."""
    S = _Search(dmg, path, Gi, Gd)
    K, goal, M = S.K, S.goal, S.M
    if goal is None:
        return None
    levels = [[1 if k == 0 else 0 for k in range(K + 1)]]  # states reachable with at most L motions
    while not (levels[-1][K] >> goal) & 1:
        prev, nxt = levels[-1], list(levels[-1])
        for i in range(K + 1):
            for r in S.runs[i]:
                if prev[i] & r:
                    nxt[i] |= r
        for j in range(K, 0, -1):  # towards the goal first, the longest push first
            for i in range(j):
                need = prev[i] & M[j] & ~nxt[j]
                if need:
                    nxt[j] |= S.translation(i, j, need)
            if (nxt[K] >> goal) & 1:
                break
        if nxt == prev:
            return None
        levels.append(nxt)
    return _motions(S, levels)


class _Search:
    """What the search asks of a path: its grasps W, the angles A, Theta of its nodes as states (M)
    and their runs, and the translations W_i -> W_j, each worked out only as far as a question needs."""

    def __init__(self, dmg: OnlineDMG, path, Gi: Grasp, Gd: Grasp):
        self.dmg, self.path = dmg, path
        self.W = waypoints(dmg, path, Gi)
        self.A = A = _Angles(dmg.params.n_theta, Gi, Gd)
        self.K = len(self.W) - 1
        # Theta of each node in its own frame, as angle_bin reads it
        nodes = [dmg.nodes[i] for i in path.nodes]
        bins = [A.bins_in(n.a, n.r) for n in nodes]
        self.M = [A.of_bins(n.Theta, b) for n, b in zip(nodes, bins, strict=True)]
        self.runs = [[A.of_bins(r, b) for r in theta_runs(n.Theta)] for n, b in zip(nodes, bins, strict=True)]
        self.r = reference_direction(A.u)[0]  # Theta along a shortcut: finger 1's frame (u, r(u))
        self.bins_r = A.bins_in(A.u, self.r)
        self.pp: dict[tuple[int, int], int] = {}
        self.edge = []  # the path's own edges: where Theta allows and a pusher reaches all along
        for i in range(self.K):
            pp = dmg.edges[(path.nodes[i], path.nodes[i + 1])].pp
            both = self.M[i] & self.M[i + 1]
            self.edge.append(both & self._reach(i, i + 1, pp))
            self.pp[(i, i + 1)] = pp
        self.cuts: dict[tuple[int, int], list | None] = {}  # shortcut -> [states so far, C1, width, done]
        # the least certainty f under the fingertips at each path grasp: a shortcut keeps at least
        # what the path it replaces keeps (the most certain path stays clear of an uncertain patch)
        f = dmg.cloud.f_at(np.array(self.W).reshape(-1, 3)).reshape(len(self.W), 2)  # (one query)
        self.f_W = [float(x) for x in f.min(axis=1)]
        self.goal = A.desired
        M_K = self.M[self.K]
        if not (M_K >> self.goal) & 1:  # the desired angle is not free at the goal node: the nearest free one
            free = [s for s in range(A.n) if (M_K >> s) & 1]
            off = [abs((A.phi[s] - A.phi[A.desired] + np.pi) % (2 * np.pi) - np.pi) for s in free]
            self.goal = free[int(np.argmin(off))] if free else None

    def translation(self, i: int, j: int, need: int) -> int:
        """The states of `need` at which W_i -> W_j is a translation of M (exactly those)."""
        if j == i + 1:
            return self.edge[i] & need
        if (i, j) not in self.cuts:
            self.cuts[(i, j)] = self._shortcut(i, j)
        cut = self.cuts[(i, j)]
        if cut is None:
            return 0
        dmg, A = self.dmg, self.A
        while cut[0] & need and cut[3] < len(cut[1]):  # Theta along the way, a few grasps at a time
            C1, width = cut[1][cut[3] : cut[3] + CHUNK], cut[2][cut[3] : cut[3] + CHUNK]
            m = len(C1)

            def along(C1=C1, width=width, m=m) -> np.ndarray:  # the angles free at all these grasps
                free = dmg.gripper.free_angles_many(
                    dmg.cloud.collision_points, C1, np.tile(A.u, (m, 1)), np.tile(self.r, (m, 1)), width, A.n
                )
                return np.all(free, axis=0)

            key = ("along", C1.tobytes(), A.u.tobytes(), width.tobytes(), A.n)  # (r follows from u)
            cut[0] &= A.of_bins(dmg.memoized(key, along), self.bins_r)
            cut[3] += m
        return cut[0] & need

    def _reach(self, i: int, j: int, pp: int) -> int:
        """States from which a pusher can reach push point pp all along the translation W_i -> W_j
        (every state without params.pusher_reach)."""
        if not self.dmg.params.pusher_reach:
            return (1 << (self.A.n + 1)) - 1
        A, Wi, Wj = self.A, self.W[i], self.W[j]

        def states() -> int:
            c = self.dmg.cloud.points[pp] - (Wi[0] + Wi[1]) / 2
            t = Wj[0] - Wi[0]  # both fingers move by t (Q fixed)
            n = pad_normal(self.dmg.cloud, pp, t)
            return A.bits(self.dmg.gripper.pusher_can_push(c, t, n, A.x, A.z))

        # (the same pushes recur in replans on a stored graph: the key holds all it reads)
        key = (
            "reach",
            int(pp),
            Wi[0].tobytes(),
            Wi[1].tobytes(),
            Wj[0].tobytes(),
            A.x.tobytes(),
            A.z.tobytes(),
        )
        return self.dmg.memoized(key, states)

    def _shortcut(self, i: int, j: int) -> list | None:
        """The straight push W_i -> W_j before its Theta along the way: None when its swept contacts
        leave the object, its opening the gripper's range or its push point fails (3)."""
        dmg, W = self.dmg, self.W
        t = W[j][0] - W[i][0]  # both fingers move by t (Q fixed)
        if np.linalg.norm(t) < 1e-9:
            return None
        f_min = min(self.f_W[i : j + 1])
        p = dmg.params
        key = (  # what the straight push's geometry depends on (shortcuts between graph nodes recur in replans)
            "straight", W[i][0].tobytes(), W[i][1].tobytes(), W[j][0].tobytes(), W[j][1].tobytes(),
            self.A.u.tobytes(), self.path.principal, f_min, p.le, p.zeta, p.f_relax, p.f_certain, p.xi,
            p.xi_uncertain, p.tnp, p.pusher_reach,
        )  # fmt: skip
        found = dmg.memoized(key, lambda: self._straight(i, j, t, f_min))
        if found is None:
            return None
        pp, C1, width = found
        if dmg.cloud.f[pp] < min(dmg.cloud.f[self.pp[(k, k + 1)]] for k in range(i, j)):
            return None  # it would press where the path's pushes are surer of the object
        self.pp[(i, j)] = pp
        return [self.M[i] & self.M[j] & self._reach(i, j, pp), C1, width, 0]

    def _straight(self, i: int, j: int, t: np.ndarray, f_min: float) -> tuple | None:
        """(push point, swept contacts, openings) of the straight push W_i -> W_j by t, or None when its
        swept contacts leave the object or its opening the gripper's range, or its push point fails (3)
        or has no room for the pusher's pad (gripper.pad_fits, with params.pusher_reach)."""
        dmg, W = self.dmg, self.W
        swept = _swept(dmg, self.path, W, self.A, i, j, f_min)
        if swept is None:
            return None
        pp = int(dmg.cloud.push_point(W[i][0][None], W[i][1][None], t[None])[0])
        if pp < 0 or not motion_cone_ok(dmg.cloud, dmg.params, np.array([pp]), t[None])[0]:
            return None
        if dmg.params.pusher_reach and not pad_room(dmg, pp, t):
            return None  # the pusher's pad has no room at the push point
        return pp, *swept


def pad_room(dmg: OnlineDMG, pp: int, t: np.ndarray) -> bool:
    """gripper.pad_fits at push point pp with the pad laid for the translation t (pad_normal); where
    the pad lies on the cloud's own normal (a flat face) the answer depends on pp alone and is kept
    with the graph's memo, for the next requests and the working copies."""
    fits = lambda: pad_fits(dmg.cloud, pp, pad_normal(dmg.cloud, pp, t))  # noqa: E731
    return dmg.memoized(("pad_fits", pp), fits) if dmg.cloud.f[pp] >= PAD_FLAT_MIN_F else fits()


def _bins(a: np.ndarray, r: np.ndarray, Z: np.ndarray, step: float, n: int) -> np.ndarray:
    """OnlineDMG.angle_bin at every row of Z, at once."""
    theta = np.arctan2(Z @ cross3(a, r), Z @ r) % (2 * np.pi)
    return np.round(theta / step).astype(int) % n


def _swept(dmg: OnlineDMG, path, W, A: _Angles, i: int, j: int, f_min: float):
    """Finger 1's contacts and the openings every le / 2 inside the straight push W_i -> W_j, or None
    when a swept contact leaves the object, touches it where f < f_min or the opening leaves its
    range (module docstring)."""
    cloud, params, gripper = dmg.cloud, dmg.params, dmg.gripper
    length = float(np.linalg.norm(W[j][0] - W[i][0]))
    n = int(np.ceil(length / (params.le / 2)))
    s = (np.arange(1, n) / n)[:, None]
    if len(s) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    C1 = W[i][0] + s * (W[j][0] - W[i][0])
    C2 = W[i][1] + s * (W[j][1] - W[i][1])
    width = (C2 - C1) @ A.u
    if np.any(width < gripper.min_opening) or np.any(width > gripper.max_opening):
        return None
    tol = max(0.003, 3 * cloud.spacing)  # check_grasp's: a fingertip this far off is off the object
    secondary = 2 if path.principal == 1 else 1
    for finger, C, start in ((1, C1, W[i][0]), (2, C2, W[i][1])):
        d, near = cloud.nearest(C)
        planar = np.abs((cloud.points[near] - start) @ A.u) < params.zeta
        if finger == secondary:
            planar |= cloud.f[near] < params.f_relax
        if np.any(d > tol) or not np.all(planar) or np.any(cloud.f[near] < f_min):
            return None
    return C1, width


def _motions(S: _Search, levels: list[list[int]]) -> tuple[list[Motion], Grasp]:
    """Back from (K, goal) through the levels: the motions and the final grasp."""
    A, W = S.A, S.W
    steps = []
    k, s, L = S.K, S.goal, len(levels) - 1
    while L > 0:
        prev = levels[L - 1]
        L -= 1
        if (prev[k] >> s) & 1:
            continue
        run = next(r for r in S.runs[k] if (r >> s) & 1)
        turns = [t for t in range(A.n + 1) if t != s and ((prev[k] & run) >> t) & 1]
        if turns:  # a rotation as late as possible, by the smaller angle
            t = min(turns, key=lambda t: abs(_turn(A, run, t, s)))
            steps.append(Motion("rotation", angle=_turn(A, run, t, s)))
            s = t
        else:
            i = next(i for i in range(k) if (prev[i] >> s) & 1 and S.translation(i, k, 1 << s))
            steps.append(_translation(S.dmg, S.path, W, i, k, S.pp[(i, k)]))
            k = i
    return steps[::-1], Grasp(W[S.K][0], W[S.K][1], matrix_to_quat(A.R(A.phi[S.goal])))


def _turn(A: _Angles, run: int, s: int, t: int) -> float:
    """The signed rotation from state s to state t inside their run (the way that stays in it)."""
    if run & ((1 << A.n) - 1) == (1 << A.n) - 1:  # the whole circle is free: the shorter way
        return float((A.phi[t] - A.phi[s] + np.pi) % (2 * np.pi) - np.pi)
    # the run's first bin: one whose predecessor is blocked; angles measured from it stay in the run
    first = next(b for b in range(A.n) if (run >> b) & 1 and not (run >> ((b - 1) % A.n)) & 1)
    pos = (A.phi[[s, t]] - first * A.step + A.step / 2) % (2 * np.pi)
    return float(pos[1] - pos[0])


def _translation(dmg: OnlineDMG, path, W, i: int, j: int, pp: int) -> Motion:
    """The translation W_i -> W_j with push point pp: an edge's certainty g, or g of (na, nb, pp)."""
    na, nb = path.nodes[i], path.nodes[j]
    g = dmg.edges[(na, nb)].g if j == i + 1 else dmg._g(dmg.nodes[na], dmg.nodes[nb], pp)
    return Motion(
        "translation",
        finger1=np.array(W[j][0], float),
        finger2=np.array(W[j][1], float),
        push_point=dmg.cloud.points[pp].copy(),
        push_direction=-unit(dmg.nodes[nb].p - dmg.nodes[na].p),
        certainty=float(g),
    )

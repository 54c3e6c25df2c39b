"""OnlineDMG: the directed Dexterous Manipulation Graph grown online (Algorithms 1 and 2).

Nodes <p, Theta> for single fingers, components with frames Sigma_C (x axis: the surface normal, the
grasp line for the grasp's own components), directed edges that exist only where the push point of
the translation passes the motion-cone test (3), edge certainty g. The graph is kept between requests
on the same object; each request adds the nodes of its initial and desired grasps and grows the graph
from the initial ones until the desired ones are reachable.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.exceptions import GraspError
from dmg_planner.geometry import angle_about, cross3, norm3, reference_direction, unit
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel, roll_bins, theta_runs
from dmg_planner.params import DMGParams

LINE_COS = np.cos(np.radians(10.0))  # opposite nodes lie this close to the grasp line
NORMAL_COS = np.cos(np.radians(20.0))  # components merge only when their normals agree this well


def motion_cone_ok(cloud: ObjectCloud, params: DMGParams, pp: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Test (3): |n_p . t/|t|| >= xi tnp for push point indices pp (-1: none) and translations t."""
    pp, t = np.atleast_1d(pp), np.atleast_2d(t)
    res = np.zeros(len(pp), bool)
    ok = pp >= 0
    if ok.any():
        n_p, f_pp = cloud.normals[pp[ok]], cloud.f[pp[ok]]
        xi = np.where(f_pp >= params.f_certain, params.xi, params.xi_uncertain)
        res[ok] = np.abs(np.sum(n_p * unit(t[ok]), axis=1)) >= xi * params.tnp
    return res


@dataclass
class Node:
    """A DMG node <p, Theta> of one finger, with its grasp line a (towards the other finger)."""

    id: int
    p: np.ndarray
    a: np.ndarray
    r: np.ndarray  # angle-zero direction of Theta
    Theta: np.ndarray  # bool mask over the Theta grid
    p_opp: np.ndarray  # where the other finger touches
    width: float
    f: float
    comp: int  # the component it was created in (see OnlineDMG.find)
    Phi: np.ndarray  # expandable angles (bool mask over the be directions)
    opposite: int | None = None


@dataclass
class Edge:
    """A directed edge e_{na nb}: finger translation t = pb - pa with its push point and certainty g."""

    a: int
    b: int
    length: float
    pp: int  # index of the push point in the cloud
    g: float


@dataclass
class Component:
    """A DMG component: its frame Sigma_C (x: normal of the sliding plane, y: first expansion direction)."""

    x: np.ndarray
    y: np.ndarray
    count: int = 1
    fixed: bool = False  # x is the grasp line (set by EXPANDNODEWITHOPPOSITE)


@dataclass
class TaskNodes:
    """The four nodes of one request: ni1, ni2 (initial) and nd1, nd2 (desired)."""

    ni1: int
    ni2: int
    nd1: int
    nd2: int


@dataclass
class GrowStats:
    """What one call of grow() did."""

    iterations: int = 0
    expansions: int = 0
    reached: bool = False
    stopped: bool = False  # stop() ended the loop (a time budget, a shutdown)


@dataclass
class OnlineDMG:
    """The online DMG of one object: its cloud, gripper, parameters and the graph grown so far."""

    cloud: ObjectCloud
    gripper: GripperModel
    params: DMGParams
    nodes: list[Node] = field(default_factory=list)
    edges: dict[tuple[int, int], Edge] = field(default_factory=dict)
    out: dict[int, list[int]] = field(default_factory=dict)
    comps: dict[int, Component] = field(default_factory=dict)
    parent: list[int] = field(default_factory=list)  # union-find over component ids
    queue: deque = field(default_factory=deque)
    queue_single: deque = field(default_factory=deque)  # queued nodes without an opposite (see grow)
    backlog: deque = field(default_factory=deque)  # the frontier left by earlier requests
    visited: set = field(default_factory=set)
    desired: set = field(default_factory=set)  # ids of desired nodes: never expanded

    def __post_init__(self):
        self._touched: list[int] = []
        self._fresh: set[int] = set()  # nodes created (and queued) by the current iteration
        self._P = np.zeros((max(64, len(self.nodes)), 3))  # the nodes' p and a, as arrays
        self._A = np.zeros_like(self._P)
        for n in self.nodes:
            self._P[n.id], self._A[n.id] = n.p, n.a
        # what depends on the cloud, the gripper and its key alone (a grasp's free angles, a face
        # patch's axis): kept across requests, shared with working copies, never stored
        self._memo: dict = {}

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("_P", None)
        state.pop("_A", None)
        state.pop("_touched", None)
        state.pop("_fresh", None)
        state.pop("_memo", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        for name in ("queue_single", "backlog"):
            self.__dict__.setdefault(name, deque())
        self.__post_init__()

    # ---------- bookkeeping ----------

    def stats(self) -> dict:
        """Sizes of the graph: nodes, directed edges, components (that hold at least one node)."""
        roots = {self.find(n.comp) for n in self.nodes}
        return {"nodes": len(self.nodes), "edges": len(self.edges), "components": len(roots)}

    def find(self, c: int) -> int:
        """The current component of component id c (union-find with path halving)."""
        parent = self.parent
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    def comp_of(self, n: int) -> int:
        """The current component of node n."""
        return self.find(self.nodes[n].comp)

    def _new_component(self, x: np.ndarray, y: np.ndarray | None = None, fixed: bool = False) -> int:
        cid = len(self.parent)
        self.parent.append(cid)
        x = unit(x)
        y = reference_direction(x)[0] if y is None else unit(y - (y @ x) * x)
        self.comps[cid] = Component(x, y, 1, fixed)
        return cid

    def _merge(self, ca: int, cb: int) -> int:
        """Ca <- Ca U Cb, its frame updated (x: the count-weighted normal unless fixed)."""
        ra, rb = self.find(ca), self.find(cb)
        if ra == rb:
            return ra
        A, B = self.comps[ra], self.comps[rb]
        if B.fixed and not A.fixed:
            ra, rb, A, B = rb, ra, B, A
        if not A.fixed:
            xb = B.x if B.x @ A.x >= 0 else -B.x
            A.x = unit(A.count * A.x + B.count * xb)
            A.y = unit(A.y - (A.y @ A.x) * A.x)
        A.count += B.count
        self.parent[rb] = ra
        del self.comps[rb]
        return ra

    def set_axis(self, c: int, x: np.ndarray) -> None:
        """Ca.setAxis(lg): the component's x axis becomes the grasp line."""
        C = self.comps[self.find(c)]
        C.x = unit(x)
        C.y = unit(C.y - (C.y @ C.x) * C.x) if abs(C.y @ C.x) < 0.99 else reference_direction(C.x)[0]
        C.fixed = True

    def directions(self, c: int, phis: np.ndarray) -> np.ndarray:
        """Unit directions R_x(phi) y of component c's frame for the expansion angle indices phis."""
        C = self.comps[self.find(c)]
        ang = 2 * np.pi * np.asarray(phis) / self.params.be
        return np.cos(ang)[:, None] * C.y + np.sin(ang)[:, None] * cross3(C.x, C.y)

    def remove_expandable_angle(self, n: Node, d: np.ndarray) -> None:
        """n.removeExpandableAngle(phi + pi): drop the angle of n's component nearest to -d."""
        C = self.comps[self.find(n.comp)]
        ang = np.arctan2(-d @ cross3(C.x, C.y), -d @ C.y)
        k = int(np.round(ang / (2 * np.pi / self.params.be))) % self.params.be
        n.Phi[k] = False

    def nodes_near(self, q: np.ndarray, radius: float, a: np.ndarray | None = None) -> list[int]:
        """Ids of nodes within radius of q (whose grasp line agrees with a, when given)."""
        n = len(self.nodes)
        if n == 0:
            return []
        d = np.linalg.norm(self._P[:n] - q, axis=1)
        ids = (d < radius).nonzero()[0].tolist()
        if a is not None:
            ids = [i for i in ids if self.nodes[i].a @ a > NORMAL_COS]
        return ids

    def nodes_near_many(self, Q: np.ndarray, radius: float, A: np.ndarray) -> list[list[int]]:
        """nodes_near(Q[k], radius, A[k]) for each row k, in one batch."""
        n = len(self.nodes)
        if n == 0:
            return [[] for _ in range(len(Q))]
        close = np.linalg.norm(self._P[None, :n] - Q[:, None], axis=2) < radius
        close &= (A @ self._A[:n].T) > NORMAL_COS
        out = [[] for _ in range(len(Q))]
        for k, i in zip(*(x.tolist() for x in close.nonzero()), strict=True):  # row by row, ids ascending
            out[k].append(i)
        return out

    def shift(self, na: Node, nb: Node) -> int:
        """Grid bins to roll Theta_a by so that it is expressed in nb's angle frame."""
        if na.r @ nb.r > 0.9999 and na.a @ nb.a > 0.9999:
            return 0
        step = 2 * np.pi / self.params.n_theta
        return int(np.round(angle_about(nb.a, nb.r, na.r) / step)) % self.params.n_theta

    def overlap(self, na: Node, nb: Node) -> bool:
        """Theta_a intersect Theta_b is not empty (in nb's frame)."""
        return bool(np.any(roll_bins(na.Theta, self.shift(na, nb)) & nb.Theta))

    def angle_bin(self, n: Node, z: np.ndarray) -> int:
        """The Theta grid bin of approach direction z at node n."""
        step = 2 * np.pi / self.params.n_theta
        return int(np.round(angle_about(n.a, n.r, z) / step)) % self.params.n_theta

    # ---------- nodes ----------

    def _theta(self, p: np.ndarray, a: np.ndarray, r: np.ndarray, width: float) -> np.ndarray:
        return self.gripper.free_angles(self.cloud.collision_points, p, a, r, width, self.params.n_theta)

    def _add_node(self, p, a, r, Theta, p_opp, width, f, comp) -> Node:
        nid = len(self.nodes)
        node = Node(nid, p, a, r, Theta, p_opp, width, f, comp, np.ones(self.params.be, bool))
        self.nodes.append(node)
        if nid >= len(self._P):
            self._P = np.r_[self._P, np.zeros_like(self._P)]
            self._A = np.r_[self._A, np.zeros_like(self._A)]
        self._P[nid], self._A[nid] = p, a
        self.out[nid] = []
        return node

    def create_nodes(
        self,
        pb: np.ndarray,
        a: np.ndarray,
        axis: np.ndarray | None = None,
        j: int | None = None,
        free: np.ndarray | None = None,
        f: float | None = None,
    ) -> list[Node]:
        """The nodes <pb, Theta_x> for each disjoint angle set Theta_x of a finger at pb (grasp line a).

        Each gets a new (temporary) component whose x axis is `axis` (default a) and is queued. j is
        the index of pb's opposite point, free its Theta and f its certainty, when already computed.
        """
        r = reference_direction(a)[0]
        if j is None:
            j = int(self.cloud.opposite(pb, a, self.gripper.max_opening)[0])
        if j < 0:
            return []
        p_opp = self.cloud.points[j]
        width = float((p_opp - pb) @ a)
        if not self.gripper.min_opening <= width <= self.gripper.max_opening:
            return []
        f = float(self.cloud.f_at(pb)[0]) if f is None else f
        made = []
        for Theta in theta_runs(self._theta(pb, a, r, width) if free is None else free):
            c = self._new_component(a if axis is None else axis)
            node = self._add_node(pb, a, r, Theta, p_opp, width, f, c)
            self.queue.append(node.id)
            made.append(node)
        return made

    def check_grasp(self, G: Grasp, desired: bool, thetas: bool = True) -> list[np.ndarray]:
        """GraspError unless G lies on the object, fits the gripper and (thetas) its gripper is free of
        the cloud at its own angle; returns the Theta runs holding that angle (finger 1, finger 2)."""
        d, _ = self.cloud.nearest(np.array([G.g1, G.g2]))
        tol = max(0.003, 3 * self.cloud.spacing)
        for name, di in (("g1", d[0]), ("g2", d[1])):
            if di > tol:
                raise GraspError(f"{name} is {di * 1000:.1f} mm off the object (at most {tol * 1000:.1f} mm)")
        if not self.gripper.min_opening <= G.width <= self.gripper.max_opening + 1e-9:
            raise GraspError(
                f"opening {G.width * 1000:.1f} mm outside the gripper's range "
                f"[{self.gripper.min_opening * 1000:.0f}, {self.gripper.max_opening * 1000:.0f}] mm"
            )
        G.check_line()
        if not thetas:
            return []
        thetas = []
        A = np.array([G.line, -G.line])
        R = reference_direction(A)
        P, n_theta = self.cloud.collision_points, self.params.n_theta
        key = ("free", G.g1.tobytes(), G.g2.tobytes(), n_theta)
        both = self._memo.get(key)
        if both is None:
            both = self.gripper.free_angles_many(
                P, np.array([G.g1, G.g2]), A, R, np.full(2, G.width), n_theta
            )
            self._memo[key] = both
        for a, r, free, sign in zip(A, R, both, (1, -1), strict=True):
            k = self.angle_bin_raw(a, r, G.R[:, 2])
            Theta = next((m for m in theta_runs(free) if m[k]), None)
            if Theta is None:  # refused: a plan from or to it would start or end in a collision
                raise GraspError(self._collision_message(free, k, sign, "desired" if desired else "initial"))
            thetas.append(Theta)
        return thetas

    def _collision_message(self, free: np.ndarray, k: int, sign: int, which: str) -> str:
        """Why a grasp at Theta bin k is refused, with the nearest free angle (sign -1: seen from finger 2)."""
        step = self.params.theta_step_deg
        msg = (
            f"the {which} grasp's gripper collides with the object at its own angle "
            f"(Theta bin {k}, {k * step:g} deg on a {step:g} deg grid, contact_tol "
            f"{self.gripper.contact_tol * 1000:.1f} mm)"
        )
        if not free.any():
            return msg + "; no angle about its grasp line is free"
        n = len(free)
        off = (np.flatnonzero(free) - k + n // 2) % n - n // 2  # signed bin offsets, in [-n/2, n/2)
        best = int(off[np.argmin(np.abs(off))])
        return msg + f"; the nearest free angle is {sign * best * step:+g} deg from it about g2 - g1"

    def grasp_nodes(
        self, G: Grasp, desired: bool, toward: np.ndarray | None = None, thetas: list | None = None
    ) -> tuple[int, int]:
        """Nodes n1, n2 of a grasp (Sec. IV-B): grasp line as normal, f = 1, opposite of each other."""
        thetas = thetas if thetas is not None else self.check_grasp(G, desired)
        p1, p2 = G.g1, G.g2
        if desired and not self.params.final_approach:  # the paper: nodes lie on cloud points
            p1 = self.cloud.points[self.cloud.nearest(G.g1)[1][0]]
            p2 = self.cloud.points[self.cloud.nearest(G.g2)[1][0]]
        lg = G.line
        ids = []
        for p, q, a, Theta in ((p1, p2, lg, thetas[0]), (p2, p1, -lg, thetas[1])):
            r = reference_direction(a)[0]
            y = None if toward is None or np.linalg.norm(toward) < 1e-9 else toward
            c = self._new_component(a, y, fixed=True)
            node = self._add_node(p, a, r, Theta, q, G.width, 1.0, c)
            if desired:
                self.desired.add(node.id)
            ids.append(node.id)
        self.nodes[ids[0]].opposite, self.nodes[ids[1]].opposite = ids[1], ids[0]
        return ids[0], ids[1]

    def angle_bin_raw(self, a: np.ndarray, r: np.ndarray, z: np.ndarray) -> int:
        """The Theta grid bin of approach z about axis a from r."""
        step = 2 * np.pi / self.params.n_theta
        return int(np.round(angle_about(a, r, z) / step)) % self.params.n_theta

    # ---------- edges ----------

    def _g(self, na: Node, nb: Node, pp: int) -> float:
        al = self.params.alpha
        return float(al * (na.f + nb.f) / 2 + (1 - al) * self.cloud.f[pp])

    def _add_edge(self, a: int, b: int, pp: int) -> bool:
        if (a, b) in self.edges or a == b:
            return False
        na, nb = self.nodes[a], self.nodes[b]
        self.edges[(a, b)] = Edge(a, b, norm3(nb.p - na.p), int(pp), self._g(na, nb, pp))
        self.out[a].append(b)
        return True

    def reach_ok(self, starts: list[Node], pp: np.ndarray) -> np.ndarray:
        """Beyond the paper: for each start node and push point index, whether some approach angle in the
        node's Theta lets a pusher reach the push point (GripperModel.pusher_can_reach: not beside the
        holding fingers while behind their tips). An edge whose push no pusher can reach is no edge."""
        out = np.zeros(len(starts), bool)
        ok = np.flatnonzero(np.asarray(pp) >= 0)
        if len(ok) == 0:
            return out
        nodes = [starts[i] for i in ok]
        A, R = np.array([n.a for n in nodes]), np.array([n.r for n in nodes])
        c = self.cloud.points[np.asarray(pp)[ok]] - np.array([(n.p + n.p_opp) / 2 for n in nodes])
        # at angle theta the approach is z = cos r + sin (a x r) and x = a x z = cos (a x r) - sin r
        cr, cs = np.sum(c * R, axis=1)[:, None], np.sum(c * np.cross(A, R), axis=1)[:, None]
        cos, sin = self._cos_sin()
        free = self.gripper.pusher_can_reach_at(cos * cs - sin * cr, cos * cr + sin * cs)  # (starts, angles)
        out[ok] = np.any(free & np.array([n.Theta for n in nodes]), axis=1)
        return out

    def _cos_sin(self) -> tuple[np.ndarray, np.ndarray]:
        """cos and sin of the Theta grid's angles, (1, n_theta) each."""
        ang = 2 * np.pi * np.arange(self.params.n_theta) / self.params.n_theta
        return np.cos(ang)[None], np.sin(ang)[None]

    def connect(self, pairs: list[tuple[int, int]], check_planar: bool = True) -> list[bool]:
        """Lines 18-30 of Algorithm 2 for pairs (na, nx): (4), Theta overlap, push points, (3), merge."""
        result = [False] * len(pairs)
        cand = []
        for i, (a, x) in enumerate(pairs):
            na, nx = self.nodes[a], self.nodes[x]
            if norm3(nx.p - na.p) < 1e-6:
                continue
            if check_planar:  # (4) in the frames of both components, whose normals must agree
                Ca, Cx = self.comps[self.find(na.comp)], self.comps[self.find(nx.comp)]
                if (
                    abs(Ca.x @ (nx.p - na.p)) >= self.params.zeta
                    or abs(Cx.x @ (nx.p - na.p)) >= self.params.zeta
                ):
                    continue
                if abs(Ca.x @ Cx.x) < NORMAL_COS:
                    continue
            if self.overlap(na, nx):
                cand.append(i)
        if not cand:
            return result
        A = np.array([self.nodes[pairs[i][0]].p for i in cand])
        X = np.array([self.nodes[pairs[i][1]].p for i in cand])
        A_opp = np.array([self.nodes[pairs[i][0]].p_opp for i in cand])
        X_opp = np.array([self.nodes[pairs[i][1]].p_opp for i in cand])
        t = X - A
        tt = np.concatenate((t, -t))
        pp = self.cloud.push_point(np.concatenate((A, X)), np.concatenate((A_opp, X_opp)), tt)
        ok = motion_cone_ok(self.cloud, self.params, pp, tt)
        if self.params.pusher_reach:
            starts = [self.nodes[pairs[i][0]] for i in cand] + [self.nodes[pairs[i][1]] for i in cand]
            ok &= self.reach_ok(starts, pp)
        m = len(cand)
        for j, i in enumerate(cand):
            a, x = pairs[i]
            added = False
            if ok[j]:
                added |= self._add_edge(a, x, pp[j])
            if ok[m + j]:
                added |= self._add_edge(x, a, pp[m + j])
            if added or (a, x) in self.edges or (x, a) in self.edges:
                self._merge(self.nodes[a].comp, self.nodes[x].comp)
                result[i] = True
        return result

    # ---------- Algorithm 2 ----------

    def expand_node(self, a: int, D: np.ndarray, axis: np.ndarray | None = None) -> list[list[int]]:
        """EXPANDNODE(na, phi) for each direction row of D; returns N_x for each direction."""
        return self.expand_nodes([(a, D, axis)])[0]

    def expand_nodes(self, jobs: list[tuple[int, np.ndarray, np.ndarray | None]]) -> list[list[list[int]]]:
        """EXPANDNODE for several (node, directions, axis) jobs at once (the two fingers of a grasp).

        The jobs are independent (other faces, other components), so their ray casts, Theta and push
        points are computed in single batches; the steps of Algorithm 2 then run job by job.
        """
        lam, le = self.params.lam_m, self.params.le
        targets = np.concatenate([self.nodes[a].p + le * D for a, D, _ in jobs])
        _, idx = self.cloud.nearest(targets)  # (5): the nearest point of Po
        Pb = self.cloud.points[idx]
        if self.params.surface_projection:  # beyond the paper: onto the tangent plane of that point
            Nq = self.cloud.normals[idx]
            Pb = targets - np.sum((targets - Pb) * Nq, axis=1, keepdims=True) * Nq
        Ab = -self.cloud.normals[idx]
        owner_job, k0 = [], 0
        for j, (_, D, axis) in enumerate(jobs):
            if axis is not None:
                Ab[k0 : k0 + len(D)] = axis
            owner_job += [j] * len(D)
            k0 += len(D)
        # nodes near pb with another grasp line are other contacts (a curved or other face)
        n0 = len(self.nodes)
        near0 = self.nodes_near_many(Pb, lam, Ab)

        def near(k: int) -> list[int]:  # nodes_near(Pb[k], lam, Ab[k]): those made in this loop added
            if len(self.nodes) == n0:
                return near0[k]
            made = n0 + (np.linalg.norm(self._P[n0 : len(self.nodes)] - Pb[k], axis=1) < lam).nonzero()[0]
            return near0[k] + [i for i in made.tolist() if self.nodes[i].a @ Ab[k] > NORMAL_COS]

        fresh = [k for k in range(len(Pb)) if not near0[k]]
        J = self.cloud.opposite(Pb[fresh], Ab[fresh], self.gripper.max_opening)
        opp = {k: int(j) for k, j in zip(fresh, J, strict=True)}
        thetas, certainty = {}, {}
        ok = [k for k in fresh if opp[k] >= 0]
        if ok:  # Theta of every new point in one batch
            W = np.sum((self.cloud.points[[opp[k] for k in ok]] - Pb[ok]) * Ab[ok], axis=1)
            free = self.gripper.free_angles_many(
                self.cloud.collision_points,
                Pb[ok],
                Ab[ok],
                reference_direction(Ab[ok]),
                W,
                self.params.n_theta,
            )
            thetas = dict(zip(ok, free, strict=True))
            certainty = dict(zip(ok, self.cloud.f_at(Pb[ok]).tolist(), strict=True))
        pairs, owner = [], []
        for k in range(len(Pb)):
            a, D, axis = jobs[owner_job[k]]
            na = self.nodes[a]
            d = D[k - sum(len(jobs[i][1]) for i in range(owner_job[k]))]
            pb, ab = Pb[k], Ab[k]
            if k in opp and not near(k):
                made = self.create_nodes(pb, ab, axis, opp[k], thetas.get(k), certainty.get(k))
                self._fresh.update(n.id for n in made)
            Nx = [x for x in near(k) if x != a]
            self._touched.extend(Nx)
            for x in Nx:  # line 15 of Algorithm 2: nodes reached and not yet visited are queued
                if x not in self.visited and x not in self.desired and x not in self._fresh:
                    self.queue.append(x)
            C = self.comps[self.find(na.comp)]
            if abs(C.x @ (pb - na.p)) < self.params.zeta:  # (4)
                for x in Nx:
                    self.remove_expandable_angle(self.nodes[x], d)
                    pairs.append((a, x))
                    owner.append(k)
        joined = self.connect(pairs)
        out = [[[] for _ in range(len(D))] for _, D, _ in jobs]
        starts = np.cumsum([0] + [len(D) for _, D, _ in jobs])
        for (_, x), k, good in zip(pairs, owner, joined, strict=True):
            if good:
                j = owner_job[k]
                out[j][k - starts[j]].append(x)
        return out

    def expand_node_with_opposite(self, a: int, phis: np.ndarray) -> int:
        """EXPANDNODEWITHOPPOSITE(na, phi) for all phis; returns the number of EXPANDNODE calls."""
        na = self.nodes[a]
        b = na.opposite
        nb = self.nodes[b]
        lg = unit(nb.p - na.p)
        self.set_axis(na.comp, lg)
        self.set_axis(nb.comp, -lg)
        D = self.directions(na.comp, phis)
        Na, Nb = self.expand_nodes([(a, D, lg), (b, D, -lg)])
        for xs, ys in zip(Na, Nb, strict=True):  # assignOpposites, based on Ca, Cb
            for x in xs:
                nx = self.nodes[x]
                if nx.opposite is not None:
                    continue
                for y in ys:
                    ny = self.nodes[y]
                    if ny.opposite is not None:
                        continue
                    w = ny.p - nx.p
                    if not self.gripper.min_opening <= norm3(w) <= self.gripper.max_opening:
                        continue
                    if unit(w) @ lg < LINE_COS:
                        continue
                    mirrored = ny.Theta[(-np.arange(len(ny.Theta))) % len(ny.Theta)]  # theta about -lg
                    if np.any(mirrored & nx.Theta):
                        nx.opposite, ny.opposite = y, x
                        break
        return 2 * len(phis)

    def approach_goal(self, new: list[int], tasks: list[TaskNodes]) -> None:
        """Final approach (beyond the paper): nodes near a desired node try a direct edge to it."""
        if not self.params.final_approach:
            return
        R = self.params.goal_radius_m
        for t in tasks:
            for d in (t.nd1, t.nd2):
                pd = self.nodes[d].p
                pairs = []
                for x in new:
                    nx = self.nodes[x]
                    if x in self.desired or norm3(nx.p - pd) >= R or (x, d) in self.edges:
                        continue
                    if nx.a @ self.nodes[d].a < LINE_COS:
                        continue
                    pairs.append((x, d))
                if pairs:
                    self.connect(pairs)

    # ---------- Algorithm 1 ----------

    def add_task(self, Gi: Grasp, Gd: Grasp, thetas: tuple[list, list] | None = None) -> TaskNodes:
        """Lines 1-8 of Algorithm 1: the nodes of Gi and Gd, ni1 queued first; reuse of the stored graph.

        thetas: what check_grasp returned for Gi and Gd, when the caller has checked them already.
        """
        self.check_grasp(Gi, desired=False, thetas=False)  # validate both before changing the graph
        self.check_grasp(Gd, desired=True, thetas=False)
        toward = Gd.g1 - Gi.g1
        toward = toward - (toward @ Gi.line) * Gi.line
        along = self.patch_axis(Gi.g1, Gi.line)
        if along is not None:  # an elongated face (a handle): expand along it, towards the goal
            toward = along if along @ toward >= 0 else -along
        reused_i, reused_d = self.stored_grasp_nodes(Gi), self.stored_grasp_nodes(Gd)
        if reused_i is not None:
            ni1, ni2 = reused_i
            self.desired -= {ni1, ni2}  # a stored desired node becomes a start: it may be expanded now
        else:
            ni1, ni2 = self.grasp_nodes(Gi, desired=False, toward=toward, thetas=thetas and thetas[0])
        if reused_d is not None:
            nd1, nd2 = reused_d
        else:
            nd1, nd2 = self.grasp_nodes(Gd, desired=True, thetas=thetas and thetas[1])
        task = TaskNodes(ni1, ni2, nd1, nd2)
        # this request's own expansion goes first; the frontier of earlier requests waits behind it
        self.backlog.extend(self.queue)
        self.backlog.extend(self.queue_single)
        self.queue.clear()
        self.queue_single.clear()
        self.queue.append(ni1)
        # reuse: connect the new nodes to stored nodes within le (the same tests as any edge)
        fresh = [
            n
            for n, old in ((ni1, reused_i), (ni2, reused_i), (nd1, reused_d), (nd2, reused_d))
            if old is None
        ]
        for n in fresh:  # stored grasp nodes reused as they are keep their edges
            near = [
                x for x in self.nodes_near(self.nodes[n].p, self.params.le) if x not in (ni1, ni2, nd1, nd2)
            ]
            near = [x for x in near if self.nodes[x].a @ self.nodes[n].a > LINE_COS]
            if near:
                self.connect([(n, x) for x in near])
        return task

    def patch_axis(self, p: np.ndarray, a: np.ndarray) -> np.ndarray | None:
        """The long axis of the face patch around p (normal -a), when it is clearly elongated, else None.

        The patch: cloud points within 2.5 le of p on the same plane (normal within 10 degrees, zeta
        from the plane). Beyond the paper: Sigma_C's y axis is otherwise arbitrary.
        """
        key = ("patch", p.tobytes(), a.tobytes(), self.params.le, self.params.zeta)
        return self.memoized(key, lambda: self._patch_axis(p, a))

    def memoized(self, key: tuple, compute):
        """compute(), once per key: for what depends on the cloud, the gripper and the key alone (kept
        across requests and shared with working copies, as the free angles and the face patches)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    def _patch_axis(self, p: np.ndarray, a: np.ndarray) -> np.ndarray | None:
        idx = np.sort(self.cloud.tree.query_ball_point(p, 2.5 * self.params.le))  # not the tree's order
        if len(idx) < 10:
            return None
        Q, Nq = self.cloud.points[idx], self.cloud.normals[idx]
        on = (Nq @ -a > np.cos(np.radians(10))) & (np.abs((Q - p) @ a) < self.params.zeta)
        if on.sum() < 10:
            return None
        X = Q[on] - Q[on].mean(axis=0)
        X = X - np.outer(X @ a, a)
        w, V = np.linalg.eigh(X.T @ X)
        if w[2] < 4 * w[1]:  # not elongated: keep the direction to the goal
            return None
        return unit(V[:, 2] - (V[:, 2] @ a) * a)

    def stored_grasp_nodes(self, G: Grasp) -> tuple[int, int] | None:
        """Stored opposite nodes at G's contacts (within 1 mm) whose Theta holds G's angle, if any."""
        z = G.R[:, 2]
        for x in self.nodes_near(G.g1, 0.001):
            n1 = self.nodes[x]
            if n1.opposite is None or n1.a @ G.line < LINE_COS or not n1.Theta[self.angle_bin(n1, z)]:
                continue
            n2 = self.nodes[n1.opposite]
            if np.linalg.norm(n2.p - G.g2) < 0.001 and n2.Theta[self.angle_bin(n2, z)]:
                return x, n2.id
        return None

    def reachable(self, task: TaskNodes) -> bool:
        """Necessary condition for a solution: Ci1 = Cd1 and Ci2 = Cd2."""
        return self.comp_of(task.ni1) == self.comp_of(task.nd1) and self.comp_of(task.ni2) == self.comp_of(
            task.nd2
        )

    def grow(self, task: TaskNodes, solved, max_it: int | None = None, stop=None) -> GrowStats:
        """The loop of Algorithm 1 (FIFO), stopping once solved() holds or after max_it iterations.

        stop (beyond the paper): called before every iteration; when it returns True the loop ends
        with st.stopped set (planner.plan's time budget, planner_node's shutdown).
        """
        st = GrowStats()
        max_it = self.params.max_it if max_it is None else max_it
        if self.reachable(task) and solved():
            st.reached = True
            return st
        while (self.queue or self.queue_single or self.backlog) and st.iterations < max_it:
            if stop is not None and stop():
                st.stopped = True
                break
            if self.queue:
                n = self.queue.popleft()
            else:
                n = self.queue_single.popleft() if self.queue_single else self.backlog.popleft()
            if n in self.visited or n in self.desired:
                continue
            if self.params.prefer_opposite and self.queue and self.nodes[n].opposite is None:
                self.queue_single.append(n)  # nodes that carry both fingers go first
                continue
            st.iterations += 1
            self.visited.add(n)
            node = self.nodes[n]
            phis = node.Phi.nonzero()[0]
            self._touched, self._fresh = [], set()
            if len(phis):
                if node.opposite is not None and node.opposite not in self.desired:
                    st.expansions += self.expand_node_with_opposite(n, phis)
                    self.visited.add(node.opposite)
                else:
                    self.expand_node(n, self.directions(node.comp, phis))
                    st.expansions += len(phis)
                node.Phi[:] = False
            self.approach_goal(sorted(set(self._touched)), [task])
            if self.reachable(task) and solved():
                st.reached = True
                break
        return st

    # ---------- incremental update (beyond the paper) ----------

    def updated(self, cloud: ObjectCloud) -> OnlineDMG:
        """A new DMG on a new cloud of the same object that keeps what the new cloud confirms.

        A node stays when the new cloud has a point at it with a matching normal, its opposite point
        is still there and some of its Theta is still free (Theta shrinks to what is free now); f comes
        from the new cloud. An edge stays when both ends stay and its push point, cast again against
        the new cloud, still passes (3); g is recomputed. Components are rebuilt from the kept edges.
        Nodes next to a dropped node are queued to be expanded again. `self` is left unchanged.
        """
        gripper = self.gripper.fitted_to(cloud, self.params.contact_tol, self.params.f_certain)
        new = OnlineDMG(cloud, gripper, self.params)
        if not self.nodes:
            return new
        tol = max(0.003, 3 * cloud.spacing)
        X = np.array([n.p for n in self.nodes])
        Xo = np.array([n.p_opp for n in self.nodes])
        d, j = cloud.nearest(X)
        do, _ = cloud.nearest(Xo)
        A = np.array([n.a for n in self.nodes])
        normal_ok = np.sum(cloud.normals[j] * -A, axis=1) > NORMAL_COS
        old_to_new: dict[int, int] = {}
        for n in self.nodes:
            i = n.id
            if d[i] > tol or do[i] > tol or not (normal_ok[i] or i in self.desired):
                continue
            Theta = n.Theta & new._theta(n.p, n.a, n.r, n.width)
            if not Theta.any():
                continue
            c = new._new_component(self.comps[self.find(n.comp)].x, fixed=self.comps[self.find(n.comp)].fixed)
            f = 1.0 if i in self.desired else float(cloud.f[j[i]])
            m = new._add_node(n.p, n.a, n.r, Theta, n.p_opp, n.width, f, c)
            m.Phi = n.Phi.copy()
            old_to_new[i] = m.id
            if i in self.desired:
                new.desired.add(m.id)
        for i, k in old_to_new.items():
            o = self.nodes[i].opposite
            new.nodes[k].opposite = old_to_new.get(o) if o is not None else None
        pairs = [(old_to_new[a], old_to_new[b]) for a, b in self.edges if a in old_to_new and b in old_to_new]
        lost = {old_to_new[a] for a, b in self.edges if a in old_to_new and b not in old_to_new}
        if pairs:
            P1 = np.array([new.nodes[a].p for a, _ in pairs])
            P2 = np.array([new.nodes[b].p for _, b in pairs])
            Po = np.array([new.nodes[a].p_opp for a, _ in pairs])
            pp = cloud.push_point(P1, Po, P2 - P1)
            ok = motion_cone_ok(cloud, self.params, pp, P2 - P1)
            for (a, b), k, good in zip(pairs, pp, ok, strict=True):
                if good:
                    new._add_edge(a, b, int(k))
                    new._merge(new.nodes[a].comp, new.nodes[b].comp)
                else:
                    lost.add(a)
        queued = {old_to_new[i] for i in self.queue if i in old_to_new}
        new.visited = {old_to_new[i] for i in self.visited if i in old_to_new} - lost
        for k in lost:
            new.nodes[k].Phi[:] = True
        queued |= {old_to_new[i] for i in (*self.queue_single, *self.backlog) if i in old_to_new}
        new.queue = deque(sorted(queued | lost))
        return new

"""The DMG's graph: nodes <p, Theta> for single fingers, directed edges with their push points and
certainty g, components with frames Sigma_C (x axis: the surface normal, the grasp line for the
grasp's own components), and what OnlineDMG does with them outside the paper's two algorithms: the
components' union-find, finding nodes, creating nodes and checking grasps, and connecting nodes by
edges that exist only where the push point of the translation passes the motion-cone test (3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.exceptions import GraspError
from dmg_planner.geometry import angle_about, cross3, cross_rows, norm3, reference_direction, unit
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import roll_bins, theta_runs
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


def node_copy(n: Node) -> Node:
    """A copy of a node with its own Phi (its fields copied as a dict: copy.copy goes through
    __reduce_ex__ and takes three times as long, dataclasses.replace fifteen). Theta is shared: no
    node's Theta is changed in place."""
    m = object.__new__(Node)
    m.__dict__.update(n.__dict__)
    m.Phi = n.Phi.copy()
    return m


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


class Graph:
    """OnlineDMG's graph bookkeeping, nodes and edges (mixed into dmg.OnlineDMG, whose fields it uses)."""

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

    def memoized(self, key: tuple, compute):
        """compute(), once per key: for what depends on the cloud, the gripper and the key alone (kept
        across requests and shared with working copies, as the free angles and the face patches)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    def own(self, k: int) -> Node:
        """Node k, first made this graph's own when it is shared with a graph it was copied from or
        to (planner.working_copy: nodes are copied on write; every change to a node goes through here)."""
        if k in self._shared:
            self._shared.discard(k)
            self.nodes[k] = node_copy(self.nodes[k])
        return self.nodes[k]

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
        self.own(n.id).Phi[k] = False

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
        both = self.memoized(
            key,
            lambda: self.gripper.free_angles_many(
                P, np.array([G.g1, G.g2]), A, R, np.full(2, G.width), n_theta
            ),
        )
        for a, r, free, sign in zip(A, R, both, (1, -1), strict=True):
            k = self.angle_bin_raw(a, r, G.R[:, 2])
            Theta = next((m for m in theta_runs(free) if m[k]), None)
            if Theta is None and not desired and self.params.held_start:  # the gripper is there
                held = free.copy()
                held[k] = True
                Theta = next(m for m in theta_runs(held) if m[k])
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

    def drop_edge(self, a: int, b: int) -> None:
        """Remove edge a -> b (a push no pusher can make from the angles a plan can hold there); the
        components stay merged, so searches still look for another way."""
        if self.edges.pop((a, b), None) is not None:
            self.out[a].remove(b)

    def reach_ok(self, starts: list[Node], ends: list[Node], pp: np.ndarray) -> np.ndarray:
        """Beyond the paper: for each translation start -> end and push point index, whether some
        approach angle in Theta of both nodes lets a pusher reach the push point
        (GripperModel.pusher_can_reach: not beside the holding fingers while behind their tips). An
        edge whose push no pusher can reach is no edge. The whole push is tested on M
        (GripperModel.pusher_can_push, planner.plan), not here: a path may pass through edges
        whose own push would end beside the holding fingers where M's straight pushes do not."""
        out = np.zeros(len(starts), bool)
        ok = np.flatnonzero(np.asarray(pp) >= 0)
        if len(ok) == 0:
            return out
        nodes = [starts[i] for i in ok]
        A, R = np.array([n.a for n in nodes]), np.array([n.r for n in nodes])
        c = self.cloud.points[np.asarray(pp)[ok]] - np.array([(n.p + n.p_opp) / 2 for n in nodes])
        # at angle theta the approach is z = cos r + sin (a x r) and x = a x z = cos (a x r) - sin r
        cr, cs = np.sum(c * R, axis=1)[:, None], np.sum(c * cross_rows(A, R), axis=1)[:, None]
        cos, sin = self._cos_sin()
        free = self.gripper.pusher_can_reach_at(cos * cs - sin * cr, cos * cr + sin * cs)  # (starts, angles)
        # the angles the translation can hold: Theta of both its nodes (in the start's frame)
        ends_ok = [ends[i] for i in ok]
        both = np.array(
            [n.Theta & roll_bins(e.Theta, self.shift(e, n)) for n, e in zip(nodes, ends_ok, strict=True)]
        )
        out[ok] = np.any(free & both, axis=1)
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
            t = nx.p - na.p
            if norm3(t) < 1e-6:
                continue
            if check_planar:  # (4) in the frames of both components, whose normals must agree
                Ca, Cx = self.comps[self.find(na.comp)], self.comps[self.find(nx.comp)]
                if abs(Ca.x @ t) >= self.params.zeta or abs(Cx.x @ t) >= self.params.zeta:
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
        m = len(cand)
        if self.params.pusher_reach:
            starts = [self.nodes[pairs[i][0]] for i in cand] + [self.nodes[pairs[i][1]] for i in cand]
            ok &= self.reach_ok(starts, starts[m:] + starts[:m], pp)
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

"""Planning on a DMG (Sec. IV-F): Dijkstra over principal and secondary finger, path -> motions M."""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from dmg_planner.dmg import LINE_COS, OnlineDMG, TaskNodes, motion_cone_ok
from dmg_planner.geometry import angle_about, axis_angle_matrix, cross3, matrix_to_quat, unit
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import pad_normal, roll_bins
from dmg_planner.motions import Motion
from dmg_planner.shortcut import fewest_motions, pad_room

CRITERIA = ("shortest", "certainty")
MERGE_COS = np.cos(np.radians(15.0))  # translations this close in direction may become one push


@dataclass
class Path:
    """A principal-finger path and, for each of its nodes, where the secondary finger touches."""

    nodes: list[int]
    secondary: list[np.ndarray]
    principal: int  # 1 or 2: which finger the path's nodes belong to
    cost: float
    certainty: float  # sum of the edges' g, as in (6)


class SecondaryFinger:
    """Where the secondary finger is when the principal one is at a node, within component sec_root."""

    def __init__(self, dmg: OnlineDMG, sec_root: int):
        self.dmg, self.sec_root, self.cache = dmg, sec_root, {}

    def __call__(self, n: int) -> np.ndarray | None:
        if n not in self.cache:
            self.cache[n] = self._find(n)
        return self.cache[n]

    def _find(self, n: int) -> np.ndarray | None:
        dmg = self.dmg
        node = dmg.nodes[n]
        if node.opposite is not None and dmg.comp_of(node.opposite) == self.sec_root:
            return dmg.nodes[node.opposite].p
        C = dmg.comps[self.sec_root]
        for x in dmg.nodes_near(node.p_opp, dmg.params.le):  # p_opp lies in the secondary component
            nx = dmg.nodes[x]
            on_plane = abs(C.x @ (node.p_opp - nx.p)) < dmg.params.zeta
            if dmg.comp_of(x) == self.sec_root and nx.a @ node.a < -LINE_COS and on_plane:
                return node.p_opp
        if dmg.cloud.f_at(node.p_opp)[0] < dmg.params.f_relax:  # relaxed where the shape is uncertain
            return node.p_opp
        return None


def cheapest_path(
    start: int, goal: int, steps: Callable[[int], Iterable[tuple[int, float]]]
) -> tuple[list[int], float] | None:
    """Dijkstra from start to goal: (nodes, cost) of the cheapest path, or None. steps(u) gives the
    (v, weight) of the moves out of u; the online and the offline DMG each say what theirs are."""
    dist, prev = {start: 0.0}, {}
    heap = [(0.0, start)]
    while heap:
        d, u = heapq.heappop(heap)
        if u == goal:
            break
        if d > dist[u]:
            continue
        for v, w in steps(u):
            nd = d + w
            if nd < dist.get(v, np.inf):
                dist[v], prev[v] = nd, u
                heapq.heappush(heap, (nd, v))
    if goal not in dist:
        return None
    nodes = [goal]
    while nodes[-1] != start:
        nodes.append(prev[nodes[-1]])
    return nodes[::-1], dist[goal]


def dijkstra(dmg: OnlineDMG, start: int, goal: int, sec_root: int, criterion: str) -> Path | None:
    """The cheapest principal path start -> goal whose secondary finger stays valid throughout."""
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; use {' or '.join(CRITERIA)}")
    sec = SecondaryFinger(dmg, sec_root)
    if sec(start) is None or sec(goal) is None:
        return None
    le = dmg.params.le

    def steps(u: int):
        for v in dmg.out[u]:
            if sec(v) is None:
                continue
            e = dmg.edges[(u, v)]
            yield v, (e.length if criterion == "shortest" else (1.0 - e.g) + 0.01 * e.length / le)

    found = cheapest_path(start, goal, steps)
    if found is None:
        return None
    nodes, cost = found
    g = sum(dmg.edges[(a, b)].g for a, b in zip(nodes[:-1], nodes[1:], strict=True))
    return Path(nodes, [sec(n) for n in nodes], 1, cost, g)


def search(dmg: OnlineDMG, task: TaskNodes, criterion: str = "shortest") -> Path | None:
    """The better of the paths with finger 1 and with finger 2 as principal finger."""
    best = None
    for principal, (s, g, s2) in ((1, (task.ni1, task.nd1, task.ni2)), (2, (task.ni2, task.nd2, task.ni1))):
        if dmg.comp_of(s) != dmg.comp_of(g):
            continue
        path = dijkstra(dmg, s, g, dmg.comp_of(s2), criterion)
        if path is not None and (best is None or path.cost < best.cost):
            path.principal = principal
            best = path
    return best


def _sweep_free(dmg: OnlineDMG, n: int, theta0: float, dphi: float) -> bool:
    """Whether rotating by dphi from theta0 about node n's axis stays inside Theta_n."""
    node = dmg.nodes[n]
    step = 2 * np.pi / dmg.params.n_theta
    ks = np.round((theta0 + np.linspace(0, dphi, max(2, int(abs(dphi) / (step / 2)) + 2))) / step)
    return bool(np.all(node.Theta[ks.astype(int) % dmg.params.n_theta]))


def rotation_to(dmg: OnlineDMG, n: int, z: np.ndarray, theta_t: float) -> float:
    """Signed rotation about node n's axis from approach z to angle theta_t, staying inside Theta_n."""
    node = dmg.nodes[n]
    theta0 = angle_about(node.a, node.r, z)
    up = (theta_t - theta0) % (2 * np.pi)
    down = up - 2 * np.pi
    first, second = (up, down) if up <= -down else (down, up)
    if _sweep_free(dmg, n, theta0, first):
        return first
    return second if _sweep_free(dmg, n, theta0, second) else first


def to_motions(dmg: OnlineDMG, path: Path, Gi: Grasp, Gd: Grasp) -> tuple[list[Motion], Grasp]:
    """Turn a path into M: translations along its edges, rotations only where theta_a is not in Theta_b.

    Beyond the paper: where the gripper's approach angle would put an edge's push point beside the
    holding fingers or behind their tips at any point of its push (GripperModel.pusher_can_push), the gripper first turns to
    the nearest common angle of the edge's nodes from which a pusher can reach it, if there is one.
    With params.shortcut, M is instead the plan with the fewest motions along the path
    (shortcut.fewest_motions: straight pushes between its grasps, rotations merged), when one holds
    Theta at every grasp.
    """
    if dmg.params.shortcut:
        best = fewest_motions(dmg, path, Gi, Gd)
        if best is not None:
            return best
    nodes = [dmg.nodes[i] for i in path.nodes]
    n_theta = dmg.params.n_theta
    step = 2 * np.pi / n_theta
    R = Gi.R.copy()
    g1, g2 = Gi.g1.copy(), Gi.g2.copy()
    motions: list[Motion] = []

    def rotate(k: int, theta_t: float) -> None:
        nonlocal R
        phi_node = rotation_to(dmg, path.nodes[k], R[:, 2], theta_t)
        if abs(phi_node) < 1e-9:
            return
        u = unit(g2 - g1)
        phi = phi_node if nodes[k].a @ u > 0 else -phi_node
        R = axis_angle_matrix(u, phi) @ R
        motions.append(Motion("rotation", angle=float(phi)))

    def in_theta(k: int, z: np.ndarray) -> bool:
        return bool(nodes[k].Theta[dmg.angle_bin(nodes[k], z)])

    def pressable_at(k: int, z: np.ndarray) -> bool:
        """Whether a pusher can reach edge k's push point all along its push with the gripper's approach
        z (beyond the paper)."""
        pp = dmg.edges[(path.nodes[k], path.nodes[k + 1])].pp
        y = unit(g2 - g1)
        t = nodes[k + 1].p - nodes[k].p
        c, n = dmg.cloud.points[pp] - (g1 + g2) / 2, pad_normal(dmg.cloud, pp, t)
        return dmg.gripper.pusher_can_push(c, t, n, cross3(y, z), z)

    def z_at(k: int, theta: float) -> np.ndarray:
        return axis_angle_matrix(nodes[k].a, theta) @ nodes[k].r

    zd = Gd.R[:, 2]
    for k in range(len(nodes) - 1):
        if not pressable_at(k, R[:, 2]):  # turn to the nearest angle of Theta_a cap Theta_b that is
            S = nodes[k].Theta & roll_bins(nodes[k + 1].Theta, dmg.shift(nodes[k + 1], nodes[k]))
            cands = [c for c in np.flatnonzero(S) * step if pressable_at(k, z_at(k, c))]
            if cands:
                costs = [abs(rotation_to(dmg, path.nodes[k], R[:, 2], c)) for c in cands]
                rotate(k, float(cands[int(np.argmin(costs))]))
        if not in_theta(k + 1, R[:, 2]):
            # a new theta_b in Theta_a cap Theta_b, kept valid as far along the path as possible
            S = nodes[k].Theta & roll_bins(nodes[k + 1].Theta, dmg.shift(nodes[k + 1], nodes[k]))
            j = k + 2
            while j < len(nodes):
                S2 = S & roll_bins(nodes[j].Theta, dmg.shift(nodes[j], nodes[k]))
                if not S2.any():
                    break
                S, j = S2, j + 1
            theta_d = angle_about(nodes[k].a, nodes[k].r, zd)
            kd = int(np.round(theta_d / step)) % n_theta
            if j == len(nodes) and S[kd]:
                rotate(k, theta_d)
            elif S.any():  # the common angle nearest to the current one
                cands = np.flatnonzero(S) * step
                costs = [abs(rotation_to(dmg, path.nodes[k], R[:, 2], c)) for c in cands]
                rotate(k, float(cands[int(np.argmin(costs))]))
        a, b = path.nodes[k], path.nodes[k + 1]
        e = dmg.edges[(a, b)]
        pb = nodes[k + 1].p
        y = R[:, 1] if path.principal == 1 else -R[:, 1]  # Q is fixed: the other finger moves along y
        sb = pb + float((path.secondary[k + 1] - pb) @ y) * y
        new1, new2 = (pb, sb) if path.principal == 1 else (sb, pb)
        t = nodes[k + 1].p - nodes[k].p
        motions.append(
            Motion(
                "translation",
                finger1=np.array(new1, float),
                finger2=np.array(new2, float),
                push_point=dmg.cloud.points[e.pp].copy(),
                push_direction=-unit(t),
                certainty=e.g,
            )
        )
        g1, g2 = np.array(new1, float), np.array(new2, float)
    # the desired orientation at the goal node (exactly, if it is free there)
    last = len(nodes) - 1
    theta_d = angle_about(nodes[last].a, nodes[last].r, zd)
    kd = int(np.round(theta_d / step)) % n_theta
    if not nodes[last].Theta[kd]:
        free = np.flatnonzero(nodes[last].Theta) * step
        theta_d = float(free[np.argmin(np.abs((free - theta_d + np.pi) % (2 * np.pi) - np.pi))])
    rotate(last, theta_d)
    if dmg.params.merge_pushes:
        motions = merge_translations(dmg, motions, Gi)
    return motions, Grasp(g1, g2, matrix_to_quat(R))


def presses(dmg: OnlineDMG, pp: int, c: np.ndarray, t: np.ndarray, R: np.ndarray) -> bool:
    """Whether a pusher can press push point pp (at c from the grasp centre) all along the
    translation t with the gripper at R (GripperModel.pusher_can_push), its pad laid as the
    executor lays it (pad_normal) and with room there (pad_fits, shortcut.pad_room)."""

    def compute() -> bool:
        n = pad_normal(dmg.cloud, pp, t)
        return bool(dmg.gripper.pusher_can_push(c, t, n, R[:, 0], R[:, 2]) and pad_room(dmg, pp, t))

    # (a replan on a stored graph presses the same pushes again: the key holds all it reads)
    return dmg.memoized(("presses", int(pp), c.tobytes(), t.tobytes(), R.tobytes()), compute)


def unpressable_edge(dmg: OnlineDMG, path: Path, motions: list[Motion], Gi: Grasp) -> tuple[int, int] | None:
    """Beyond the paper: the first edge of the path whose translation in M no pusher can press all
    along at the angle M holds there (`presses`, as the executor checks it), or None. fewest_motions
    only makes pushes that pass; the edge-by-edge M of to_motions may keep one where no common angle
    of its nodes that Theta lets the gripper turn to reaches it, or whose pad has no room."""
    g1, g2, R = Gi.g1.copy(), Gi.g2.copy(), Gi.R.copy()
    pushes = [m for m in motions if m.type == "translation"]
    if not pushes:
        return None
    index = iter(dmg.cloud.nearest(np.array([m.push_point for m in pushes], float))[1])  # (one query)
    for m in motions:
        if m.type == "rotation":
            R = axis_angle_matrix(unit(g2 - g1), m.angle) @ R
            continue
        new1, new2 = np.asarray(m.finger1, float), np.asarray(m.finger2, float)
        t = (new1 + new2) / 2 - (g1 + g2) / 2
        pp = int(next(index))
        if not presses(dmg, pp, np.asarray(m.push_point, float) - (g1 + g2) / 2, t, R):
            reached = new1 if path.principal == 1 else new2  # the principal finger ends on the edge's node
            k = int(np.argmin([np.linalg.norm(dmg.nodes[b].p - reached) for b in path.nodes[1:]]))
            return path.nodes[k], path.nodes[k + 1]
        g1, g2 = new1, new2
    return None


def merge_translations(dmg: OnlineDMG, motions: list[Motion], Gi: Grasp) -> list[Motion]:
    """Beyond the paper: runs of consecutive translations whose directions agree within 15 degrees
    become one translation to the run's last contacts, when its own push point (the ray from the
    grasp centre along the whole t) passes (3) and a pusher can reach it all along; fewer pushes to execute."""
    out: list[Motion] = []
    g1, g2, R = Gi.g1.copy(), Gi.g2.copy(), Gi.R.copy()
    i = 0
    while i < len(motions):
        m = motions[i]
        if m.type == "rotation":
            R = axis_angle_matrix(unit(g2 - g1), m.angle) @ R
            out.append(m)
            i += 1
            continue
        best, j = m, i
        while j + 1 < len(motions) and motions[j + 1].type == "translation":
            merged = _merged(dmg, g1, g2, R, motions[i : j + 2])
            if merged is None:
                break
            best, j = merged, j + 1
        out.append(best)
        g1, g2 = np.array(best.finger1, float), np.array(best.finger2, float)
        i = j + 1
    return out


def _merged(
    dmg: OnlineDMG, g1: np.ndarray, g2: np.ndarray, R: np.ndarray, run: list[Motion]
) -> Motion | None:
    """One translation from (g1, g2) to the run's last contacts, or None if it cannot replace the run."""
    t = np.asarray(run[-1].finger1, float) - g1
    if np.linalg.norm(t) < 1e-9:
        return None
    steps = np.diff(np.array([g1, *[m.finger1 for m in run]], float), axis=0)
    if np.any(steps @ unit(t) < MERGE_COS * np.linalg.norm(steps, axis=1)):
        return None
    pp = int(dmg.cloud.push_point(g1[None], g2[None], t[None])[0])
    if pp < 0 or not motion_cone_ok(dmg.cloud, dmg.params, np.array([pp]), t[None])[0]:
        return None
    if not presses(dmg, pp, dmg.cloud.points[pp] - (g1 + g2) / 2, t, R):
        return None
    return Motion(
        "translation",
        finger1=np.array(run[-1].finger1, float),
        finger2=np.array(run[-1].finger2, float),
        push_point=dmg.cloud.points[pp].copy(),
        push_direction=-unit(t),
        certainty=float(min(m.certainty for m in run)),
    )

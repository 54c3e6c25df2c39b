"""OfflineDMG: the 2018 Dexterous Manipulation Graph as a baseline (whole graph ahead, undirected).

As its public C++ code does it (../shared/FACTS.md): nodes from a supervoxel-like clustering of the
whole cloud (seed resolution 13 mm, points of a cell split by normal with the threshold 0.17 on
|n1 - n2|^2), Theta per node, undirected edges between neighbouring nodes of one plane with a common
angle, components as connected parts. Planning: Dijkstra on the principal finger inside its
component with Euclidean edge costs; the secondary finger must stay in the component opposite; push
feasibility (3) is checked at planning time, edge by edge. Grasps map to their nearest nodes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.dmg import LINE_COS, Edge, OnlineDMG, motion_cone_ok
from dmg_planner.exceptions import GraspError
from dmg_planner.geometry import reference_direction, unit
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel, theta_runs
from dmg_planner.params import DMGParams
from dmg_planner.planner import PlanResult
from dmg_planner.search import Path, cheapest_path, to_motions


@dataclass
class OfflineParams:
    """Parameters of the offline DMG (Sec. V-A: seed 1.3 cm, 10 degrees, normal threshold 0.17)."""

    seed_resolution: float = 0.013
    normal_threshold: float = 0.17
    theta_step_deg: float = 10.0


class OfflineDMG(OnlineDMG):
    """The whole-object, undirected DMG of the 2018 paper, built once and searched per task."""

    @classmethod
    def build(
        cls,
        cloud: ObjectCloud,
        gripper: GripperModel,
        params: DMGParams,
        offline: OfflineParams | None = None,
    ) -> OfflineDMG:
        """Cluster the cloud into nodes, compute every Theta, connect neighbours, find components."""
        off = offline or OfflineParams()
        dmg = cls(cloud, gripper, params.replace(theta_step_deg=off.theta_step_deg))
        dmg.offline = off
        s = off.seed_resolution
        P, N = cloud.points, cloud.normals
        cells = np.floor(P / s).astype(np.int64)
        _, inv = np.unique(cells, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        order = np.argsort(inv, kind="stable")
        bounds = np.flatnonzero(np.r_[True, np.diff(inv[order]) != 0, True])
        centres, normals = [], []
        for b0, b1 in zip(bounds[:-1], bounds[1:], strict=True):  # split each cell by normal
            idx = order[b0:b1]
            left = idx
            while len(left):
                n0 = N[left[0]]
                same = np.sum((N[left] - n0) ** 2, axis=1) < off.normal_threshold
                members = left[same]
                c = P[members].mean(axis=0)
                j = members[np.argmin(np.linalg.norm(P[members] - c, axis=1))]
                centres.append(j)
                normals.append(unit(N[members].mean(axis=0)))
                left = left[~same]
        dmg.nbrs: dict[int, list[int]] = {}
        for j, n in zip(centres, normals, strict=True):
            a = -n
            p = P[j]
            k = int(cloud.opposite(p, a, gripper.max_opening)[0])
            if k < 0:
                continue
            width = float((P[k] - p) @ a)
            if not gripper.min_opening <= width <= gripper.max_opening:
                continue
            r = reference_direction(a)[0]
            for Theta in theta_runs(dmg._theta(p, a, r, width)):
                c = dmg._new_component(a)
                node = dmg._add_node(p, a, r, Theta, P[k], width, float(cloud.f[j]), c)
                dmg.nbrs[node.id] = []
        # undirected edges: neighbouring cells, one plane (normal threshold), a common angle
        n = len(dmg.nodes)
        for i in range(n):
            ni = dmg.nodes[i]
            for j in dmg.nodes_near(ni.p, 1.8 * s):
                if j <= i:
                    continue
                nj = dmg.nodes[j]
                if np.sum((ni.a - nj.a) ** 2) >= off.normal_threshold:
                    continue
                if abs(ni.a @ (nj.p - ni.p)) > 0.5 * off.normal_threshold * s or not dmg.overlap(ni, nj):
                    continue
                dmg.nbrs[i].append(j)
                dmg.nbrs[j].append(i)
                dmg._merge(ni.comp, nj.comp)
        return dmg

    def stats(self) -> dict:
        """Sizes: nodes, undirected edges (counted once per direction, as the online graph counts), components."""
        s = super().stats()
        s["edges"] = sum(len(v) for v in self.nbrs.values())
        return s

    def nearest_node(self, p: np.ndarray, a: np.ndarray, z: np.ndarray) -> int:
        """The node nearest to p with grasp line a, preferring one whose Theta holds approach z."""
        d = np.linalg.norm(self._P[: len(self.nodes)] - p, axis=1)
        best, best_key = -1, None
        for i in np.argsort(d)[:24]:
            node = self.nodes[i]
            if node.a @ a < LINE_COS:
                continue
            key = (not node.Theta[self.angle_bin(node, z)], d[i])
            if best_key is None or key < best_key:
                best, best_key = int(i), key
        if best < 0:
            raise GraspError(f"no node of the offline DMG near {np.round(p, 4).tolist()}")
        return best

    def secondary_node(self, n: int) -> int | None:
        """The node the secondary finger touches when the principal is at n."""
        node = self.nodes[n]
        for j in self.nodes_near(node.p_opp, 1.2 * self.offline.seed_resolution):
            if self.nodes[j].a @ node.a < -LINE_COS:
                return j
        return None

    def plan_offline(self, Gi: Grasp, Gd: Grasp, t0: float | None = None) -> PlanResult:
        """Dijkstra with Euclidean costs (search.cheapest_path, as the online DMG's); push feasibility
        (3) checked lazily on each edge tried."""
        t0 = time.perf_counter() if t0 is None else t0
        best = None
        for principal in (1, 2):
            gi, gd = (Gi.g1, Gd.g1) if principal == 1 else (Gi.g2, Gd.g2)
            line = Gi.line if principal == 1 else -Gi.line
            s = self.nearest_node(gi, line, Gi.R[:, 2])
            g = self.nearest_node(gd, Gd.line if principal == 1 else -Gd.line, Gd.R[:, 2])
            ss = self.secondary_node(s)
            if self.comp_of(s) != self.comp_of(g) or ss is None:
                continue
            sec_root = self.comp_of(ss)

            def steps(u: int, sec_root: int = sec_root):
                self._check_pushes(u, self.nbrs[u])
                for v in self.nbrs[u]:
                    sv = self.secondary_node(v)
                    if sv is None or self.comp_of(sv) != sec_root or (u, v) not in self.edges:
                        continue
                    yield v, float(np.linalg.norm(self.nodes[v].p - self.nodes[u].p))

            found = cheapest_path(s, g, steps)
            if found is not None and (best is None or found[1] < best.cost):
                nodes, cost = found
                secs = [self.nodes[self.secondary_node(x)].p for x in nodes]
                g_sum = sum(self.edges[e].g for e in zip(nodes[:-1], nodes[1:], strict=True))
                best = Path(nodes, secs, principal, cost, g_sum)
        stats = dict(self.stats(), expansions=0, iterations=0, reused=True)
        if best is None:
            stats["time_s"] = time.perf_counter() - t0
            return PlanResult(False, "no path on the offline DMG", stats=stats)
        motions, final = to_motions(self, best, Gi, Gd)
        stats["time_s"] = time.perf_counter() - t0
        return PlanResult(
            True, f"offline DMG: {len(best.nodes) - 1} edges", motions, final, best.certainty, stats, best
        )

    def _check_pushes(self, u: int, vs: list[int]) -> None:
        """Test (3) for the translations u -> v not yet checked (one batch of rays); feasible ones become edges."""
        todo = [v for v in vs if (u, v) not in self.edges and (u, v) not in self._rejected]
        if not todo:
            return
        nu = self.nodes[u]
        X = np.array([self.nodes[v].p for v in todo])
        t = X - nu.p
        pp = self.cloud.push_point(
            np.repeat(nu.p[None], len(todo), 0), np.repeat(nu.p_opp[None], len(todo), 0), t
        )
        ok = motion_cone_ok(self.cloud, self.params, pp, t)
        for v, k, good, tv in zip(todo, pp, ok, t, strict=True):
            if good:
                self.edges[(u, v)] = Edge(
                    u, v, float(np.linalg.norm(tv)), int(k), self._g(nu, self.nodes[v], int(k))
                )
            else:
                self._rejected.add((u, v))

    def __post_init__(self):
        super().__post_init__()
        self._rejected: set = set()
        self.nbrs = getattr(self, "nbrs", {})

"""Algorithm 2 of the paper, the node expansion step: EXPANDNODE (a new contact at (5) along a
direction of the node's component, new nodes for its Theta runs, edges to the nodes near it) and
EXPANDNODEWITHOPPOSITE (both fingers of a grasp at once, their components' axes on the grasp line).
"""

from __future__ import annotations

import numpy as np

from dmg_planner.geometry import norm3, reference_direction, unit
from dmg_planner.graph import (
    LINE_COS,
    NORMAL_COS,
    TaskNodes,
)


class NodeExpansion:
    """Algorithm 2 (mixed into dmg.OnlineDMG)."""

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
        starts = np.cumsum([0] + [len(D) for _, D, _ in jobs]).tolist()  # each job's first row in Pb
        for k in range(len(Pb)):
            a, D, axis = jobs[owner_job[k]]
            na = self.nodes[a]
            d = D[k - starts[owner_job[k]]]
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
                        self.own(x).opposite, self.own(y).opposite = y, x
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

"""The incremental update of a stored graph from a new cloud of the same object (beyond the paper)."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.graph import (
    NORMAL_COS,
    motion_cone_ok,
)

if TYPE_CHECKING:
    from dmg_planner.dmg import OnlineDMG


class GraphUpdate:
    """OnlineDMG.updated (mixed into dmg.OnlineDMG)."""

    def updated(self, cloud: ObjectCloud) -> OnlineDMG:
        """A new DMG on a new cloud of the same object that keeps what the new cloud confirms.

        A node stays when the new cloud has a point at it with a matching normal, its opposite point
        is still there and some of its Theta is still free (Theta shrinks to what is free now); f comes
        from the new cloud. An edge stays when both ends stay and its push point, cast again against
        the new cloud, still passes (3); g is recomputed. Components are rebuilt from the kept edges.
        Nodes next to a dropped node are queued to be expanded again. `self` is left unchanged.
        """
        gripper = self.gripper.fitted_to(cloud, self.params.contact_tol, self.params.f_certain)
        new = type(self)(cloud, gripper, self.params)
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

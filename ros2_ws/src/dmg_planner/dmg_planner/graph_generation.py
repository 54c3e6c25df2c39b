"""Algorithm 1 of the paper, graph generation: a request's nodes from its initial and desired grasps,
then the FIFO growth from the initial ones (Algorithm 2 for each expansion) until the desired ones
are reachable or max_it iterations have run; the graph and its frontier are kept between requests
on the same object.
"""

from __future__ import annotations

import numpy as np

from dmg_planner.graph import (
    LINE_COS,
    GrowStats,
    TaskNodes,
)
from dmg_planner.grasp import Grasp

# a stored node this close to a grasp's contact is that grasp's node [m]: the same grasp asked again
# (a replan), not one a few tenths of a mm away (a closed-loop correction's target, or the grasp it
# starts from, whose plan would then start or end that far off)
REUSE_M = 1e-4


class GraphGeneration:
    """Algorithm 1 (mixed into dmg.OnlineDMG)."""

    def add_task(self, Gi: Grasp, Gd: Grasp, thetas: tuple[list, list] | None = None) -> TaskNodes:
        """Lines 1-8 of Algorithm 1: the nodes of Gi and Gd, ni1 queued first; reuse of the stored graph.

        thetas: what check_grasp returned for Gi and Gd, when the caller has checked them already.
        """
        if thetas is None:  # validate both before changing the graph
            self.check_grasp(Gi, desired=False, thetas=False)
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
        self.approach_goal([ni1, ni2], [task])  # a desired grasp near the initial one: its direct edge
        return task

    def patch_axis(self, p: np.ndarray, a: np.ndarray) -> np.ndarray | None:
        """The long axis of the face patch around p (normal -a) within 2.5 le, when it is clearly
        elongated, else None (ObjectCloud.face_axis). Beyond the paper: Sigma_C's y axis is otherwise
        arbitrary.
        """
        key = ("patch", p.tobytes(), a.tobytes(), self.params.le, self.params.zeta)
        return self.memoized(key, lambda: self.cloud.face_axis(p, a, 2.5 * self.params.le, self.params.zeta))

    def stored_grasp_nodes(self, G: Grasp) -> tuple[int, int] | None:
        """Stored opposite nodes at G's contacts (within REUSE_M) whose Theta holds G's angle, if any."""
        z = G.R[:, 2]
        for x in self.nodes_near(G.g1, REUSE_M):
            n1 = self.nodes[x]
            if n1.opposite is None or n1.a @ G.line < LINE_COS or not n1.Theta[self.angle_bin(n1, z)]:
                continue
            n2 = self.nodes[n1.opposite]
            if np.linalg.norm(n2.p - G.g2) < REUSE_M and n2.Theta[self.angle_bin(n2, z)]:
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
                self.own(n).Phi[:] = False
            self.approach_goal(sorted(set(self._touched)), [task])
            if self.reachable(task) and solved():
                st.reached = True
                break
        return st

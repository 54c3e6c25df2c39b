"""OnlineDMG: the directed Dexterous Manipulation Graph grown online (Algorithms 1 and 2).

One class over four modules, each what it is, so that the paper can be read beside them:
`graph` (nodes, edges, components and their bookkeeping; the motion-cone test (3)),
`graph_generation` (Algorithm 1: a request's nodes and the growth), `node_expansion` (Algorithm 2:
EXPANDNODE, EXPANDNODEWITHOPPOSITE) and `graph_update` (a stored graph updated from a new cloud).
The graph is kept between requests on the same object; each request adds the nodes of its initial
and desired grasps and grows the graph from the initial ones until the desired ones are reachable.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.graph import (  # noqa: F401 (re-exported: the graph's names are imported from here)
    LINE_COS,
    NORMAL_COS,
    Component,
    Edge,
    Graph,
    GrowStats,
    Node,
    TaskNodes,
    motion_cone_ok,
)
from dmg_planner.graph_generation import GraphGeneration
from dmg_planner.graph_update import GraphUpdate
from dmg_planner.gripper import GripperModel
from dmg_planner.node_expansion import NodeExpansion
from dmg_planner.params import DMGParams


@dataclass
class OnlineDMG(GraphGeneration, NodeExpansion, GraphUpdate, Graph):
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
        self._shared: set[int] = set()  # ids of nodes shared with another graph (Graph.own)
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
        state.pop("_shared", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        for name in ("queue_single", "backlog"):
            self.__dict__.setdefault(name, deque())
        self.__post_init__()

"""Self-collision checks of the YuMi with coal, through Pinocchio's collision model."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections import deque
from pathlib import Path

import numpy as np
import pinocchio as pin

from yumi_description.model import check_configuration, load_models
from yumi_description.paths import urdf_path

MIN_JOINTS_APART = 3  # links this many joints apart or more are checked against each other
ENVIRONMENT_LINKS = ("table",)


def link_graph(path: Path) -> dict[str, list[str]]:
    """Undirected link adjacency (one edge per URDF joint, fixed ones included)."""
    graph: dict[str, list[str]] = {}
    for joint in ET.parse(path).getroot().iter("joint"):
        parent, child = joint.find("parent").get("link"), joint.find("child").get("link")
        graph.setdefault(parent, []).append(child)
        graph.setdefault(child, []).append(parent)
    return graph


def joints_apart(graph: dict[str, list[str]], start: str) -> dict[str, int]:
    """Number of joints between start and every link (breadth-first)."""
    distance = {start: 0}
    queue = deque([start])
    while queue:
        link = queue.popleft()
        for other in graph[link]:
            if other not in distance:
                distance[other] = distance[link] + 1
                queue.append(other)
    return distance


def self_collision_pairs(
    model: pin.Model, geom_model: pin.GeometryModel, include_environment: bool = True
) -> list[tuple[int, int]]:
    """Geometry index pairs worth checking: not both fixed to the world, and >= 3 joints apart.

    Pairs within 2 joints (parent/child, grandparent) always touch at their joints and are left out,
    which also leaves out every pair within one gripper (palm, two fingers). With
    include_environment=False the table is left out as well (robot against itself only).
    """
    graph = link_graph(urdf_path())
    links = [model.frames[obj.parentFrame].name for obj in geom_model.geometryObjects]
    apart = {link: joints_apart(graph, link) for link in set(links)}
    pairs = []
    for a in range(len(links)):
        for b in range(a + 1, len(links)):
            objects = geom_model.geometryObjects
            if objects[a].parentJoint == 0 and objects[b].parentJoint == 0:
                continue  # both bolted to the world: they never move relative to each other
            if not include_environment and (links[a] in ENVIRONMENT_LINKS or links[b] in ENVIRONMENT_LINKS):
                continue
            if apart[links[a]][links[b]] >= MIN_JOINTS_APART:
                pairs.append((a, b))
    return pairs


class CollisionChecker:
    """Tells whether a YuMi configuration collides with itself (and, optionally, the table)."""

    def __init__(
        self,
        model: pin.Model | None = None,
        geom_model: pin.GeometryModel | None = None,
        include_environment: bool = True,
    ) -> None:
        if model is None or geom_model is None:
            model, geom_model, _ = load_models()
        self.model = model
        self.geom_model = geom_model.copy()
        self.geom_model.removeAllCollisionPairs()
        for a, b in self_collision_pairs(model, geom_model, include_environment):
            self.geom_model.addCollisionPair(pin.CollisionPair(a, b))
        self.data = model.createData()
        self.geom_data = pin.GeometryData(self.geom_model)

    def in_collision(self, q: np.ndarray) -> bool:
        """True when any checked pair intersects at q (stops at the first)."""
        q = check_configuration(self.model, q)
        return bool(pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, q, True))

    def colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        """Names of all intersecting geometry pairs at q."""
        q = check_configuration(self.model, q)
        pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, q, False)
        names = []
        for k, pair in enumerate(self.geom_model.collisionPairs):
            if self.geom_data.collisionResults[k].isCollision():
                objects = self.geom_model.geometryObjects
                names.append((objects[pair.first].name, objects[pair.second].name))
        return names


_DEFAULT: CollisionChecker | None = None


def in_self_collision(q: np.ndarray) -> bool:
    """True when q collides (robot with itself or the table), with a lazily loaded default model."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = CollisionChecker()
    return _DEFAULT.in_collision(q)

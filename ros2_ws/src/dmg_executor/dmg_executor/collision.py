"""Collision checks of the YuMi, the table and the held object, with coal through Pinocchio.

The robot's pairs are yumi_description's (`self_collision_pairs`: links 3 or more joints apart, and
every robot link against the table); another robot's follow the same rule on its own URDF, less the
pairs its SRDF disables (`DualArm.self_collision_pairs`). The held object is a point cloud in the
holding gripper's tcp frame (e.g. the completed cloud the planner plans on). It becomes a coal OcTree: the cloud's
voxels at `resolution`, with the inside filled (scipy's binary_fill_holes on the voxel grid), so that
a finger deep inside the object collides as well as one crossing its surface. The tree rides on the
holder's tcp frame and is checked against every robot geometry object and the table, except those
allowed to touch it: the holder's own finger pads always, and whatever a call names (a pusher's
finger pads at contact).

Voxels make the object up to one `resolution` bigger than its points (a point marks its whole voxel).
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
from scipy.ndimage import binary_fill_holes

from dmg_executor.arms import DualArm
from dmg_executor.exceptions import ExecutorError

OBJECT = "object"  # the held object's geometry object name
RESOLUTION = 0.004  # [m] voxel edge of the object's OcTree


class SceneChecker:
    """Robot self-collision, robot against table, and robot and table against the held object.

    Attributes:
        arms: the robot.
        holder: the side holding the object ("right" or "left").
        resolution: voxel edge of the object's OcTree [m].
        geom_model: the robot's collision geometry plus the object, with the checked pairs.
        object_pairs: robot geometry name -> index of its pair with the object.
    """

    def __init__(
        self,
        arms: DualArm,
        object_points_tcp: np.ndarray | None = None,
        holder: str = "right",
        resolution: float = RESOLUTION,
    ) -> None:
        """Build the checker.

        Args:
            arms: the robot (its model and collision model).
            object_points_tcp: (N, 3) points of the held object in the holder's tcp frame [m], or
                None for no object.
            holder: the side holding it.
            resolution: voxel edge of the object's OcTree [m].
        """
        if not resolution > 0:
            raise ExecutorError(f"resolution must be positive [m], got {resolution}")
        self.arms, self.resolution = arms, float(resolution)
        self.data = arms.model.createData()
        self.set_object(object_points_tcp, holder)

    def __repr__(self) -> str:
        held = "no object" if not self.object_pairs else f"object held by {self.holder}"
        return f"SceneChecker({len(self.geom_model.collisionPairs)} pairs, {held})"

    def set_object(self, points_tcp: np.ndarray | None, holder: str = "right") -> None:
        """Replace the held object (None removes it).

        Args:
            points_tcp: (N, 3) points in the holder's tcp frame [m], or None.
            holder: the side holding it.

        Raises:
            ExecutorError: a malformed cloud or an unknown side.
        """
        arm = self.arms.arm(holder)
        self.holder = holder
        self.geom_model = self.arms.collision_model.copy()
        self.geom_model.removeAllCollisionPairs()
        for a, b in self.arms.self_collision_pairs():
            self.geom_model.addCollisionPair(pin.CollisionPair(a, b))
        self.object_pairs: dict[str, int] = {}
        if points_tcp is not None:
            self._add_object(object_octree(points_tcp, self.resolution), arm.tcp_frame_id)
        self._always_allowed = frozenset(self.finger_pads(holder)) if self.object_pairs else frozenset()
        self._datas: dict[tuple[frozenset[str], frozenset[str] | None], pin.GeometryData] = {}
        self._broadphase: dict[int, object] = {}
        self.geom_data = self._data(frozenset(), None)

    def allow_overlap(self, names: frozenset[str]) -> None:
        """Let these robot geometry objects (the holder's, where the cloud overlaps it at the grasp
        held now: Executor.held_overlap) touch the object from now on, beside the holder's finger
        pads, until the next set_object."""
        unknown = set(names) - {g.name for g in self.geom_model.geometryObjects}
        if unknown:
            raise ExecutorError(f"allowed names no geometry object of the robot: {sorted(unknown)}")
        self._always_allowed = frozenset(self.finger_pads(self.holder)) | frozenset(names)

    def set_object_pose(self, tcp_T_points: np.ndarray) -> None:
        """Move the held object within the holding gripper without rebuilding it: the points given to
        set_object are now at tcp_T_points (4x4) in the tcp frame (e.g. the plan's next grasp)."""
        if not self.object_pairs:
            raise ExecutorError("no object is held: set_object first")
        T = np.asarray(tcp_T_points, float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ExecutorError(f"tcp_T_points must be a finite 4x4 pose, got shape {T.shape}")
        obj = self.geom_model.geometryObjects[self.geom_model.getGeometryId(OBJECT)]
        tcp = self.arms.model.frames[self.arms.arm(self.holder).tcp_frame_id]
        obj.placement = tcp.placement * pin.SE3(T[:3, :3], T[:3, 3])

    def _add_object(self, octree: coal.OcTree, tcp_frame_id: int) -> None:
        """Attach the object to the tcp frame and pair it with every robot geometry object."""
        frame = self.arms.model.frames[tcp_frame_id]
        obj = pin.GeometryObject(OBJECT, frame.parentJoint, tcp_frame_id, frame.placement, octree)
        index = self.geom_model.addGeometryObject(obj)
        for k, other in enumerate(self.geom_model.geometryObjects[:index]):
            self.object_pairs[other.name] = len(self.geom_model.collisionPairs)
            self.geom_model.addCollisionPair(pin.CollisionPair(k, index))

    def finger_pads(self, side: str) -> tuple[str, ...]:
        """Names of the geometry objects on one gripper's two fingers (its finger pads; DualArm.finger_pads)."""
        return self.arms.finger_pads(side)

    def colliding_pairs(
        self,
        q: np.ndarray,
        allowed: set[str] | frozenset[str] = frozenset(),
        moving: set[str] | frozenset[str] | None = None,
    ) -> list[tuple[str, str]]:
        """Names of all intersecting pairs at q.

        Args:
            q: full configuration (nq,) [rad, m].
            allowed: robot geometry object names that may touch the object (intended contacts,
                e.g. finger_pads(pusher)); the holder's finger pads always may.
            moving: check only the pairs with a geometry object of these sides (the held object
                belongs to the holder; OBJECT, "object", names it alone, for an object that moves in
                the grasp while its holder stays): along a path on which the other side holds still,
                the pairs without one cannot change from the path's first configuration. None: all.

        Returns:
            (name, name) per intersecting pair; the object is "object", the table "table_0".
        """
        data = self._data(frozenset(allowed) | self._always_allowed, moving)
        q = self.arms.check_q(q)
        if not pin.computeCollisions(self.arms.model, self.data, self._broadphase[id(data)], q, True):
            return []  # (the broad phase finds whether; the names come from a second, full pass)
        pin.computeCollisions(self.arms.model, self.data, self.geom_model, data, q, False)
        objects = self.geom_model.geometryObjects
        return [
            (objects[pair.first].name, objects[pair.second].name)
            for k, pair in enumerate(self.geom_model.collisionPairs)
            if data.activeCollisionPairs[k] and data.collisionResults[k].isCollision()
        ]

    def in_collision(
        self,
        q: np.ndarray,
        allowed: set[str] | frozenset[str] = frozenset(),
        moving: set[str] | frozenset[str] | None = None,
    ) -> bool:
        """True when any pair but the allowed object contacts intersects at q (stops at the first)."""
        data = self._data(frozenset(allowed) | self._always_allowed, moving)
        q = self.arms.check_q(q)
        return bool(pin.computeCollisions(self.arms.model, self.data, self._broadphase[id(data)], q, True))

    def _data(self, allowed: frozenset[str], moving) -> pin.GeometryData:
        """The GeometryData whose active pairs are those checked for `allowed` and `moving` (one per
        combination, made once: switching pairs on and off one by one costs more than a check)."""
        key = (allowed, None if moving is None else frozenset(moving))
        if key in self._datas:
            return self._datas[key]
        unknown = allowed - {g.name for g in self.geom_model.geometryObjects}
        if unknown:
            raise ExecutorError(f"allowed names no geometry object of the robot: {sorted(unknown)}")
        data = pin.GeometryData(self.geom_model)
        for name, k in self.object_pairs.items():
            if name in allowed:
                data.deactivateCollisionPair(k)
        if key[1] is not None:
            on_moving = self._geometries_of(key[1])
            for k, pair in enumerate(self.geom_model.collisionPairs):
                if pair.first not in on_moving and pair.second not in on_moving:
                    data.deactivateCollisionPair(k)
        self._datas[key] = data
        # coal's dynamic AABB tree over the same pairs (their active flags included): 7 times faster
        # than testing every pair on the YuMi at the holding pose, the same answers (tests)
        self._broadphase[id(data)] = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(
            self.arms.model, self.geom_model, data
        )
        return data

    def _geometries_of(self, sides: frozenset[str]) -> set[int]:
        """Indices of the geometry objects carried by the joints of these sides (the object by the
        holder's), and of the object itself when OBJECT is among them."""
        model = self.arms.model
        joints = {
            model.getJointId(name)
            for side in sides - {OBJECT}
            for name in (*self.arms.arm(side).joints, *self.arms.arm(side).finger_joints)
        }
        names = {OBJECT} & sides
        return {
            k
            for k, g in enumerate(self.geom_model.geometryObjects)
            if g.parentJoint in joints or g.name in names
        }


def object_octree(points: np.ndarray, resolution: float = RESOLUTION) -> coal.OcTree:
    """A coal OcTree of the voxels the points fall in, with the enclosed voxels filled.

    Args:
        points: (N, 3) points of a surface (or volume) [m], any frame; the tree is in the same frame.
        resolution: voxel edge [m].

    Raises:
        ExecutorError: an empty, badly shaped or non-finite cloud.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ExecutorError(f"an object cloud must have shape (N >= 1, 3), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ExecutorError("the object cloud contains NaN or inf")
    origin = points.min(axis=0) - resolution  # one empty voxel of border all round
    index = np.floor((points - origin) / resolution).astype(int)
    grid = np.zeros(index.max(axis=0) + 2, dtype=bool)
    grid[tuple(index.T)] = True
    filled = binary_fill_holes(grid)
    centres = origin + (np.argwhere(filled) + 0.5) * resolution
    return coal.makeOctree(centres, resolution)


class HandScreen:
    """One arm's hand (its last link, gripper and fingers, rigid with its tcp at the fingers' opening
    in q) placed at tcp poses alone, against everything that holds still while that arm moves: the
    table, the body, the other arm and the held object, where they are at q.

    The same pairs as the SceneChecker's; no IK, so it costs a few microseconds a pose. A hand that
    collides at a tcp target collides in any configuration that reaches it, so a Cartesian path can
    be screened before its IK is solved (the full check still follows on the configurations).
    """

    def __init__(self, checker: SceneChecker, side: str, q: np.ndarray) -> None:
        arms, geom = checker.arms, checker.geom_model
        arm = arms.arm(side)
        model = arms.model
        hand_joints = {model.getJointId(n) for n in (arm.joints[-1], *arm.finger_joints)}
        arm_joints = hand_joints | {model.getJointId(n) for n in arm.joints}
        data = model.createData()
        pin.framesForwardKinematics(model, data, arms.check_q(q))
        geom_data = pin.GeometryData(geom)
        pin.updateGeometryPlacements(model, data, geom, geom_data)
        world_T_tcp = data.oMf[arm.tcp_frame_id]
        self.model = pin.Model()
        hand_joint = self.model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "hand")
        self.data = self.model.createData()
        self.geom_model = pin.GeometryModel()
        hand, still = {}, {}
        for k, g in enumerate(geom.geometryObjects):
            if g.parentJoint in hand_joints:
                placement = world_T_tcp.inverse() * geom_data.oMg[k]
                hand[k] = self.geom_model.addGeometryObject(
                    pin.GeometryObject(g.name, hand_joint, placement, g.geometry)
                )
            elif g.parentJoint not in arm_joints:
                still[k] = self.geom_model.addGeometryObject(
                    pin.GeometryObject(g.name, 0, geom_data.oMg[k], g.geometry)
                )
        self.object_pairs: dict[str, int] = {}
        for pair in geom.collisionPairs:
            a, b = sorted((pair.first, pair.second), key=lambda k: k not in hand)
            if a in hand and b in still:
                if geom.geometryObjects[b].name == OBJECT:
                    self.object_pairs[geom.geometryObjects[a].name] = len(self.geom_model.collisionPairs)
                self.geom_model.addCollisionPair(pin.CollisionPair(hand[a], still[b]))
        self._checker, self._still, self.q = checker, still, np.array(q, float)
        self._still_data = pin.GeometryData(geom)
        object_index = next((k for k, g in enumerate(geom.geometryObjects) if g.name == OBJECT), None)
        self._object = still.get(object_index)
        self._datas: dict[frozenset[str], pin.GeometryData] = {}

    def set_object_pose(self, world_T_points: np.ndarray) -> None:
        """Place the held object's points (those given to SceneChecker.set_object) at world_T_points."""
        if self._object is not None:
            self.geom_model.geometryObjects[self._object].placement = pin.SE3(
                np.asarray(world_T_points, float)
            )

    def start_at(self, q: np.ndarray) -> None:
        """Screen from q on (the next push): what holds still is placed where it is at q. The hand
        is the one made at construction (its fingers as they were then)."""
        self.q = np.array(q, float)
        self.place_still(self.q)

    def place_still(self, q: np.ndarray) -> None:
        """Put what holds still (the other arm, the held object on it) where it is at q."""
        c = self._checker
        pin.updateGeometryPlacements(c.arms.model, c.data, c.geom_model, self._still_data, c.arms.check_q(q))
        for k, j in self._still.items():
            self.geom_model.geometryObjects[j].placement = self._still_data.oMg[k]

    def first_collision(
        self, world_T_tcps: list[np.ndarray], allowed: frozenset[str] = frozenset()
    ) -> tuple[int, tuple[str, str]] | None:
        """(index of the first pose, the pair) at which the hand collides, or None.

        Args:
            world_T_tcps: tcp poses (4x4) of the hand.
            allowed: hand geometry names that may touch the object (the pads at contact).
        """
        data = self._datas.get(allowed)
        if data is None:
            data = self._datas[allowed] = pin.GeometryData(self.geom_model)
            for name, k in self.object_pairs.items():
                if name in allowed:
                    data.deactivateCollisionPair(k)
        for i, T in enumerate(world_T_tcps):
            q = pin.SE3ToXYZQUAT(pin.SE3(T))
            if pin.computeCollisions(self.model, self.data, self.geom_model, data, q, True):
                pin.computeCollisions(self.model, self.data, self.geom_model, data, q, False)
                for k, pair in enumerate(self.geom_model.collisionPairs):
                    if data.activeCollisionPairs[k] and data.collisionResults[k].isCollision():
                        objects = self.geom_model.geometryObjects
                        return i, (objects[pair.first].name, objects[pair.second].name)
        return None

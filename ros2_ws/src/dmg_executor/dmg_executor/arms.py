"""The two arms of the YuMi (or another dual-arm robot from its RobotConfig, robot.py): per side the
joints (chain order), their indices in q, the tcp frame, the fingers, limits.

q is always the full model configuration (nq = 18 for the YuMi: 14 arm joints and 4 finger joints, in
the model's own joint order, which is *not* right-then-left: read indices from `Arm.q_idx`). Fingers
are set with `with_finger` and are not part of IK.

Limits:
    position: the model's (the URDF's <limit lower upper>, FACTS.md "ABB YuMi").
    velocity: the URDF's <limit velocity>: pi rad/s for joints 1, 2, 7, 3 and 6.98 rad/s (400 deg/s)
        for 4, 5, 6; 0.025 m/s per finger.
    acceleration: not published for the YuMi (the public MoveIt configs kth-ros-pkg/yumi and
        ros-industrial/abb_experimental `yumi_moveit_config/config/joint_limits.yaml` set
        has_acceleration_limits: false). Our choice, like the 5 to 10 rad/s^2 ur_moveit_config picks
        "conservatively" for UR arms: ACCELERATION_PER_VELOCITY times each joint's velocity limit,
        i.e. full speed in 0.5 s: 6.28 rad/s^2 for joints 1, 2, 7, 3, 13.96 rad/s^2 for 4, 5, 6,
        0.05 m/s^2 per finger.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

import yumi_description as yd
from dmg_executor.exceptions import ExecutorError
from dmg_executor.robot import RobotConfig, generic_collision_pairs

SIDES = yd.SIDES
ACCELERATION_PER_VELOCITY = 2.0  # [1/s]: acceleration limit = 2 x velocity limit (full speed in 0.5 s)
# Both grippers in front of the body, facing each other (rad, chain order 1, 2, 7, 3, 4, 5, 6): the
# right arm at yumi_description.RIGHT_ARM_IN_VIEW (in the Kinect's view, tcp at about (0.47, -0.52,
# 1.18) m in world), the left tcp 0.2 m to its left (+y), x forward, approach axis z along -y towards
# the right tcp. The left values are DualArmIK's solution from NEUTRAL["left"] (rounded to 1 mrad);
# collision-free, every joint at least 0.48 rad inside its limits. In this orientation the left tcp
# reaches points 6 to 8 cm to the left of the right tcp, not the right tcp itself: RIGHT_ARM_IN_VIEW
# is at the edge of the left arm's reach. The tests use FACING as "both arms in one region".
FACING: dict[str, list[float]] = {
    "right": list(yd.RIGHT_ARM_IN_VIEW),
    "left": [-0.31, 0.279, 0.001, 0.029, -1.404, 0.517, -2.081],
}


@dataclass(frozen=True)
class Arm:
    """One side's joints and frames.

    Attributes:
        side: "right" or "left".
        joints: the 7 arm joint names, chain order 1, 2, 7, 3, 4, 5, 6 (yumi_description.ARM_JOINTS).
        q_idx: their indices in q (all joints have one dof, so also their indices in v).
        v_idx: their indices in v.
        tcp_frame: the gripper's tcp frame name (yumi_description.GRIPPER_FRAMES[side]["tcp"]).
        tcp_frame_id: its index in model.frames.
        finger_joints: finger 1's joint and finger 2's (its mimic in the URDF).
        finger_q_idx: their indices in q.
        finger_signs: each finger joint's q is its sign times the finger's travel (YuMi: both +1;
            a mimic with multiplier -1, as on Baxter: -1).
    """

    side: str
    joints: tuple[str, ...]
    q_idx: np.ndarray
    v_idx: np.ndarray
    tcp_frame: str
    tcp_frame_id: int
    finger_joints: tuple[str, ...]
    finger_q_idx: np.ndarray
    finger_signs: tuple[float, ...] = (1.0, 1.0)

    def __repr__(self) -> str:
        return f"Arm({self.side!r}, tcp={self.tcp_frame!r}, q_idx={self.q_idx.tolist()})"


def _arm(model: pin.Model, side: str, robot: RobotConfig) -> Arm:
    """The Arm of one side of the model."""
    joint_ids = [model.getJointId(name) for name in robot.arm_joints[side]]
    finger_ids = [model.getJointId(name) for name in robot.finger_joints[side]]
    tcp = robot.tcp_frames[side]
    return Arm(
        side=side,
        joints=tuple(robot.arm_joints[side]),
        q_idx=_readonly([model.idx_qs[j] for j in joint_ids]),
        v_idx=_readonly([model.idx_vs[j] for j in joint_ids]),
        tcp_frame=tcp,
        tcp_frame_id=model.getFrameId(tcp),
        finger_joints=tuple(robot.finger_joints[side]),
        finger_q_idx=_readonly([model.idx_qs[j] for j in finger_ids]),
        finger_signs=tuple(robot.finger_signs[side]),
    )


def _readonly(values) -> np.ndarray:
    """An int array that cannot be written to."""
    array = np.array(values, dtype=int)
    array.setflags(write=False)
    return array


class DualArm:
    """A dual-arm robot's two arms on one Pinocchio model (the YuMi's by default, any robot's from its
    RobotConfig: `from_urdf`, `from_robot`).

    Attributes:
        model: the full Pinocchio model (nq = 18).
        data: a Data of it, used by tcp_pose (one DualArm per thread).
        collision_model: its collision geometry (yumi_description's boxes, cylinders, spheres).
        arms: side -> Arm.
        arm_q_idx: the 14 arm joint indices in q, right arm then left arm, chain order.
        lower, upper: position limits [rad or m], shape (nq,).
        velocity_limit: [rad/s or m/s], shape (nq,).
        acceleration_limit: [rad/s^2 or m/s^2], shape (nq,).
        robot: the robot's description (joints, frames, grippers; RobotConfig.yumi() for the YuMi).
    """

    model: pin.Model
    data: pin.Data
    collision_model: pin.GeometryModel
    arms: dict[str, Arm]
    arm_q_idx: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    acceleration_limit: np.ndarray

    def __init__(
        self,
        model: pin.Model,
        collision_model: pin.GeometryModel,
        acceleration_limit: np.ndarray | None = None,
        robot: RobotConfig | None = None,
    ) -> None:
        """Wrap a loaded model.

        Args:
            model: the robot model, with the joints and tcp frames of `robot`.
            collision_model: its collision geometry.
            acceleration_limit: per q entry [rad/s^2 or m/s^2]; default ACCELERATION_PER_VELOCITY x
                the model's velocity limits.
            robot: which joints are the arms and fingers, which frames the tcps; None: the YuMi of
                yumi_description (ARM_JOINTS, GRIPPER_JOINTS, GRIPPER_FRAMES).

        Raises:
            ExecutorError: a joint or tcp frame is missing, or a limit is not positive.
        """
        self.robot = robot = robot or RobotConfig.yumi()
        missing = [
            n
            for s in SIDES
            for n in (*robot.arm_joints[s], *robot.finger_joints[s])
            if not model.existJointName(n)
        ]
        missing += [robot.tcp_frames[s] for s in SIDES if not model.existFrame(robot.tcp_frames[s])]
        if missing:
            raise ExecutorError(f"the robot model has no joint or frame {missing}")
        self.model, self.data, self.collision_model = model, model.createData(), collision_model
        self.arms = {side: _arm(model, side, robot) for side in SIDES}
        self._pairs: list[tuple[int, int]] | None = None
        self.arm_q_idx = _readonly(np.concatenate([self.arms[s].q_idx for s in SIDES]))
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.velocity_limit = model.velocityLimit.copy()
        if acceleration_limit is None:
            acceleration_limit = ACCELERATION_PER_VELOCITY * self.velocity_limit
        self.acceleration_limit = np.array(acceleration_limit, dtype=float)
        if self.acceleration_limit.shape != (model.nq,):
            raise ExecutorError(
                f"acceleration_limit has shape {self.acceleration_limit.shape}, need ({model.nq},)"
            )
        for name, limit in (("velocity", self.velocity_limit), ("acceleration", self.acceleration_limit)):
            if not np.all(np.isfinite(limit) & (limit > 0)):
                raise ExecutorError(f"every {name} limit must be positive and finite, got {limit}")

    @classmethod
    def from_config(cls) -> DualArm:
        """The YuMi of yumi_description (robots/yumi/urdf/yumi.urdf) with the default limits."""
        model, collision_model, _ = yd.load_models()
        return cls(model, collision_model)

    @classmethod
    def from_urdf(cls, robot: RobotConfig) -> DualArm:
        """Another robot from its URDF (robot.urdf, meshes from robot.package_dir) with Pinocchio, and
        its table (robot.table, a box named table_0 fixed in the world) added to the collision model."""
        if robot.urdf is None:
            return cls(*yd.load_models()[:2], robot=robot)
        model, collision_model, _ = pin.buildModelsFromUrdf(str(robot.urdf), str(robot.package_dir))
        if robot.table is not None:
            box = pin.GeometryObject(
                "table_0", 0, 0, pin.SE3(np.eye(3), np.array(robot.table["position"], float)),
                coal.Box(*np.asarray(robot.table["size"], float)),
            )  # fmt: skip
            collision_model.addGeometryObject(box)
        return cls(model, collision_model, robot=robot)

    @classmethod
    def from_robot(cls, name: str) -> DualArm:
        """ "yumi", or the robot of dmg_executor's config/<name>.yaml (e.g. "baxter" from example-robot-data)."""
        return cls.from_config() if name == "yumi" else cls.from_urdf(RobotConfig.named(name))

    @property
    def nq(self) -> int:
        """Size of q (18 for the YuMi)."""
        return self.model.nq

    def __repr__(self) -> str:
        return f"DualArm({self.robot.name}, nq={self.nq}, tcp={[self.arms[s].tcp_frame for s in SIDES]})"

    def self_collision_pairs(self) -> list[tuple[int, int]]:
        """Geometry index pairs of the collision model to check: yumi_description's for the YuMi,
        robot.generic_collision_pairs (the same rule on the robot's own URDF, minus its SRDF's) else."""
        if self._pairs is None:  # (made once: the YuMi's take 2 ms, and every set_object asks)
            self._pairs = (
                yd.self_collision_pairs(self.model, self.collision_model)
                if self.robot.is_yumi
                else generic_collision_pairs(
                    self.model, self.collision_model, self.robot.urdf, self.robot.srdf
                )
            )
        return list(self._pairs)

    def gripper(self, side: str) -> dict:
        """The gripper numbers of one side (gripper.yaml's keys; closed_opening, 0 if absent)."""
        self.arm(side)
        return self.robot.grippers[side]

    def finger_pads(self, side: str) -> tuple[str, ...]:
        """Names of the collision geometry objects on one gripper's two fingers (its finger pads)."""
        finger_joints = {self.model.getJointId(name) for name in self.arm(side).finger_joints}
        return tuple(g.name for g in self.collision_model.geometryObjects if g.parentJoint in finger_joints)

    def closed_opening(self, side: str) -> float:
        """Distance between one gripper's pads at zero finger travel [m] (0 on the YuMi)."""
        return float(self.gripper(side).get("closed_opening", 0.0))

    def widest_opening(self, side: str) -> float:
        """Distance between one gripper's pads fully open [m]: closed_opening + 2 x stroke_per_finger."""
        return self.closed_opening(side) + 2 * float(self.gripper(side)["stroke_per_finger"])

    def opening(self, q: np.ndarray, side: str) -> float:
        """Distance between one gripper's pads at q [m]: closed_opening + 2 x the finger travel."""
        return self.closed_opening(side) + 2 * self.finger(q, side)

    def with_opening(self, q: np.ndarray, side: str, opening: float) -> np.ndarray:
        """A copy of q with one gripper's pads `opening` [m] apart (with_finger's limits)."""
        return self.with_finger(q, side, (opening - self.closed_opening(side)) / 2)

    def arm(self, side: str) -> Arm:
        """The Arm of "right" or "left"; ExecutorError for another name."""
        if side not in self.arms:
            raise ExecutorError(f"side must be one of {SIDES}, got {side!r}")
        return self.arms[side]

    def check_q(self, q: np.ndarray) -> np.ndarray:
        """q as a float array of shape (nq,); ExecutorError if misshaped or not finite."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ExecutorError(f"q has shape {q.shape}, the model needs ({self.nq},)")
        if not np.all(np.isfinite(q)):
            raise ExecutorError("q contains NaN or inf")
        return q

    def configuration(
        self, right: list[float] | None = None, left: list[float] | None = None, finger: float = 0.0
    ) -> np.ndarray:
        """q with the given arm joints [rad] (chain order; None: zeros) and per-finger travel [m]."""
        if self.robot.is_yumi:
            return yd.configuration(self.model, right=right, left=left, finger=finger)
        q = pin.neutral(self.model)
        for side, values in (("right", right), ("left", left)):
            if values is not None:
                q = self.with_arm(q, side, values)
        for side in SIDES:
            q = self.with_finger(q, side, finger)
        return q

    def arm_q(self, q: np.ndarray, side: str) -> np.ndarray:
        """The arm joint values [rad] of one side (7 on the YuMi), chain order."""
        return self.check_q(q)[self.arm(side).q_idx].copy()

    def with_arm(self, q: np.ndarray, side: str, values: np.ndarray) -> np.ndarray:
        """A copy of q with one side's arm joints [rad, chain order] replaced (7 on the YuMi)."""
        q = self.check_q(q).copy()
        values = np.asarray(values, dtype=float)
        n = len(self.arm(side).q_idx)
        if values.shape != (n,) or not np.all(np.isfinite(values)):
            raise ExecutorError(f"an arm takes {n} finite joint values, got shape {values.shape}")
        q[self.arm(side).q_idx] = values
        return q

    def tcp_poses(self, q: np.ndarray) -> dict[str, pin.SE3]:
        """side -> world_T_tcp (a pin.SE3, copied) of both grippers at q, from one forward kinematics pass."""
        pin.framesForwardKinematics(self.model, self.data, self.check_q(q))
        return {side: pin.SE3(self.data.oMf[self.arms[side].tcp_frame_id]) for side in SIDES}

    def tcp_pose(self, q: np.ndarray, side: str) -> np.ndarray:
        """world_T_tcp (4x4) of one side's gripper tcp frame at q."""
        arm = self.arm(side)
        pin.framesForwardKinematics(self.model, self.data, self.check_q(q))
        return self.data.oMf[arm.tcp_frame_id].homogeneous.copy()

    def finger(self, q: np.ndarray, side: str) -> float:
        """Finger 1's travel [m] of one side (each finger's distance from the closed position)."""
        arm = self.arm(side)
        return float(self.check_q(q)[arm.finger_q_idx[0]] * arm.finger_signs[0])

    def with_finger(self, q: np.ndarray, side: str, value: float) -> np.ndarray:
        """A copy of q with both fingers of one side at `value` [m] of travel (opening = 2 x value).

        Raises:
            ExecutorError: value outside the finger's stroke (0 to 0.025 m on the YuMi).
        """
        q = self.check_q(q).copy()
        arm = self.arm(side)
        idx, sign = arm.finger_q_idx, arm.finger_signs[0]
        lo, hi = sorted((float(self.lower[idx[0]]) * sign, float(self.upper[idx[0]]) * sign))
        if not (np.isfinite(value) and lo <= value <= hi):
            raise ExecutorError(f"{side} finger travel {value} m is outside {lo} to {hi} m")
        q[idx] = value * np.asarray(arm.finger_signs)
        return q

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True when every entry of q is within its position limits (+- tol [rad or m])."""
        q = self.check_q(q)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

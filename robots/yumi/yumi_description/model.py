"""The YuMi as a Pinocchio model: loading, joint names, configurations and frame poses."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from yumi_description.exceptions import ConfigurationError, UnknownFrameError
from yumi_description.paths import urdf_path

SIDES = ("right", "left")
_SUFFIX = {"right": "r", "left": "l"}
CHAIN = ("1", "2", "7", "3", "4", "5", "6")  # joint numbers from the body outwards

ARM_JOINTS: dict[str, list[str]] = {
    side: [f"yumi_joint_{i}_{_SUFFIX[side]}" for i in CHAIN] for side in SIDES
}
# gripper_<s>_joint drives finger 1 (gripper_<s>_finger_r); gripper_<s>_joint_m (finger 2) mimics it.
GRIPPER_JOINTS: dict[str, list[str]] = {
    side: [f"gripper_{_SUFFIX[side]}_joint", f"gripper_{_SUFFIX[side]}_joint_m"] for side in SIDES
}
# Neutral arm poses of the DMG authors' YuMi interface (FACTS.md), rad, chain order 1, 2, 7, 3, 4, 5, 6.
# Both arms then hang beside the body at shoulder height, grippers pointing down (see docs/ROBOT.md).
NEUTRAL: dict[str, list[float]] = {
    "right": [-0.23, -1.82, -1.0, 0.0, 2.0, -1.4, 0.0],
    "left": [0.3, -2.0, 0.8, 0.0, 1.0, 1.6, -0.5],
}
# The right arm with its gripper in front of the body, about 1.1 m from the Kinect and inside its
# image (chain order, rad); found by hand for the simulated scenes and the perception tests.
RIGHT_ARM_IN_VIEW: list[float] = [0.517, -1.225, -0.603, -0.324, 2.55, -0.886, -0.721]
# The order a YuMi driver publishes joint_states in: right arm, left arm, then the fingers.
JOINT_STATE_NAMES: list[str] = [
    *ARM_JOINTS["right"],
    *ARM_JOINTS["left"],
    *GRIPPER_JOINTS["right"],
    *GRIPPER_JOINTS["left"],
]
GRIPPER_FRAMES: dict[str, dict[str, str]] = {
    side: {
        "base": f"gripper_{_SUFFIX[side]}_base",
        "tcp": f"gripper_{_SUFFIX[side]}_tcp",
        "finger1_tip": f"gripper_{_SUFFIX[side]}_finger_r_tip",
        "finger2_tip": f"gripper_{_SUFFIX[side]}_finger_l_tip",
    }
    for side in SIDES
}
CAMERA_FRAME = "kinect_depth_optical_frame"
BODY_FRAME = "yumi_body"


def load_models() -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel]:
    """(model, collision model, visual model) of yumi.urdf; finger mimics are independent joints."""
    return pin.buildModelsFromUrdf(str(urdf_path()))


def _set_joints(model: pin.Model, q: np.ndarray, names: Sequence[str], values: Sequence[float]) -> None:
    """Write values into q at the given (one-dof) joints."""
    if len(values) != len(names):
        raise ConfigurationError(f"expected {len(names)} values for {names[0]}.., got {len(values)}")
    for name, value in zip(names, values, strict=True):
        if not model.existJointName(name):
            raise ConfigurationError(f"model has no joint {name!r}")
        if not np.isfinite(value):
            raise ConfigurationError(f"joint {name} value {value} is not finite")
        q[model.idx_qs[model.getJointId(name)]] = float(value)


def configuration(
    model: pin.Model,
    right: Sequence[float] | None = None,
    left: Sequence[float] | None = None,
    finger: float | dict[str, float] = 0.0,
) -> np.ndarray:
    """q with the given arm joints (chain order; None keeps zeros) and per-finger opening (m)."""
    q = pin.neutral(model)
    for side, values in (("right", right), ("left", left)):
        if values is not None:
            _set_joints(model, q, ARM_JOINTS[side], values)
    fingers = finger if isinstance(finger, dict) else dict.fromkeys(SIDES, finger)
    for side, opening in fingers.items():
        _set_joints(model, q, GRIPPER_JOINTS[side], [opening, opening])
    return q


def configuration_from_joint_positions(
    model: pin.Model, names: Sequence[str], positions: Sequence[float], base: np.ndarray | None = None
) -> np.ndarray:
    """q from named joint positions (a JointState); joints not named keep base (default: zeros)."""
    if len(names) != len(positions):
        raise ConfigurationError(f"{len(names)} joint names but {len(positions)} positions")
    q = pin.neutral(model) if base is None else check_configuration(model, base).copy()
    _set_joints(model, q, list(names), list(positions))
    return q


def joint_positions(model: pin.Model, q: np.ndarray, names: Sequence[str] = JOINT_STATE_NAMES) -> list[float]:
    """The values of the named joints in q (default: JOINT_STATE_NAMES order)."""
    q = check_configuration(model, q)
    for name in names:
        if not model.existJointName(name):
            raise ConfigurationError(f"model has no joint {name!r}")
    return [float(q[model.idx_qs[model.getJointId(name)]]) for name in names]


def neutral_configuration(model: pin.Model, finger: float = 0.0) -> np.ndarray:
    """q of the NEUTRAL arm poses with both grippers at the given per-finger opening."""
    return configuration(model, NEUTRAL["right"], NEUTRAL["left"], finger)


def arm_values(model: pin.Model, q: np.ndarray, side: str) -> np.ndarray:
    """The 7 arm joint values of one side, chain order."""
    return np.array([q[model.idx_qs[model.getJointId(name)]] for name in ARM_JOINTS[side]])


def check_configuration(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """q as a float array of size model.nq, or a ConfigurationError."""
    q = np.asarray(q, dtype=float)
    if q.shape != (model.nq,):
        raise ConfigurationError(f"configuration has shape {q.shape}, the model needs ({model.nq},)")
    if not np.all(np.isfinite(q)):
        raise ConfigurationError("configuration contains NaN or inf")
    return q


def frame_id(model: pin.Model, frame_name: str) -> int:
    """Index of a frame, or UnknownFrameError."""
    if not model.existFrame(frame_name):
        raise UnknownFrameError(f"the YuMi model has no frame {frame_name!r}")
    return model.getFrameId(frame_name)


def frame_pose(model: pin.Model, data: pin.Data, q: np.ndarray, frame_name: str) -> np.ndarray:
    """world_T_frame (4x4) at configuration q."""
    fid = frame_id(model, frame_name)
    pin.framesForwardKinematics(model, data, check_configuration(model, q))
    return data.oMf[fid].homogeneous.copy()


def relative_pose(model: pin.Model, data: pin.Data, q: np.ndarray, a: str, b: str) -> np.ndarray:
    """a_T_b (4x4) at configuration q."""
    world_T_a = frame_pose(model, data, q, a)
    world_T_b = data.oMf[frame_id(model, b)].homogeneous
    return np.linalg.solve(world_T_a, world_T_b)

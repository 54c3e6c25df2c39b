"""yumi_description: locate and load the YuMi model (URDF, configs, Pinocchio models, shapes, collisions)."""

from yumi_description.collision import CollisionChecker, in_self_collision, self_collision_pairs
from yumi_description.exceptions import (
    ConfigNotFoundError,
    ConfigurationError,
    UnknownFrameError,
    YumiDescriptionError,
)
from yumi_description.model import (
    ARM_JOINTS,
    BODY_FRAME,
    CAMERA_FRAME,
    GRIPPER_FRAMES,
    GRIPPER_JOINTS,
    JOINT_STATE_NAMES,
    NEUTRAL,
    SIDES,
    arm_values,
    check_configuration,
    configuration,
    configuration_from_joint_positions,
    frame_pose,
    joint_positions,
    load_models,
    neutral_configuration,
    relative_pose,
)
from yumi_description.paths import config_path, load_config, share_directory, urdf_path
from yumi_description.shapes import CAMERA_LINKS, LinkShape, link_shapes

__all__ = [
    "ARM_JOINTS",
    "BODY_FRAME",
    "CAMERA_FRAME",
    "CAMERA_LINKS",
    "GRIPPER_FRAMES",
    "GRIPPER_JOINTS",
    "JOINT_STATE_NAMES",
    "NEUTRAL",
    "SIDES",
    "CollisionChecker",
    "ConfigNotFoundError",
    "ConfigurationError",
    "LinkShape",
    "UnknownFrameError",
    "YumiDescriptionError",
    "arm_values",
    "check_configuration",
    "config_path",
    "configuration",
    "configuration_from_joint_positions",
    "frame_pose",
    "in_self_collision",
    "joint_positions",
    "link_shapes",
    "load_config",
    "load_models",
    "neutral_configuration",
    "relative_pose",
    "self_collision_pairs",
    "share_directory",
    "urdf_path",
]

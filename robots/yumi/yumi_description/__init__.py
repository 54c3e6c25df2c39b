"""yumi_description: locate and load the YuMi model (URDF, configs, Pinocchio models, shapes, collisions).

Names are loaded on first use (PEP 562), so that reading a config (load_config) does not import
Pinocchio and coal (about 0.2 s); `from yumi_description import X` works as before.
"""

import importlib

_SOURCES = {
    "collision": ("CollisionChecker", "in_self_collision", "self_collision_pairs"),
    "exceptions": ("ConfigNotFoundError", "ConfigurationError", "UnknownFrameError", "YumiDescriptionError"),
    "model": (
        "ARM_JOINTS",
        "BODY_FRAME",
        "CAMERA_FRAME",
        "GRIPPER_FRAMES",
        "GRIPPER_JOINTS",
        "JOINT_STATE_NAMES",
        "NEUTRAL",
        "RIGHT_ARM_IN_VIEW",
        "SIDES",
        "arm_values",
        "check_configuration",
        "configuration",
        "configuration_from_joint_positions",
        "frame_pose",
        "joint_positions",
        "load_models",
        "neutral_configuration",
        "relative_pose",
    ),
    "paths": ("config_path", "load_config", "share_directory", "urdf_path"),
    "shapes": ("CAMERA_LINKS", "LinkShape", "link_shapes"),
}
_MODULE_OF = {name: module for module, names in _SOURCES.items() for name in names}


def __getattr__(name: str):
    if name in _MODULE_OF:
        value = getattr(importlib.import_module(f"{__name__}.{_MODULE_OF[name]}"), name)
        globals()[name] = value
        return value
    if name in _SOURCES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_MODULE_OF))


__all__ = sorted(_MODULE_OF)  # every name of _SOURCES, loaded on first use

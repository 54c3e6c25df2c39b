"""Where the URDF and the YAML configs of the YuMi live."""

from __future__ import annotations

from pathlib import Path

import yaml

from yumi_description.exceptions import ConfigNotFoundError

PACKAGE_NAME = "yumi_description"


def share_directory() -> Path:
    """The package's share folder: the source tree (robots/yumi) or, when installed, the ament share."""
    source = Path(__file__).resolve().parent.parent
    if (source / "urdf" / "yumi.urdf").is_file():
        return source
    from ament_index_python.packages import get_package_share_directory  # only for installed layouts

    return Path(get_package_share_directory(PACKAGE_NAME))


def urdf_path() -> Path:
    """Path of yumi.urdf."""
    return share_directory() / "urdf" / "yumi.urdf"


def config_path(name: str) -> Path:
    """Path of config/<name>.yaml (name given with or without '.yaml')."""
    filename = name if name.endswith(".yaml") else f"{name}.yaml"
    path = share_directory() / "config" / filename
    if not path.is_file():
        known = sorted(p.stem for p in (share_directory() / "config").glob("*.yaml"))
        raise ConfigNotFoundError(f"no config {filename!r} in {path.parent} (known: {known})")
    return path


def load_config(name: str) -> dict:
    """The YAML config <name> as a dict."""
    with config_path(name).open() as stream:
        data = yaml.safe_load(stream)
    if not isinstance(data, dict):
        raise ConfigNotFoundError(f"config {name!r} is not a mapping")
    return data

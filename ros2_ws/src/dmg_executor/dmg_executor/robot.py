"""A dual-arm robot as the executor needs it: which joints are the arms, which frames the grippers, the
fingers, where the camera is, the table, the holding pose; the YuMi's from yumi_description, another
robot's from a YAML file beside this package (config/baxter.yaml; docs/EXECUTOR.md, "Another robot").

Config keys (config/baxter.yaml is the example):

    name:     the robot's name
    urdf:     {distribution: the pip distribution that installs the robot files, path: the URDF's path
              under that distribution's share folder}; `package://` meshes resolve against the same folder
    srdf:     (optional) an SRDF beside it whose <disable_collisions> pairs are not checked
    arms:     side -> the arm's joints in chain order (body outwards); both sides the same length
    fingers:  side -> {joints: [finger 1 (the driven joint), finger 2 (its mimic)], signs: [s1, s2]}:
              each finger joint's q is its sign times the finger's travel (0: closed)
    tcp:      side -> the gripper's tcp frame: y along the grasp line, z the approach (palm towards the
              fingertips), origin midway between the fingertip contacts
    camera:   the camera's optical frame (z forward)
    holder, pusher: which side holds the object and which pushes it
    grippers: side -> that gripper's numbers, robots/yumi/config/gripper.yaml's keys, of the pads that
              touch the object in that side's role (the holder's inner pads; the pusher's outer faces),
              plus closed_opening: the distance between those pads' inner faces at zero travel [m]
    table:    (optional) {size: [x, y, z], position: [x, y, z]} a box fixed in the world [m]
    hold:     {position, rotation (rows), arms: {right: [...], left: [...]}}: the holding tcp's pose
              for pushing and the arm joints that put it there (scripts/find_hold_pose.py --robot)
    search:   (optional) find_hold_pose.py's grid and start for this robot
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

import yumi_description as yd
from dmg_executor.exceptions import ExecutorError

SIDES = yd.SIDES
CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"  # the source tree (editable install)


@dataclass(frozen=True)
class RobotConfig:
    """A dual-arm robot's description (module doc: the keys). Sides are "right" and "left"."""

    name: str
    arm_joints: dict[str, tuple[str, ...]]
    finger_joints: dict[str, tuple[str, ...]]
    finger_signs: dict[str, tuple[float, ...]]
    tcp_frames: dict[str, str]
    camera_frame: str
    grippers: dict[str, dict]
    holder: str = "right"
    pusher: str = "left"
    hold: dict = field(default_factory=dict)
    table: dict | None = None
    urdf: Path | None = None  # None: the YuMi's (yumi_description)
    package_dir: Path | None = None  # the folder package:// URIs resolve against
    srdf: Path | None = None
    search: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        return f"RobotConfig({self.name!r}, tcp={self.tcp_frames}, holder={self.holder!r})"

    @property
    def is_yumi(self) -> bool:
        """The YuMi of yumi_description (its own collision pairs, configuration and gripper.yaml)."""
        return self.urdf is None

    @classmethod
    def yumi(cls) -> RobotConfig:
        """The YuMi of yumi_description (robots/yumi): SmartGrippers of gripper.yaml on both sides."""
        gripper = yd.load_config("gripper")
        return cls(
            name="yumi",
            arm_joints={s: tuple(yd.ARM_JOINTS[s]) for s in SIDES},
            finger_joints={s: tuple(yd.GRIPPER_JOINTS[s]) for s in SIDES},
            finger_signs={s: (1.0, 1.0) for s in SIDES},
            tcp_frames={s: yd.GRIPPER_FRAMES[s]["tcp"] for s in SIDES},
            camera_frame=yd.CAMERA_FRAME,
            grippers={s: gripper for s in SIDES},
        )

    @classmethod
    def from_yaml(cls, path: str | Path) -> RobotConfig:
        """A robot from its YAML config (module doc); ExecutorError for a missing key or file."""
        path = Path(path)
        if not path.is_file():
            raise ExecutorError(f"no robot config {path}")
        c = yaml.safe_load(path.read_text())
        try:
            urdf, package_dir = installed_file(c["urdf"]["distribution"], c["urdf"]["path"])
            srdf = installed_file(c["urdf"]["distribution"], c["srdf"])[0] if c.get("srdf") else None
            return cls(
                name=str(c["name"]),
                arm_joints={s: tuple(c["arms"][s]) for s in SIDES},
                finger_joints={s: tuple(c["fingers"][s]["joints"]) for s in SIDES},
                finger_signs={s: tuple(float(v) for v in c["fingers"][s]["signs"]) for s in SIDES},
                tcp_frames={s: str(c["tcp"][s]) for s in SIDES},
                camera_frame=str(c["camera"]),
                grippers={s: dict(c["grippers"][s]) for s in SIDES},
                holder=str(c.get("holder", "right")),
                pusher=str(c.get("pusher", "left")),
                hold=dict(c.get("hold") or {}),
                table=c.get("table"),
                urdf=urdf,
                package_dir=package_dir,
                srdf=srdf,
                search=dict(c.get("search") or {}),
            )
        except KeyError as e:
            raise ExecutorError(f"robot config {path} lacks the key {e}") from None

    @classmethod
    def named(cls, name: str) -> RobotConfig:
        """ "yumi", or a robot with a config/<name>.yaml beside this package (e.g. "baxter")."""
        return cls.yumi() if name == "yumi" else cls.from_yaml(config_path(name))

    def hold_arms(self) -> dict[str, list[float]]:
        """side -> the arm joints [rad, chain order] of the holding pose (ExecutorError if none)."""
        if self.is_yumi:
            from dmg_executor.sim import HOLD_ARMS

            return HOLD_ARMS
        if "arms" not in self.hold:
            raise ExecutorError(
                f"the {self.name} config has no hold: arms (scripts/find_hold_pose.py finds them)"
            )
        return {s: [float(v) for v in self.hold["arms"][s]] for s in SIDES}

    def hold_pose(self) -> np.ndarray:
        """world_T_tcp (4x4) of the holding gripper at the pushing pose."""
        if self.is_yumi:
            from dmg_executor.sim import hold_pose

            return hold_pose()
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = np.array(self.hold["rotation"], float), np.array(self.hold["position"], float)
        return T


def config_path(name: str) -> Path:
    """config/<name>.yaml of dmg_executor: the source tree's, else the installed share/ one."""
    here = CONFIG_DIR / f"{name}.yaml"
    if here.is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("dmg_executor")) / "config" / f"{name}.yaml"
    except Exception:  # noqa: BLE001 (no ament index: a pip install's share/)
        import sys

        return Path(sys.prefix) / "share" / "dmg_executor" / "config" / f"{name}.yaml"


def installed_file(distribution: str, path: str) -> tuple[Path, Path]:
    """(the file, its share folder) of a file a pip distribution installs under some share/ folder
    (example-robot-data 6.0 puts its robots in site-packages/cmeel.prefix/share/example-robot-data/).

    Raises:
        ExecutorError: the distribution is not installed or has no such file.
    """
    try:
        dist = importlib.metadata.distribution(distribution)
    except importlib.metadata.PackageNotFoundError:
        raise ExecutorError(
            f"the {distribution} distribution is not installed (pip install {distribution})"
        ) from None
    suffix = f"share/{path}"
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith(suffix):
            full = Path(dist.locate_file(f))
            return full, Path(str(full)[: -len(path)])
    raise ExecutorError(f"{distribution} {dist.version} installs no share/{path}")


def generic_collision_pairs(model, geom_model, urdf: Path, srdf: Path | None = None) -> list[tuple[int, int]]:
    """Geometry index pairs worth checking on any robot, by yumi_description's rule: not both fixed to
    the world, and links at least MIN_JOINTS_APART joints apart in the URDF's link graph (closer ones
    touch at their joints); an object on no URDF link (the table) against everything that moves.
    Pairs an SRDF disables (<disable_collisions>) are left out."""
    from yumi_description.collision import MIN_JOINTS_APART, joints_apart

    graph = _link_graph(urdf)
    links = [model.frames[g.parentFrame].name for g in geom_model.geometryObjects]
    apart = {link: joints_apart(graph, link) for link in set(links) if link in graph}
    disabled = _srdf_disabled(srdf) if srdf is not None else set()
    objects = geom_model.geometryObjects
    pairs = []
    for a in range(len(links)):
        for b in range(a + 1, len(links)):
            if objects[a].parentJoint == 0 and objects[b].parentJoint == 0:
                continue
            if frozenset((links[a], links[b])) in disabled:
                continue
            if (
                links[a] not in apart
                or links[b] not in apart
                or apart[links[a]].get(links[b], 0) >= MIN_JOINTS_APART
            ):
                pairs.append((a, b))
    return pairs


def _link_graph(urdf: Path) -> dict[str, list[str]]:
    """Undirected link adjacency of a URDF, one edge per <joint> of the robot (fixed ones included;
    not the <joint> names inside <transmission>s, which yumi_description.collision.link_graph reads)."""
    import xml.etree.ElementTree as ET

    graph: dict[str, list[str]] = {}
    for joint in ET.parse(urdf).getroot().findall("joint"):
        parent, child = joint.find("parent").get("link"), joint.find("child").get("link")
        graph.setdefault(parent, []).append(child)
        graph.setdefault(child, []).append(parent)
    return graph


def _srdf_disabled(srdf: Path) -> set[frozenset[str]]:
    """The link pairs an SRDF's <disable_collisions> elements name."""
    import xml.etree.ElementTree as ET

    root = ET.parse(srdf).getroot()
    return {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}

"""One depth frame through perception: depth to points, robot self-filter, segmentation into Pv (ROS-free)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmg_perception.camera import Camera, depth_to_meters, depth_to_points
from dmg_perception.exceptions import CameraError
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter


@dataclass
class FrameResult:
    """Filtered depth (m, NaN where removed or invalid), robot mask, Pv in the gripper frame (None: no object)."""

    depth: np.ndarray
    mask: np.ndarray
    Pv: np.ndarray | None
    message: str = ""


@dataclass
class RobotView:
    """The YuMi model and where the camera and the holding gripper are at a configuration."""

    camera_frame: str = "kinect_depth_optical_frame"
    gripper_frame: str = "gripper_r_tcp"
    skip_links: tuple[str, ...] = ()

    def __post_init__(self):
        import yumi_description as yd

        self.yd = yd
        self.model, self.collision_model, _ = yd.load_models()
        self.data = self.model.createData()
        self.skip_links = tuple(self.skip_links) + tuple(yd.CAMERA_LINKS)
        for frame in (self.camera_frame, self.gripper_frame):  # UnknownFrameError now rather than per frame
            if not self.model.existFrame(frame):
                raise yd.UnknownFrameError(f"the YuMi model has no frame {frame!r}")

    def configuration(self, names: list[str], positions: list[float]) -> np.ndarray:
        """q from a joint state's names and positions."""
        return self.yd.configuration_from_joint_positions(self.model, list(names), list(positions))

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
        """world_T_camera, world_T_gripper and the robot's primitives at q."""
        yd = self.yd
        world_T_camera = yd.frame_pose(self.model, self.data, q, self.camera_frame)
        world_T_gripper = yd.frame_pose(self.model, self.data, q, self.gripper_frame)
        return (
            world_T_camera,
            world_T_gripper,
            yd.link_shapes(self.model, self.collision_model, q, self.skip_links),
        )

    def finger_pads(self, q: np.ndarray):
        """The holding gripper's two finger pads at q, in the gripper frame (contacts.FingerPad);
        ValueError when the gripper frame is not one of the grippers' (no fingers to take)."""
        from dmg_perception.contacts import finger_pads

        yd = self.yd
        side = next((s for s, f in yd.GRIPPER_FRAMES.items() if self.gripper_frame in f.values()), None)
        if side is None:
            raise ValueError(f"{self.gripper_frame!r} is not a frame of either gripper: no finger contacts")
        tips = [
            yd.relative_pose(self.model, self.data, q, self.gripper_frame, yd.GRIPPER_FRAMES[side][k])
            for k in ("finger1_tip", "finger2_tip")
        ]
        if not hasattr(self, "_pad_size"):  # read once: (width, length, depth) of a finger pad
            cfg = yd.load_config("gripper")
            self._pad_size = tuple(float(cfg[k]) for k in ("finger_width", "finger_length", "finger_depth"))
        return finger_pads(*tips, *self._pad_size)


def process_frame(
    depth_raw: np.ndarray,
    encoding: str,
    camera: Camera,
    world_T_camera: np.ndarray,
    world_T_gripper: np.ndarray,
    shapes: list,
    self_filter: SelfFilter,
    segmenter: Segmenter,
) -> FrameResult:
    """Filter the robot out of one depth image and segment the held object."""
    depth = depth_to_meters(depth_raw, encoding)
    if depth.shape != (camera.height, camera.width):
        raise CameraError(
            f"depth image is {depth.shape[1]}x{depth.shape[0]} but camera_info says {camera.width}x{camera.height}"
        )
    filtered = self_filter.apply(depth, shapes, np.linalg.inv(world_T_camera))
    P, _ = depth_to_points(filtered.depth, camera)
    if len(P) == 0:
        return FrameResult(filtered.depth, filtered.mask, None, "no valid depth left after the self-filter")
    try:
        seg = segmenter.segment(P, world_T_camera, world_T_gripper)
    except ValueError as e:
        return FrameResult(filtered.depth, filtered.mask, None, str(e))
    return FrameResult(filtered.depth, filtered.mask, seg.Pv)

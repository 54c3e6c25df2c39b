"""HeldObjectSim: a kinematic YuMi holding an object in its right gripper, seen by the rendered Kinect.

It publishes what the real robot would (depth 16UC1 in mm, camera_info, joint_states), so the same
nodes run against it and its sessions can be recorded into bags.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CameraInfo, Image, JointState

import yumi_description as yd
from dmg_perception.camera import Camera
from dmg_perception.cloud_msg import fill_image
from dmg_perception.scene import render_frame
from dmg_perception.shapes import Shape, pose, ycb_shape


def stamp(t_ns: int) -> Time:
    """A builtin_interfaces/Time of t_ns nanoseconds."""
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


@dataclass
class HeldObjectSim:
    """The YuMi holding `shape` at tcp_T_object in its right gripper, the left arm at its neutral pose."""

    shape: Shape = field(default_factory=lambda: ycb_shape("hammer"))
    tcp_T_object: np.ndarray = field(default_factory=lambda: pose((0.05, 0.0, 0.0)))
    right_arm: list[float] = field(default_factory=lambda: list(yd.RIGHT_ARM_IN_VIEW))
    finger: float | None = (
        None  # each finger's travel (m); None: half the object's width along the grasp line
    )

    def __post_init__(self):
        if self.finger is None:
            self.finger = self.width_at_grasp() / 2
        stroke = float(yd.load_config("gripper")["stroke_per_finger"])
        if not 0.0 <= self.finger <= stroke:
            raise ValueError(
                f"the object is {2000 * self.finger:.0f} mm wide at the grasp; the gripper opens 0 to {2000 * stroke:.0f} mm"
            )
        self.model, self.collision_model, _ = yd.load_models()
        self.data = self.model.createData()
        self.camera = Camera.from_yaml(yd.config_path("kinect"))
        self.q = yd.configuration(
            self.model, right=self.right_arm, left=yd.NEUTRAL["left"], finger=self.finger
        )
        self.world_T_camera = yd.frame_pose(self.model, self.data, self.q, yd.CAMERA_FRAME)
        self.world_T_tcp = yd.frame_pose(self.model, self.data, self.q, "gripper_r_tcp")
        self.mesh = self.shape.mesh()

    def width_at_grasp(self) -> float:
        """The object's width along the gripper's y axis (the grasp line) through the grasp centre."""
        P, _ = self.shape.sample_surface(40000, rng=0)
        tcp_P = P @ self.tcp_T_object[:3, :3].T + self.tcp_T_object[:3, 3]
        near_line = np.hypot(tcp_P[:, 0], tcp_P[:, 2]) < 0.004
        if not near_line.any():
            raise ValueError("the grasp line does not pass through the object: hold it elsewhere")
        return float(np.ptp(tcp_P[near_line, 1]))

    def depth(self, rng: np.random.Generator) -> np.ndarray:
        """A noisy Kinect depth image [m, NaN where there is no reading]."""
        shapes = yd.link_shapes(self.model, self.collision_model, self.q, skip_links=yd.CAMERA_LINKS)
        objects = [(self.mesh, self.world_T_tcp @ self.tcp_T_object)]
        return render_frame(self.camera, np.linalg.inv(self.world_T_camera), shapes, objects, rng=rng).depth

    def camera_info(self, t_ns: int) -> CameraInfo:
        """The Kinect's CameraInfo (plumb-bob, no distortion)."""
        c = self.camera
        msg = CameraInfo(width=c.width, height=c.height, distortion_model="plumb_bob")
        msg.header.stamp, msg.header.frame_id = stamp(t_ns), yd.CAMERA_FRAME
        msg.d = [0.0] * 5
        msg.k = [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
        msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        msg.p = [c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        return msg

    def joint_state(self, t_ns: int) -> JointState:
        """The robot's joint positions, named as the YuMi driver names them."""
        names = list(yd.JOINT_STATE_NAMES)
        msg = JointState(name=names, position=yd.joint_positions(self.model, self.q, names))
        msg.header.stamp = stamp(t_ns)
        return msg

    def depth_image(self, t_ns: int, rng: np.random.Generator) -> Image:
        """The depth image as the Kinect driver publishes it: 16UC1 in millimetres, 0 where invalid."""
        d = self.depth(rng)
        mm = np.where(np.isfinite(d), np.round(d * 1000.0), 0).astype(np.uint16)
        return fill_image(Image(), mm, "16UC1", yd.CAMERA_FRAME, stamp(t_ns))

    def session(self, frames: int, rate: float = 30.0, seed: int = 0, t0_ns: int = 1_700_000_000_000_000_000):
        """(topic, t_ns, message) triples of `frames` Kinect frames with joint states at 3x the rate."""
        rng = np.random.default_rng(seed)
        period = int(1e9 / rate)
        for i in range(frames):
            t = t0_ns + i * period
            for k in range(3):
                yield "/joint_states", t + k * period // 3, self.joint_state(t + k * period // 3)
            yield "/kinect/depth/camera_info", t, self.camera_info(t)
            yield "/kinect/depth/image_raw", t, self.depth_image(t, rng)

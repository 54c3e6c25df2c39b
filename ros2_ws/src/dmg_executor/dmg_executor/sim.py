"""HeldObjectSim: a kinematic YuMi holding an object in its right gripper, seen by the rendered Kinect.

It publishes what the real robot would (depth 16UC1 in mm, camera_info, joint_states), so the same
nodes run against it and its sessions can be recorded into bags.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CameraInfo, Image, JointState

import yumi_description as yd
from dmg_perception.camera import Camera
from dmg_perception.cloud_msg import fill_image
from dmg_perception.scene import render_frame
from dmg_perception.shapes import Shape, pose, ycb_shape

RGB_FRAME = "kinect_rgb_optical_frame"  # the colour camera (rgb.depth_T_color from the depth sensor)


def stamp(t_ns: int) -> Time:
    """A builtin_interfaces/Time of t_ns nanoseconds."""
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def camera_info(c: Camera, frame: str, t_ns: int) -> CameraInfo:
    """A camera's CameraInfo (plumb-bob, no distortion)."""
    msg = CameraInfo(width=c.width, height=c.height, distortion_model="plumb_bob")
    msg.header.stamp, msg.header.frame_id = stamp(t_ns), frame
    msg.d = [0.0] * 5
    msg.k = [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def rgb_image(image: np.ndarray, frame: str, t_ns: int) -> Image:
    """An rgb8 sensor_msgs/Image of an (H, W, 3) uint8 array."""
    h, w, _ = image.shape
    msg = Image(height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w)
    msg.data = np.ascontiguousarray(image).tobytes()
    msg.header.stamp, msg.header.frame_id = stamp(t_ns), frame
    return msg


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

    def follow(self, sim: PushSim) -> None:
        """Render what a PushSim has now: its configuration and the object where its pushes put it."""
        self.q, self.tcp_T_object = sim.q, sim.obj.H_T_mesh
        self.world_T_tcp = sim.arms.tcp_pose(sim.q, sim.holder)
        self.world_T_camera = yd.frame_pose(self.model, self.data, sim.q, yd.CAMERA_FRAME)

    def depth(self, rng: np.random.Generator) -> np.ndarray:
        """A noisy Kinect depth image [m, NaN where there is no reading]."""
        shapes = yd.link_shapes(self.model, self.collision_model, self.q, skip_links=yd.CAMERA_LINKS)
        objects = [(self.mesh, self.world_T_tcp @ self.tcp_T_object)]
        return render_frame(self.camera, np.linalg.inv(self.world_T_camera), shapes, objects, rng=rng).depth

    def camera_info(self, t_ns: int) -> CameraInfo:
        """The Kinect's CameraInfo (plumb-bob, no distortion)."""
        return camera_info(self.camera, yd.CAMERA_FRAME, t_ns)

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


# The holding tcp's pose for pushing (world): 40 cm in front of the body, 4 cm right of its centre,
# 30 cm above the table; the gripper points left (z = +y of the world) with the grasp line up (y = +z),
# so pushes (in the tcp's x-z plane) are horizontal. Chosen by scripts/find_hold_pose.py: of 72 poses
# in front of the YuMi, where the left arm reached the most pusher contacts around a held object
# (15 of 16), with the holder's joints farthest from their limits (0.35 rad).
HOLD_POSITION = (0.40, -0.04, 1.05)
HOLD_ROTATION = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
# Arm joints (chain order, rad) that put the holding tcp at hold_pose() and the pusher's tcp above the
# object, pointing down (scripts/find_hold_pose.py; a test checks them by forward kinematics);
# collision-free.
HOLD_ARMS = {
    "right": [1.6343, -1.8943, -0.7354, 0.7114, 1.9753, -1.1842, -2.6709],
    "left": [1.0271, -1.1801, -0.2505, 0.83, -0.17, 0.8207, -2.8238],
}


def hold_pose() -> np.ndarray:
    """world_T_tcp of the holding gripper at the pushing pose."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = HOLD_ROTATION, HOLD_POSITION
    return T


@dataclass
class PushSim:
    """The kinematic YuMi at `rate` Hz holding `shape` in one gripper; the other gripper's pads push it.

    Arms follow joint trajectories exactly at the control rate (a kinematic robot); the held object
    moves only through the pusher's contact (`dmg_executor.world.HeldObject`: one-sided, within the
    freedom the holding fingers leave, slip at release, drop when a holding fingertip leaves the
    surface). The truth (`H_T_mesh`, `held`, `grasp()`) is for tests and benchmarks only.

    Attributes:
        arms: the robot model.
        shape: the held object (its true mesh).
        q: the configuration now (full q).
        obj: the object's contact state; obj.H_T_mesh is its pose in the holding tcp.
        H_T_mesh0: that pose at the start: the planner's object frame O is the holding tcp then.
        t: simulated time [s].
    """

    arms: object
    shape: Shape
    q: np.ndarray
    H_T_mesh: np.ndarray
    slip: object = None
    rate: float = 250.0
    holder: str = "right"
    pusher: str = "left"

    def __post_init__(self):
        from dmg_executor.world import HeldObject, SlipModel

        self.q = self.arms.check_q(self.q).copy()
        self.mesh = self.shape.mesh()
        slip = self.slip if self.slip is not None else SlipModel.exact()
        grippers = {}  # the robot's own grippers (the YuMi's: gripper.yaml, HeldObject's default)
        if not self.arms.robot.is_yumi:
            grippers = dict(
                config=self.arms.gripper(self.holder), pusher_config=self.arms.gripper(self.pusher)
            )
        self.obj = HeldObject.from_config(self.mesh, self.H_T_mesh, slip=slip, **grippers)
        self.q = self.arms.with_opening(self.q, self.holder, self.obj.opening)
        self.H_T_mesh0 = self.obj.H_T_mesh.copy()
        self.t = 0.0
        self.log: list[tuple[float, bool, bool]] = []  # (t, in contact, held) per tick

    @property
    def held(self) -> bool:
        """Whether the holding fingers still hold the object (truth)."""
        return self.obj.held

    def joint_positions(self) -> np.ndarray:
        """q now (what /joint_states says)."""
        return self.q.copy()

    def world_T_mesh(self) -> np.ndarray:
        """The object's pose in the world now (truth)."""
        return self.arms.tcp_pose(self.q, self.holder) @ self.obj.H_T_mesh

    def grasp(self):
        """The grasp held now in the planner's object frame (truth; world.grasp_in_object_frame)."""
        from dmg_executor.world import grasp_in_object_frame

        return grasp_in_object_frame(self.H_T_mesh0, self.obj.H_T_mesh, self.obj.opening)

    def tick(self, q: np.ndarray) -> None:
        """One control period: the arms are at q; the object responds to the pusher's pads."""
        self.q = self.arms.check_q(q).copy()
        world_T_H = self.arms.tcp_pose(self.q, self.holder)
        world_T_P = self.arms.tcp_pose(self.q, self.pusher)
        res = self.obj.step(np.linalg.inv(world_T_H) @ world_T_P, self.arms.opening(self.q, self.pusher))
        self.t += 1.0 / self.rate
        self.log.append((self.t, res.in_contact, res.held))

    def run(self, trajectory, should_stop=lambda: False) -> bool:
        """Follow a trajectory (dmg_executor.trajectory) at the control rate; False if stopped on the way."""
        n = int(np.ceil(trajectory.duration * self.rate))
        for k in range(1, n + 1):
            if should_stop():
                return False
            q, _, _ = trajectory.sample(min(k / self.rate, trajectory.duration))
            self.tick(np.asarray(q, float))
        return True

    def set_opening(self, side: str, opening: float, speed: float = 0.02) -> float:
        """Move a gripper's fingers to `opening` [m] at `speed` [m/s per finger]; returns the opening.

        The holding gripper's fingers cannot close past the object (it stops where its pads meet it).
        """
        if side == self.holder:
            opening = max(opening, self.obj.opening)
        target = max(0.0, (opening - self.arms.closed_opening(side)) / 2)  # 0: closed (e.g. Baxter's 18 mm)
        now = self.arms.finger(self.q, side)
        n = max(1, int(np.ceil(abs(target - now) / (speed / self.rate))))
        for k in range(1, n + 1):
            self.tick(self.arms.with_finger(self.q, side, now + (target - now) * k / n))
        return self.arms.opening(self.q, side)

    def hold(self) -> None:
        """Stop where the arms are (a kinematic robot is at rest at once)."""


class TagView:
    """The Kinect's colour camera looking at a PushSim: the object's AprilTag glued where the camera
    sees the object at the start (rgb.place_tag, clear of the robot), and colour images rendered on
    demand (rgb.render_rgb: the robot's links, the true mesh with the tag's texture, image noise)."""

    def __init__(
        self,
        sim: PushSim,
        tag_id: int = 0,
        size: float = 0.03,
        scale: float = 1.0,
        blur: float = 0.0,
        with_tag: bool = True,
        clear_of=(),
    ):
        """Raises TagError when no face the camera sees has room for the tag (with_tag False: the
        object is rendered without one).

        clear_of: grasps (the planner's object frame; the task's desired grasp, say) whose holding
        fingers must not cover the tag either, as a user glues it clear of where the fingers will go.
        """
        from dmg_executor import rgb
        from dmg_executor.tag import Tag

        self.sim, self.blur = sim, float(blur)
        self._last: tuple[tuple[bytes, bytes], np.ndarray] | None = None  # (scene, its radiance)
        self.model, self.collision_model, _ = yd.load_models()
        self.data = self.model.createData()
        self.camera = rgb.color_camera(scale=scale)
        world_T_mesh = sim.world_T_mesh()
        cam = np.linalg.inv(world_T_mesh) @ self.world_T_camera()
        shapes = self.shapes()
        occluders = rgb.robot_occluders(shapes + self._fingers_at(shapes, clear_of), world_T_mesh)
        self.tag = None
        if with_tag:
            mesh_T_tag = rgb.place_tag(
                sim.mesh, cam[:3, 3], size, occluders=occluders, camera_in_mesh=cam[:3, 3]
            )
            self.tag = Tag(int(tag_id), float(size), mesh_T_tag)

    def world_T_camera(self) -> np.ndarray:
        """The colour camera's optical frame in the world now (forward kinematics)."""
        from dmg_executor import rgb

        return rgb.world_T_color(self.model, self.data, self.sim.q)

    def shapes(self):
        return yd.link_shapes(self.model, self.collision_model, self.sim.q, skip_links=yd.CAMERA_LINKS)

    def _fingers_at(self, shapes: list, grasps) -> list:
        """The holding fingers among the robot's shapes (world frame), moved to where they would be at
        each grasp with the object staying where it is now (at the opening held now)."""
        from dmg_executor.push import O_T_tcp

        pads = set(self.sim.arms.finger_pads(self.sim.holder))
        fingers = [s for s in shapes if s.name in pads]
        world_T_H = self.sim.arms.tcp_pose(self.sim.q, self.sim.holder)
        O_T_H = O_T_tcp(self.sim.grasp())
        out = []
        for G in grasps:
            move = world_T_H @ np.linalg.solve(O_T_H, O_T_tcp(G)) @ np.linalg.inv(world_T_H)
            out += [replace(f, world_T_shape=move @ f.world_T_shape) for f in fingers]
        return out

    def image(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """An rgb8 image (H, W, 3) of the scene now, with image noise (and Gaussian blur of `blur` px).

        A scene that has not moved since the last image (the robot and the object where they were)
        is not rendered again: the new image is the last one's radiance with new noise."""
        from dmg_executor import rgb

        world_T_mesh = self.sim.world_T_mesh()
        key = (self.sim.q.tobytes(), world_T_mesh.tobytes())
        if self._last is None or self._last[0] != key:
            objects = [(self.sim.mesh, world_T_mesh, self.tag)]
            camera_T_world = np.linalg.inv(self.world_T_camera())
            self._last = (
                key,
                rgb.radiance(self.camera, camera_T_world, self.shapes(), objects, blur=self.blur),
            )
        return rgb.with_noise(self._last[1], rng)

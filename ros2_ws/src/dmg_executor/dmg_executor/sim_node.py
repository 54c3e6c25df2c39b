"""sim_node: the simulated YuMi behind the topics a real one has under ros2_control.

It runs `PushSim` (a kinematic YuMi holding a YCB stand-in in its right gripper, the object moved only
by the left gripper's pads) in real time at `rate` Hz, and talks as a YuMi ROS 2 driver does:

- subscribes `trajectory_msgs/JointTrajectory` on `/yumi_arms_controller/joint_trajectory` (one
  controller for the 14 arm joints, so the arms move in step) and on
  `/yumi_gripper_r_controller/joint_trajectory`, `/yumi_gripper_l_controller/joint_trajectory` (the
  finger joints `gripper_<s>_joint`, [m] per finger; the mimic finger follows); each is followed as
  joint_trajectory_controller follows it (`follower.JointTrajectoryFollower`); an empty trajectory
  holds;
- publishes `/joint_states` (every joint, driver order), the Kinect depth (`/kinect/depth/image_raw`,
  16UC1 mm, and `/kinect/depth/camera_info`) at `depth_rate` Hz, and the Kinect colour camera's image
  (`/kinect/rgb/image_raw`, rgb8, and `/kinect/rgb/camera_info`) at `rgb_rate` Hz, in which the
  object's AprilTag (36h11, `tag_id`, edge `tag_size` [m], glued at start-up on the flat face of the
  object that the colour camera sees best, `rgb.place_tag`) is rendered with its texture; with no
  room for the tag the image shows the object without one (logged);
- publishes the truth for tests and benchmarks only: `/sim/truth/object_pose` (PoseStamped, the
  object's mesh frame in `gripper_r_tcp`) and `/sim/truth/held` (std_msgs/Bool). Nothing in
  perception, planner or executor subscribes to them.
"""

from __future__ import annotations

import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory

import yumi_description as yd
from dmg_executor.arms import DualArm
from dmg_executor.conversions import pose_to_msg
from dmg_executor.follower import JointTrajectoryFollower, TrajectoryError
from dmg_executor.sim import (
    HOLD_ARMS,
    RGB_FRAME,
    HeldObjectSim,
    PushSim,
    TagView,
    camera_info,
    rgb_image,
    stamp,
)
from dmg_executor.tag import TagError
from dmg_executor.world import SlipModel
from dmg_perception.shapes import pose, ycb_shape

ARMS_TOPIC = "/yumi_arms_controller/joint_trajectory"
GRIPPER_TOPIC = "/yumi_gripper_{s}_controller/joint_trajectory"
TRUTH_POSE, TRUTH_HELD = "/sim/truth/object_pose", "/sim/truth/held"


class SimNode(Node):
    """A PushSim in real time behind ros2_control-style topics."""

    def __init__(self):
        super().__init__("yumi_sim")
        defaults = {
            "object": "hammer",
            "object_xyz": [0.05, 0.0, 0.0],  # the mesh frame in the holding tcp [m] (HeldObjectSim's)
            "object_rpy": [0.0, 0.0, 0.0],
            "rate": 250.0,
            "joint_state_rate": 100.0,
            "depth_rate": 2.0,
            "rgb_rate": 1.0,
            "rgb_scale": 1.0,  # 1: 1920 x 1080; 0.5 halves it (a 3 cm tag is then too small for a good pose)
            "tag_id": 0,
            "tag_size": 0.03,
            "exact": False,
            "slip_share_min": SlipModel.share_min,
            "slip_share_max": SlipModel.share_max,
            "slip_turn_std_deg": float(np.degrees(SlipModel.turn_std)),
            "slip_noise_std_mm": 1000 * SlipModel.noise_std_m,
            "slip_noise_std_deg": float(np.degrees(SlipModel.noise_std_rad)),
            "seed": 0,
        }
        for k, v in defaults.items():
            self.declare_parameter(k, v)
        g = lambda k: self.get_parameter(k).value  # noqa: E731
        self.sim = self._make_sim(g)
        self.render = HeldObjectSim(shape=self.sim.shape, tcp_T_object=self.sim.obj.H_T_mesh)
        self.rng = np.random.default_rng(int(g("seed")))
        names = [n for s in yd.SIDES for n in yd.ARM_JOINTS[s]]
        m = self.sim.arms.model
        self.arm_idx = [m.idx_qs[m.getJointId(n)] for n in names]
        self.arms = JointTrajectoryFollower(names, self.sim.q[self.arm_idx])
        self.grippers = {
            s: JointTrajectoryFollower([yd.GRIPPER_JOINTS[s][0]], [self.sim.arms.finger(self.sim.q, s)])
            for s in yd.SIDES
        }
        self.create_subscription(JointTrajectory, ARMS_TOPIC, self.on_arms, 10)
        for s in yd.SIDES:
            self.create_subscription(
                JointTrajectory, GRIPPER_TOPIC.format(s=s[0]), lambda msg, s=s: self.on_gripper(s, msg), 10
            )
        self.pub_js = self.create_publisher(JointState, "/joint_states", 10)
        self.pub_depth = self.create_publisher(Image, "/kinect/depth/image_raw", 2)
        self.pub_info = self.create_publisher(CameraInfo, "/kinect/depth/camera_info", 2)
        self.pub_pose = self.create_publisher(PoseStamped, TRUTH_POSE, 10)
        self.pub_held = self.create_publisher(Bool, TRUTH_HELD, 10)
        self.t0 = time.monotonic()
        self.create_timer(1.0 / float(g("rate")), self.on_tick)
        self.create_timer(1.0 / float(g("joint_state_rate")), self.publish_state)
        if float(g("depth_rate")) > 0:
            self.create_timer(1.0 / float(g("depth_rate")), self.publish_depth)
        if float(g("rgb_rate")) > 0:
            self.pub_rgb = self.create_publisher(Image, "/kinect/rgb/image_raw", 2)
            self.pub_rgb_info = self.create_publisher(CameraInfo, "/kinect/rgb/camera_info", 2)
            size, scale = float(g("tag_size")), float(g("rgb_scale"))
            try:
                self.view = TagView(self.sim, int(g("tag_id")), size, scale)
            except TagError as e:
                self.get_logger().warning(f"no AprilTag on the object: {e}")
                self.view = TagView(self.sim, int(g("tag_id")), size, scale, with_tag=False)
            self.create_timer(1.0 / float(g("rgb_rate")), self.publish_rgb)
        self.get_logger().info(f"simulating the YuMi holding {g('object')} ({self.sim.obj})")

    def _make_sim(self, g) -> PushSim:
        arms = DualArm.from_config()
        slip = SlipModel.exact(int(g("seed"))) if g("exact") else SlipModel(
            share_min=float(g("slip_share_min")), share_max=float(g("slip_share_max")),
            turn_std=np.radians(float(g("slip_turn_std_deg"))), noise_std_m=float(g("slip_noise_std_mm")) / 1000,
            noise_std_rad=np.radians(float(g("slip_noise_std_deg"))), seed=int(g("seed")),
        )  # fmt: skip
        from scipy.spatial.transform import Rotation

        H_T_mesh = pose(tuple(g("object_xyz")))
        H_T_mesh[:3, :3] = Rotation.from_euler("xyz", list(g("object_rpy"))).as_matrix()
        q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
        return PushSim(arms, ycb_shape(str(g("object"))), q0, H_T_mesh, slip=slip)

    def now(self) -> float:
        return time.monotonic() - self.t0

    def on_arms(self, msg: JointTrajectory) -> None:
        self._follow(self.arms, msg, "arms")

    def on_gripper(self, side: str, msg: JointTrajectory) -> None:
        self._follow(self.grippers[side], msg, f"gripper {side}")

    def _follow(self, follower: JointTrajectoryFollower, msg: JointTrajectory, what: str) -> None:
        """Start following msg; a malformed one is refused with a warning and the joints hold."""
        try:
            if not msg.points:
                follower.hold(self.now())
                return
            times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
            has_v = all(len(p.velocities) == len(msg.joint_names) for p in msg.points)
            follower.set_trajectory(
                self.now(), list(msg.joint_names), times, [list(p.positions) for p in msg.points],
                [list(p.velocities) for p in msg.points] if has_v else None,
            )  # fmt: skip
        except (TrajectoryError, ValueError) as e:
            self.get_logger().warning(f"{what}: trajectory refused: {e}")

    def on_tick(self) -> None:
        """One control period: the joints where the controllers put them, then the object's physics."""
        t = self.now()
        q = self.sim.q.copy()
        q[self.arm_idx] = self.arms.sample(t)[0]
        for s, f in self.grippers.items():
            travel = float(np.clip(f.sample(t)[0][0], 0.0, 0.025))
            if s == self.sim.holder:
                travel = max(travel, self.sim.obj.opening / 2)  # fingers stop on the object
            q = self.sim.arms.with_finger(q, s, travel)
        self.sim.tick(q)

    def publish_state(self) -> None:
        t_ns = time.time_ns()
        self.render.q = self.sim.q
        self.pub_js.publish(self.render.joint_state(t_ns))
        tcp = yd.GRIPPER_FRAMES[self.sim.holder]["tcp"]
        self.pub_pose.publish(pose_to_msg(self.sim.obj.H_T_mesh, tcp, stamp(t_ns)))
        self.pub_held.publish(Bool(data=bool(self.sim.held)))

    def publish_depth(self) -> None:
        t_ns = time.time_ns()
        r = self.render
        r.follow(self.sim)
        self.pub_info.publish(r.camera_info(t_ns))
        self.pub_depth.publish(r.depth_image(t_ns, self.rng))

    def publish_rgb(self) -> None:
        t_ns = time.time_ns()
        msg = rgb_image(self.view.image(self.rng), RGB_FRAME, t_ns)
        self.pub_rgb_info.publish(camera_info(self.view.camera, RGB_FRAME, t_ns))
        self.pub_rgb.publish(msg)


def main(args=None):
    rclpy.init(args=args)
    node = SimNode()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()

"""sim_node: the simulated YuMi behind the topics a real one has under ros2_control.

It runs `PushSim` (a kinematic YuMi holding a YCB stand-in in its right gripper, the object moved only
by the left gripper's pads) at `rate` Hz of its own clock, and talks as a YuMi ROS 2 driver does.

Its clock is the simulation's, as Gazebo's is: every step advances it by 1 / `rate` s and it is
published on `/clock` (rosgraph_msgs/Clock, every WAKE_S of the wall clock; it starts at the wall
clock's time when the node starts).
Every stamp is that clock's, and the images and joint states come every so many steps, rendered in
the step they are stamped with. The clock keeps up with `real_time_factor` times the wall clock when
the CPU allows (steps run back to back to catch up, at most `max_lag_s` behind) and otherwise runs
slower, so a loaded machine slows the robot down instead of making it jump: the arms and the object
move the same. The trajectory topics are read in a thread of their own, so a command (a hold, say)
takes effect at the step it arrives in, rendering or not. Nodes that wait on the robot's motion
(executor_node) run with `use_sim_time`.
The topics:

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

import sys
import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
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
WAKE_S = 0.02  # the node wakes this often and runs the steps due [s] (an rclpy timer per step costs more than the step)


class SimNode(Node):
    """A PushSim in real time behind ros2_control-style topics."""

    def __init__(self):
        super().__init__("yumi_sim")
        defaults = {
            "object": "hammer",
            "object_xyz": [0.05, 0.0, 0.0],  # the mesh frame in the holding tcp [m] (HeldObjectSim's)
            "object_rpy": [0.0, 0.0, 0.0],
            "rate": 250.0,
            "real_time_factor": 1.0,  # the clock's pace against the wall clock's, at most
            "max_lag_s": 0.5,  # behind the wall clock by more, the clock gives up catching up [s]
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
        self._lock = threading.Lock()  # the followers and the step count: commands vs steps
        commands = MutuallyExclusiveCallbackGroup()
        self.create_subscription(JointTrajectory, ARMS_TOPIC, self.on_arms, 10, callback_group=commands)
        for s in yd.SIDES:
            self.create_subscription(
                JointTrajectory, GRIPPER_TOPIC.format(s=s[0]), lambda msg, s=s: self.on_gripper(s, msg), 10,
                callback_group=commands,
            )  # fmt: skip
        self.pub_js = self.create_publisher(JointState, "/joint_states", 10)
        self.pub_depth = self.create_publisher(Image, "/kinect/depth/image_raw", 2)
        self.pub_info = self.create_publisher(CameraInfo, "/kinect/depth/camera_info", 2)
        self.pub_pose = self.create_publisher(PoseStamped, TRUTH_POSE, 10)
        self.pub_held = self.create_publisher(Bool, TRUTH_HELD, 10)
        self.pub_clock = self.create_publisher(Clock, "/clock", 10)
        rate, factor, lag = float(g("rate")), float(g("real_time_factor")), float(g("max_lag_s"))
        if not (np.isfinite(rate) and rate > 0 and np.isfinite(factor) and factor > 0):
            raise ValueError(f"rate ({rate}) and real_time_factor ({factor}) must be positive")
        if not (np.isfinite(lag) and lag >= 0):
            raise ValueError(f"max_lag_s ({lag}) must be 0 or more")
        self.dt_ns, self.steps = int(round(1e9 / rate)), 0
        self.t0_ns = time.time_ns()  # the clock at step 0
        self.pace = factor * rate  # steps per wall second, at most
        self.max_lag = max(1, int(lag * rate))  # [steps]
        self.wall0, self.steps0 = time.monotonic(), 0  # where the pace is counted from
        self.per_step = {  # publisher: its messages per step (its rate / rate; 0: never)
            self.publish_state: float(g("joint_state_rate")) / rate,
            self.publish_depth: max(0.0, float(g("depth_rate"))) / rate,
            self.publish_rgb: max(0.0, float(g("rgb_rate"))) / rate,
        }
        if self.per_step[self.publish_rgb] > 0:
            self.pub_rgb = self.create_publisher(Image, "/kinect/rgb/image_raw", 2)
            self.pub_rgb_info = self.create_publisher(CameraInfo, "/kinect/rgb/camera_info", 2)
            size, scale = float(g("tag_size")), float(g("rgb_scale"))
            try:
                self.view = TagView(self.sim, int(g("tag_id")), size, scale)
            except TagError as e:
                self.get_logger().warning(f"no AprilTag on the object: {e}")
                self.view = TagView(self.sim, int(g("tag_id")), size, scale, with_tag=False)
        self.create_timer(max(1.0 / rate, WAKE_S), self.on_timer)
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
        """The simulation's time since step 0 [s]."""
        return self.steps * self.dt_ns * 1e-9

    def t_ns(self) -> int:
        """The clock [ns]: what /clock says and every message is stamped with."""
        return self.t0_ns + self.steps * self.dt_ns

    def on_arms(self, msg: JointTrajectory) -> None:
        self._follow(self.arms, msg, "arms")

    def on_gripper(self, side: str, msg: JointTrajectory) -> None:
        self._follow(self.grippers[side], msg, f"gripper {side}")

    def _follow(self, follower: JointTrajectoryFollower, msg: JointTrajectory, what: str) -> None:
        """Start following msg from this step; a malformed one is refused with a warning and the joints hold."""
        try:
            if not msg.points:
                with self._lock:
                    follower.hold(self.now())
                return
            times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
            has_v = all(len(p.velocities) == len(msg.joint_names) for p in msg.points)
            with self._lock:
                follower.set_trajectory(
                    self.now(), list(msg.joint_names), times, [list(p.positions) for p in msg.points],
                    [list(p.velocities) for p in msg.points] if has_v else None,
                )  # fmt: skip
        except (TrajectoryError, ValueError) as e:
            self.get_logger().warning(f"{what}: trajectory refused: {e}")

    def on_timer(self) -> None:
        """The steps the wall clock allows since the last call (none while ahead, at most max_lag)."""
        due = self.steps0 + int((time.monotonic() - self.wall0) * self.pace)
        if due - self.steps > self.max_lag:  # fallen behind: the clock runs slower from here
            self.wall0, self.steps0 = time.monotonic(), self.steps
            due = self.steps + 1
        try:
            if due > self.steps:
                for _ in range(due - self.steps):
                    self.step()
                self.pub_clock.publish(Clock(clock=stamp(self.t_ns())))
        except Exception:
            if self.context.ok():
                raise
            # Ctrl-C: rclpy shuts the context down (the publishers with it) before the spin ends

    def step(self) -> None:
        """One control period: the joints where the controllers put them, the object's physics, the
        clock one period on, and the messages due at this step (/clock goes out after the steps of a
        wake-up: 250 Hz of /clock would cost every node on it a quarter of a core)."""
        with self._lock:
            self.steps += 1
            q = self.commanded()
        self.sim.tick(q)
        t_ns = self.t_ns()
        for publish, per_step in self.per_step.items():
            if int(self.steps * per_step) > int((self.steps - 1) * per_step):
                publish(t_ns)

    def commanded(self) -> np.ndarray:
        """The joints where the controllers put them at this step (the holder's fingers stop on the object)."""
        t = self.now()
        q = self.sim.q.copy()
        q[self.arm_idx] = self.arms.sample(t)[0]
        for s, f in self.grippers.items():
            travel = float(np.clip(f.sample(t)[0][0], 0.0, 0.025))
            if s == self.sim.holder:
                travel = max(travel, self.sim.obj.opening / 2)  # fingers stop on the object
            q = self.sim.arms.with_finger(q, s, travel)
        return q

    def publish_state(self, t_ns: int) -> None:
        self.render.q = self.sim.q
        self.pub_js.publish(self.render.joint_state(t_ns))
        tcp = yd.GRIPPER_FRAMES[self.sim.holder]["tcp"]
        self.pub_pose.publish(pose_to_msg(self.sim.obj.H_T_mesh, tcp, stamp(t_ns)))
        self.pub_held.publish(Bool(data=bool(self.sim.held)))

    def publish_depth(self, t_ns: int) -> None:
        r = self.render
        r.follow(self.sim)
        self.pub_info.publish(r.camera_info(t_ns))
        self.pub_depth.publish(r.depth_image(t_ns, self.rng))

    def publish_rgb(self, t_ns: int) -> None:
        msg = rgb_image(self.view.image(self.rng), RGB_FRAME, t_ns)
        self.pub_rgb_info.publish(camera_info(self.view.camera, RGB_FRAME, t_ns))
        self.pub_rgb.publish(msg)


def main(args=None):
    rclpy.init(args=args)
    try:
        node = SimNode()
    except ValueError as e:  # a bad parameter: said, not a traceback
        print(f"sim_node: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        raise SystemExit(2) from None
    try:
        rclpy.spin(node, executor=MultiThreadedExecutor(num_threads=2))  # steps; commands
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()

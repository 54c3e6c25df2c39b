"""executor_node: serves the ExecutePlan action on ~/execute, driving a YuMi behind ros2_control.

A thin rclpy adapter over dmg_executor.executor and dmg_executor.feedback. It listens to
`/joint_states`, sends each phase's trajectory to `/yumi_arms_controller/joint_trajectory` (one
controller for the 14 arm joints) and the pusher's fingers to
`/yumi_gripper_<s>_controller/joint_trajectory`, as it would to a real YuMi.

A goal is checked before anything moves: motions present and well formed, a cloud, an object id the
planner knows (ManageGraphs LIST), joint states received, and an initial grasp that is the grasp the
holder has now (the identity grasp of a fresh object frame with the gripper's opening, or where the
previous goal on that object ended). Then every push is planned (IK, collisions, time
parametrisation): a failure aborts with the motion and phase, nothing having moved.

Closed loop (`closed_loop`, on by default): the object's AprilTag (`tag_id`, `tag_size`, 36h11; its
corners refined by `tag_refine`: "edges", line fits to the black square's edges, or "photometric",
the tag's bitmap fitted to the image) in the colour images (`rgb_topic` + its camera_info) anchors the object frame at the start and, after
every motion, measures the grasp reached (feedback.TagGrasp); a motion that ends off its planned
grasp is followed by a new plan from the measured grasp through the planner service (`plan_service`:
the stored graph is reused, no cloud sent), and a last corrective plan runs while the end is off the
desired grasp (feedback.LoopSettings: `replan_tol_m`, `replan_tol_pct`, `goal_tol_m`,
`goal_tol_pct`, `max_replans`, `max_corrections`; a measurement more than `outlier_m` off the
planned grasp is looked at again in a new image, `sense_tries` times in all, and not believed if
none comes closer or agrees with another within `agree_m`; a new plan whose pushes the arms cannot make is asked again with the desired
grasp at the depth held now, within `keep_depth_m`, then on the line an earlier slide ran along,
within `keep_line_m`; a plan of more than `short_plan` motions is taken only when none of these is
shorter, and a last corrective plan that long only from a grasp off by more than `long_correction_m` or
`long_correction_pct` (then up to `long_correction` motions); with `push_on` a translation measured short while the pusher is still on the object is
pushed on by what it lacks). Each detection is published on `~/tag_pose`
(PoseStamped in the camera's frame, as apriltag_ros gives the tag pose). A tag not seen with the
pusher parked is looked for with the pusher parked elsewhere (`park_turn`), then with the holder's
hand turned towards the camera and back (`show_turn`), then with the object carried out from behind the
pusher arm and back (`show_shift`). Without a tag in view the motions count as
planned (open loop), and the result says so.

Time is the node's clock: with the simulated robot, run it with `use_sim_time` (sim_node's /clock),
so that phases, gripper moves and image waits take the robot's time, however slowly a loaded machine
runs the sim. A clock that stands still for `clock_stall_s` wall seconds with nothing publishing
/clock (no sim) ends the goal with an error; while a node publishes it (a sim starved of the CPU
by a completion on a loaded machine) the wait goes on, up to CLOCK_STALL_PUBLISHED times as long. A colour image counts as taken after the arms came to rest by its stamp.

Parameters are checked at the start (a bad one stops it with the reason and exit code 2) and on
every change (refused with the reason; the topics, services and arms are read only).

Feedback comes at every phase and after every measurement ("measure"). Cancel stops both arms where
they are (an empty trajectory: the controllers hold) and reports what was done. A second goal while
one runs is aborted with a message saying so.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

import yumi_description as yd
from dmg_executor import rgb
from dmg_executor.conversions import grasp_from_msg, grasp_to_msg, motions_from_msgs, pose_to_msg
from dmg_executor.exceptions import ExecutorError, TagNotVisible
from dmg_executor.executor import Executor, PhasePlan
from dmg_executor.feedback import LoopSettings, MotionReport, TagGrasp, run_closed_loop, view_in_object_frame
from dmg_executor.tag import DEFAULT_REFINE, FAMILIES, REFINEMENTS
from dmg_msgs.action import ExecutePlan
from dmg_msgs.srv import ManageGraphs, PlanInHand
from dmg_perception.camera import Camera
from dmg_planner.exceptions import PlannerError
from dmg_planner.geometry import err_o_percent, err_p
from dmg_planner.grasp import Grasp
from dmg_planner.pointcloud2 import arrays_to_msg, msg_to_arrays, msg_to_cloud

T = TypeVar("T")
ARMS_TOPIC = "/yumi_arms_controller/joint_trajectory"
GRIPPER_TOPIC = "/yumi_gripper_{s}_controller/joint_trajectory"
SEND_RATE = 50.0  # trajectory points per second sent to the controller
CLOCK_STALL_PUBLISHED = 4  # with a /clock publisher, a stall ends a goal after this many clock_stall_s


LOOP = (  # the parameters that are feedback.LoopSettings' (defaults its own; it checks them)
    "replan_tol_m", "replan_tol_pct", "goal_tol_m", "goal_tol_pct", "max_replans", "max_corrections",
    "outlier_m", "sense_tries", "agree_m", "keep_depth_m", "keep_line_m", "short_plan", "park_turn", "show_turn",
    "show_shift", "push_on", "long_correction_m", "long_correction_pct", "long_correction",
)  # fmt: skip
DEFAULTS = {
    "holder": "right", "pusher": "left", "planner_graphs_service": "/dmg_planner/manage_graphs",
    "grasp_tol_m": 0.005, "grasp_tol_deg": 5.0, "success_err_p_m": 0.01, "success_err_o_pct": 10.0,
    "joint_tol": 0.02, "settle_s": 3.0, "joint_state_wait_s": 10.0, "clock_stall_s": 5.0,
    "closed_loop": True, "tag_id": 0, "tag_size": 0.03, "tag_family": "36h11", "tag_refine": DEFAULT_REFINE,
    "rgb_topic": "/kinect/rgb/image_raw", "rgb_info_topic": "/kinect/rgb/camera_info",
    "image_wait_s": 3.0, "plan_service": "/dmg_planner/plan", "replan_timeout_s": 20.0,
    **{k: getattr(LoopSettings, k) for k in LOOP},
    "update_from_views": False, "view_topic": "/perception/completed_cloud", "view_wait_s": 5.0,
}  # fmt: skip
# read once, at the start (the executor's arms, the subscriptions and clients)
READ_ONLY = {
    "holder", "pusher", "planner_graphs_service", "rgb_topic", "rgb_info_topic", "plan_service",
    "update_from_views", "view_topic",
}  # fmt: skip
# times [s] and tolerances that must be positive (finite); settle_s may be 0
POSITIVE = (
    "grasp_tol_m", "grasp_tol_deg", "success_err_p_m", "success_err_o_pct", "joint_tol", "joint_state_wait_s",
    "clock_stall_s", "tag_size", "image_wait_s", "replan_timeout_s", "view_wait_s",
)  # fmt: skip


def check_parameters(values: dict) -> LoopSettings:
    """The closed loop's settings from the node's parameters, every one checked first: ValueError
    naming the first that has the wrong type or is out of range (a NaN clock_stall_s would never end
    a stalled goal, a negative one would end every wait at once)."""
    for k, default in DEFAULTS.items():
        v = values[k]
        if isinstance(default, bool | str):
            ok = type(v) is type(default)
        elif isinstance(default, int):
            ok = isinstance(v, int) and not isinstance(v, bool)
        else:
            ok = isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))
        if not ok:
            raise ValueError(f"{k}={v!r}: a finite {type(default).__name__} is expected")
    for k in POSITIVE:
        if not values[k] > 0:
            raise ValueError(f"{k}={values[k]!r} must be positive")
    if values["settle_s"] < 0:
        raise ValueError(f"settle_s={values['settle_s']!r} must be 0 or more")
    if values["tag_id"] < 0:
        raise ValueError(f"tag_id={values['tag_id']!r} must be 0 or more")
    if values["tag_family"] not in FAMILIES:
        raise ValueError(f"tag_family={values['tag_family']!r} is none of {', '.join(FAMILIES)}")
    if values["tag_refine"] not in REFINEMENTS:
        raise ValueError(f"tag_refine={values['tag_refine']!r} is none of {', '.join(REFINEMENTS)}")
    sides = (values["holder"], values["pusher"])
    if not set(sides) <= set(yd.SIDES) or sides[0] == sides[1]:
        raise ValueError(f"holder and pusher must be {' and '.join(yd.SIDES)}, one each; got {sides}")
    try:
        return LoopSettings(**{k: values[k] for k in LOOP})
    except ExecutorError as e:
        raise ValueError(str(e)) from None


class ExecutorNode(Node):
    """Executes plans of in-hand motions with both arms."""

    def __init__(self, **node_kwargs):
        super().__init__("dmg_executor", **node_kwargs)  # (node_kwargs: e.g. a test's context)
        any_type = ParameterDescriptor(
            dynamic_typing=True
        )  # 5 for 5.0: check_parameters says what is allowed
        for k, v in DEFAULTS.items():
            self.declare_parameter(k, v, any_type)
        self.p = lambda k: self.get_parameter(k).value  # noqa: E731
        check_parameters({k: self.p(k) for k in DEFAULTS})  # ValueError: main() says why
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.core = Executor.from_config(holder=self.p("holder"), pusher=self.p("pusher"))
        self._fk_data = self.core.arms.model.createData()
        self.arm_names = [n for s in yd.SIDES for n in yd.ARM_JOINTS[s]]
        self._q: np.ndarray | None = None
        self._q_lock = threading.Lock()
        self._busy = threading.Lock()
        self.grasps: dict[str, Grasp] = {}  # where each object's last goal left the grasp
        self.views_sent = 0  # new views sent with replans (update_from_views)
        sensors, actions = MutuallyExclusiveCallbackGroup(), ReentrantCallbackGroup()
        self.create_subscription(
            JointState, "/joint_states", self.on_joint_states, 10, callback_group=sensors
        )
        self.pub_arms = self.create_publisher(JointTrajectory, ARMS_TOPIC, 10)
        self.pub_grip = {
            s: self.create_publisher(JointTrajectory, GRIPPER_TOPIC.format(s=s[0]), 10) for s in yd.SIDES
        }
        self.graphs = self.create_client(
            ManageGraphs, self.p("planner_graphs_service"), callback_group=actions
        )
        self.planner = self.create_client(PlanInHand, self.p("plan_service"), callback_group=actions)
        self._image: tuple[float, np.ndarray, str] | None = None  # (its stamp [s], rgb, frame)
        self._camera: Camera | None = None
        self.create_subscription(Image, self.p("rgb_topic"), self.on_image, 2, callback_group=sensors)
        self.create_subscription(
            CameraInfo, self.p("rgb_info_topic"), self.on_camera_info, 2, callback_group=sensors
        )
        self._view: tuple[float, PointCloud2] | None = None  # (its stamp [s], perception's newest Po)
        if self.p("update_from_views"):
            self.create_subscription(
                PointCloud2, self.p("view_topic"), self.on_view, 2, callback_group=sensors
            )
        self.pub_tag = self.create_publisher(PoseStamped, "~/tag_pose", 10)
        self.server = ActionServer(
            self, ExecutePlan, "~/execute", execute_callback=self.execute, goal_callback=self.on_goal,
            cancel_callback=lambda h: CancelResponse.ACCEPT, callback_group=actions,
        )  # fmt: skip

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """Refuse a change check_parameters would refuse, and changes of the read-only parameters."""
        changed = {p.name: p.value for p in parameters}
        fixed = sorted(set(changed) & READ_ONLY)
        if fixed:
            return SetParametersResult(
                successful=False, reason=f"parameter(s) {fixed} are read only once the node runs"
            )
        try:
            check_parameters({k: self.p(k) for k in DEFAULTS} | changed)
        except ValueError as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    # ---------- state ----------

    def on_joint_states(self, msg: JointState) -> None:
        model = self.core.arms.model
        missing = [
            n for s in yd.SIDES for n in (*yd.ARM_JOINTS[s], yd.GRIPPER_JOINTS[s][0]) if n not in msg.name
        ]
        if missing:
            self.get_logger().warning(f"joint_states without {missing} ignored", throttle_duration_sec=5.0)
            return
        try:
            q = yd.configuration_from_joint_positions(model, list(msg.name), list(msg.position))
        except (yd.YumiDescriptionError, ValueError) as e:
            self.get_logger().warning(f"joint_states ignored: {e}", throttle_duration_sec=5.0)
            return
        with self._q_lock:
            self._q = q

    def q(self) -> np.ndarray | None:
        with self._q_lock:
            return None if self._q is None else self._q.copy()

    def on_camera_info(self, msg: CameraInfo) -> None:
        k = list(msg.k)
        roi = msg.roi
        if msg.width > 0 and msg.height > 0 and k[0] > 0 and k[4] > 0 and all(np.isfinite(k)):
            if roi.width > 0 and roi.height > 0:  # the images are that window of the full camera
                self._camera = Camera(
                    int(roi.width), int(roi.height), k[0], k[4], k[2] - roi.x_offset, k[5] - roi.y_offset
                )
            else:
                self._camera = Camera(int(msg.width), int(msg.height), k[0], k[4], k[2], k[5])
        else:
            self.get_logger().warning(
                "colour camera_info without intrinsics ignored", throttle_duration_sec=5.0
            )

    def on_image(self, msg: Image) -> None:
        channels = {"rgb8": 3, "bgr8": 3, "mono8": 1}.get(msg.encoding)
        if (
            channels is None
            or len(msg.data) != msg.height * msg.width * channels
            or msg.step != msg.width * channels
        ):
            self.get_logger().warning(
                f"colour image ignored: encoding {msg.encoding!r}, {msg.width} x {msg.height}, "
                f"{len(msg.data)} bytes (rgb8, bgr8 or mono8, unpadded)", throttle_duration_sec=5.0,
            )  # fmt: skip
            return
        image = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, channels)
        image = {"rgb8": image, "bgr8": image[..., ::-1], "mono8": np.repeat(image, 3, axis=2)}[msg.encoding]
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        with self._q_lock:
            self._image = (stamp, np.ascontiguousarray(image), msg.header.frame_id)

    def on_view(self, msg: PointCloud2) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        with self._q_lock:
            self._view = (stamp, msg)

    def _new_view(self, G: Grasp, since: float) -> PointCloud2 | None:
        """Perception's first completed cloud of a depth frame taken at or after `since` [s, ROS time],
        moved into the object frame with the grasp G measured now; None when none comes within
        view_wait_s (or it cannot be read)."""

        def fresh() -> PointCloud2 | None:
            with self._q_lock:
                view = self._view
            return view[1] if view is not None and view[0] >= since else None

        msg = self._wait_for(fresh, float(self.p("view_wait_s")), 0.05)
        if msg is None:
            return None
        try:
            P, N, f = msg_to_arrays(msg)
        except PlannerError as e:
            self.get_logger().warning(f"a new view ignored: {e}")
            return None
        P_O, N_O = view_in_object_frame(P, N, G)
        return arrays_to_msg(P_O, N_O, f, frame_id="object")

    def now(self) -> float:
        """The node's clock [s] (ROS time: sim_node's /clock under use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _wait_for(self, read: Callable[[], T | None], wait_s: float, period: float) -> T | None:
        """read()'s first value that is not None within wait_s [s] of the node's clock, polled every
        period [wall s]; else None. ExecutorError if the clock stands still for clock_stall_s wall s."""
        last, last_wall = self.now(), time.monotonic()
        deadline = last + wait_s
        while True:
            got = read()
            if got is not None:
                return got
            now = self.now()
            if now >= deadline:
                return None
            if now != last:
                last, last_wall = now, time.monotonic()
            elif (stalled := time.monotonic() - last_wall) > (limit := float(self.p("clock_stall_s"))):
                publishers = self.count_publishers("/clock")
                if publishers == 0:
                    raise ExecutorError(
                        f"the clock stood still for {limit:g} s: use_sim_time is on "
                        "but nothing publishes /clock (is sim_node running?)"
                    )
                if stalled > CLOCK_STALL_PUBLISHED * limit:  # a sim that is there but does not step
                    raise ExecutorError(
                        f"the clock stood still for {stalled:.0f} s although {publishers} node(s) "
                        "publish /clock: the sim is not stepping"
                    )
            time.sleep(period)

    # ---------- the action ----------

    def on_goal(self, goal) -> GoalResponse:
        """Every goal is accepted (execute() checks it and says why it cannot run); logged."""
        self.get_logger().info(f"goal received: {len(goal.motions)} motions on {goal.object_id!r}")
        return GoalResponse.ACCEPT

    def execute(self, handle):
        """Check the goal, plan every push, run the phases; the result says what was done."""
        result = ExecutePlan.Result()
        if not self._busy.acquire(blocking=False):
            result.message = "busy: another plan is being executed; send this goal when it has finished"
            handle.abort()
            return result
        try:
            result = self._execute(handle, result)
        except (ExecutorError, PlannerError, ValueError) as e:
            result.success, result.message = False, str(e)
            handle.abort()
        finally:
            self._busy.release()
        self.get_logger().info(f"goal done: success {result.success}: {result.message}")
        return result

    def _execute(self, handle, result):
        goal = handle.request
        motions, Gi, Gd, cloud, q0 = self._checked(goal)
        self._feedback(handle, 0, len(motions), "plan", Gi, Gd)
        eye, why_open = self._anchor(q0)
        known = {"G": Gi}

        def on_phase(index: int, total: int, ph: PhasePlan) -> None:
            self._feedback(handle, index, total, ph.phase.value, known["G"], Gd)

        def on_motion(r: MotionReport) -> None:
            known["G"] = r.measured or r.planned
            if r.measured is not None:  # (no tag in view: nothing was measured, the next phase says so)
                self._feedback(handle, r.index, r.index + 1, "measure", known["G"], Gd)

        def sense() -> Grasp:
            if eye is None:
                raise TagNotVisible(int(self.p("tag_id")), str(self.p("tag_family")), ())
            return self._measure(eye)

        self.views_sent = 0
        settings = check_parameters({k: self.p(k) for k in DEFAULTS})
        loop = run_closed_loop(
            self.core, _RosRobot(self), motions, Gi, Gd, cloud, sense,
            lambda G, D: self._replan(goal, G, D), settings, on_phase, on_motion,
            should_stop=lambda: handle.is_cancel_requested,
        )  # fmt: skip
        reached = loop.reached
        self.grasps[goal.object_id] = reached
        result.reached_grasp, result.motions_done = grasp_to_msg(reached), loop.motions_done
        result.measured = bool(loop.measured)
        result.replans, result.corrections = loop.replans, loop.corrections
        result.err_p = err_p(reached.g1, reached.g2, Gd.g1, Gd.g2)
        result.err_o_percent = err_o_percent(reached.q_wxyz, Gd.q_wxyz)
        if loop.stopped:
            result.message = f"cancelled after {loop.motions_done} motions; both arms stopped"
            handle.canceled()
            return result
        ok = result.err_p <= self.p("success_err_p_m") and result.err_o_percent <= self.p("success_err_o_pct")
        result.success = loop.motions_done >= len(motions) and ok and loop.left == 0
        result.message = loop.message + (f" (open loop: {why_open})" if why_open else "")
        if self.p("update_from_views"):
            result.message += f" [{self.views_sent} new views sent with the replans]"
        handle.succeed()
        return result

    def _anchor(self, q0: np.ndarray) -> tuple[TagGrasp | None, str]:
        """The tag anchored at the initial grasp, or (None, why the loop stays open)."""
        if not self.p("closed_loop"):
            return None, "closed_loop is off"
        try:
            image, frame, q = self._fresh_image(self.now())
            camera = self._camera
            eye = TagGrasp(
                self.core, camera, lambda q: rgb.world_T_color(self.core.arms.model, self._fk_data, q),
                int(self.p("tag_id")), float(self.p("tag_size")), str(self.p("tag_family")),
                refine=str(self.p("tag_refine")),
            )  # fmt: skip
            eye.anchor(image, q)
        except ExecutorError as e:
            return None, str(e)
        self._publish_tag(eye, frame)
        return eye, ""

    def _fresh_image(self, after: float) -> tuple[np.ndarray, str, np.ndarray]:
        """(rgb image, its frame, q) of the first colour image stamped after `after` [s, the node's clock]."""
        wait = float(self.p("image_wait_s"))

        def fresh() -> tuple[float, np.ndarray, str] | None:
            with self._q_lock:
                got = self._image
            return got if got is not None and got[0] > after and self._camera is not None else None

        got = self._wait_for(fresh, wait, 0.02)
        if got is not None:
            return got[1], got[2], self.q()
        if self._image is None:
            missing = f"no colour image received on {self.p('rgb_topic')}"
        elif self._camera is None:
            missing = f"no camera_info received on {self.p('rgb_info_topic')}"
        else:
            missing = f"no new colour image on {self.p('rgb_topic')} within image_wait_s = {wait:g} s"
        raise TagNotVisible(int(self.p("tag_id")), str(self.p("tag_family")), no_image=missing)

    def _measure(self, eye: TagGrasp) -> Grasp:
        """The grasp measured in the first image taken after the arms came to rest."""
        image, frame, q = self._fresh_image(self.now())
        G = eye.measure(image, q)
        self._publish_tag(eye, frame)
        return G

    def _publish_tag(self, eye: TagGrasp, frame: str) -> None:
        self.pub_tag.publish(pose_to_msg(eye.last.camera_T_tag, frame, self.get_clock().now().to_msg()))

    def _replan(self, goal, G: Grasp, Gd: Grasp):
        """Motions from G to Gd on the planner's stored graph of the goal's object, with the criterion
        and parameter overrides the goal's plan was made with and held_start (G is held: a measured
        grasp the cloud puts in collision is not refused), no cloud sent, unless update_from_views
        sends a new view for the planner to update the graph with."""
        if not self.planner.wait_for_service(timeout_sec=10.0):
            raise ExecutorError(f"the planner's {self.p('plan_service')} service is not available")
        request = PlanInHand.Request(object_id=goal.object_id, criterion=goal.criterion)
        names, values = list(goal.parameter_names), list(goal.parameter_values)
        if "held_start" not in names:  # G is held now: the planner trusts the arm where its cloud does not
            names, values = [*names, "held_start"], [*values, 1.0]
        request.parameter_names, request.parameter_values = names, values
        request.initial_grasp, request.desired_grasp = grasp_to_msg(G), grasp_to_msg(Gd)
        if self.p("update_from_views"):  # a view taken now, with the arms at rest: the graph updated with it
            view = self._new_view(G, self.now())
            if view is not None:
                request.cloud = view
                self.views_sent += 1
        done = threading.Event()
        future = self.planner.call_async(request)
        future.add_done_callback(lambda f: done.set())
        if not done.wait(float(self.p("replan_timeout_s"))) or future.result() is None:
            raise ExecutorError(f"the planner did not answer within {self.p('replan_timeout_s')} s")
        answer = future.result()
        if not answer.success:
            raise PlannerError(f"the planner found no plan from the measured grasp: {answer.message}")
        return motions_from_msgs(answer.motions)

    def _checked(self, goal):
        """(motions, Gi, Gd, cloud, q0) of a goal that can run; ValueError / ExecutorError says why not."""
        if not goal.motions:
            raise ValueError("the goal has no motions")
        if len(goal.parameter_names) != len(goal.parameter_values):
            raise ValueError(
                f"the goal has {len(goal.parameter_names)} parameter names but {len(goal.parameter_values)} values"
            )
        motions = motions_from_msgs(goal.motions)
        Gi, Gd = grasp_from_msg(goal.initial_grasp), grasp_from_msg(goal.desired_grasp)
        if goal.cloud.width * goal.cloud.height == 0:
            raise ValueError("the goal has no cloud: send the cloud the plan was made on")
        cloud = msg_to_cloud(goal.cloud)
        self._check_object(goal.object_id)
        deadline = time.monotonic() + float(self.p("joint_state_wait_s"))
        while self.q() is None and time.monotonic() < deadline:  # a goal sent while the robot starts
            time.sleep(0.05)
        q0 = self.q()
        if q0 is None:
            raise ExecutorError(
                f"no joint_states received within {self.p('joint_state_wait_s')} s: is the robot (or sim_node) running?"
            )
        self._check_initial_grasp(goal.object_id, Gi, q0)
        return motions, Gi, Gd, cloud, q0

    def _check_object(self, object_id: str) -> None:
        if not self.graphs.wait_for_service(timeout_sec=10.0):
            raise ExecutorError(f"the planner's {self.p('planner_graphs_service')} service is not available")
        done = threading.Event()
        future = self.graphs.call_async(ManageGraphs.Request(operation=ManageGraphs.Request.LIST))
        future.add_done_callback(lambda f: done.set())
        if not done.wait(5.0) or future.result() is None:
            raise ExecutorError("the planner did not answer ManageGraphs LIST within 5 s")
        if object_id not in future.result().object_ids:
            raise ExecutorError(
                f"the planner knows no object {object_id!r} (it has {list(future.result().object_ids)})"
            )

    def _check_initial_grasp(self, object_id: str, Gi: Grasp, q0: np.ndarray) -> None:
        """The plan must start from the grasp the holder has now."""
        opening = 2 * self.core.arms.finger(q0, self.core.holder)
        now = self.grasps.get(object_id) or Grasp([0, -opening / 2, 0], [0, opening / 2, 0], [1, 0, 0, 0])
        dp = err_p(Gi.g1, Gi.g2, now.g1, now.g2)
        angle = np.degrees(2 * np.arccos(np.clip(abs(float(Gi.q_wxyz @ now.q_wxyz)), 0, 1)))
        if dp > self.p("grasp_tol_m") or angle > self.p("grasp_tol_deg"):
            raise ExecutorError(
                f"the plan starts from a grasp {1000 * dp:.1f} mm and {angle:.1f} deg away from the one held now "
                f"(g1 {np.round(now.g1, 4).tolist()}, g2 {np.round(now.g2, 4).tolist()}, opening {1000 * opening:.1f} mm): "
                "plan from the current grasp"
            )

    def _feedback(self, handle, index: int, total: int, phase: str, G: Grasp, Gd: Grasp) -> None:
        fb = ExecutePlan.Feedback(motion_index=index, motions_total=total, phase=phase)
        fb.measured_grasp = grasp_to_msg(G)
        fb.err_p, fb.err_o_percent = err_p(G.g1, G.g2, Gd.g1, Gd.g2), err_o_percent(G.q_wxyz, Gd.q_wxyz)
        handle.publish_feedback(fb)

    # ---------- talking to the controllers ----------

    def _run(self, traj, should_stop) -> bool:
        """Send one phase to the arms controller and wait until the joints reach its end (False:
        cancelled); the phase's time and settle_s are the node clock's."""
        self.pub_arms.publish(self._trajectory_msg(traj))
        end = traj.sample(traj.duration)[0][self.core.arms.arm_q_idx]
        t_end = self.now() + traj.duration

        def done() -> bool | None:  # False: cancelled, True: at the end, None: not yet
            if should_stop():
                return False
            q = self.q()
            reached = q is not None and np.max(np.abs(q[self.core.arms.arm_q_idx] - end)) < self.p(
                "joint_tol"
            )
            return True if reached and self.now() >= t_end else None

        got = self._wait_for(done, traj.duration + float(self.p("settle_s")), 0.01)
        if got is None:
            raise ExecutorError(
                f"the arms did not reach the end of a {traj.duration:.2f} s phase within {self.p('settle_s')} s"
            )
        return got

    def _trajectory_msg(self, traj) -> JointTrajectory:
        n = max(2, int(np.ceil(traj.duration * SEND_RATE)) + 1)
        msg = JointTrajectory(joint_names=self.arm_names)
        idx = self.core.arms.arm_q_idx
        for t in np.linspace(0.0, traj.duration, n)[1:]:
            q, qd, _ = traj.sample(t)
            msg.points.append(JointTrajectoryPoint(
                positions=[float(v) for v in q[idx]], velocities=[float(v) for v in qd[idx]], time_from_start=_duration(t),
            ))  # fmt: skip
        return msg

    def _send_gripper(self, side: str, opening: float, seconds: float = 1.0) -> None:
        msg = JointTrajectory(joint_names=[yd.GRIPPER_JOINTS[side][0]])
        msg.points.append(JointTrajectoryPoint(positions=[opening / 2], time_from_start=_duration(seconds)))
        self.pub_grip[side].publish(msg)
        self._wait_for(lambda: None, seconds, 0.01)  # the fingers' time, on the node's clock

    def _hold(self) -> None:
        """Both arms stop where they are: an empty trajectory makes the controller hold."""
        self.pub_arms.publish(JointTrajectory(joint_names=self.arm_names))


class _RosRobot:
    """The robot behind ros2_control, as executor.Robot: the node's joint states and controller topics."""

    def __init__(self, node: ExecutorNode) -> None:
        self.node = node

    def joint_positions(self) -> np.ndarray:
        return self.node.q()

    def run(self, trajectory, should_stop) -> bool:
        return self.node._run(trajectory, should_stop)

    def set_opening(self, side: str, opening: float) -> float:
        self.node._send_gripper(side, opening)
        return opening

    def hold(self) -> None:
        self.node._hold()


def _duration(t: float) -> Duration:
    return Duration(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)) % 1_000_000_000)


def main(args=None):
    rclpy.init(args=args)
    try:
        node = ExecutorNode()
    except ValueError as e:  # a bad parameter: said, not a traceback
        print(f"executor_node: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        raise SystemExit(2) from None
    executor = MultiThreadedExecutor(num_threads=4)
    try:
        rclpy.spin(node, executor=executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()

"""The ExecutePlan action across processes: sim_node + planner_node + executor_node on a loopback domain.

The simulated YuMi holds the gelatin box stand-in across its 30 mm side (zero-noise sim). The planner
plans a 15 mm slide along x on the box's exact cloud; the executor carries it out with both arms
through the ros2_control-style topics; the sim's truth topic says where the box went.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from rclpy.action import ActionClient

from dmg_msgs.action import ExecutePlan
from dmg_msgs.srv import ManageGraphs, PlanInHand
from dmg_perception.shapes import ycb_shape
from dmg_planner.grasp import Grasp
from dmg_planner.planner_node import grasp_to_msg
from dmg_planner.pointcloud2 import arrays_to_msg

GI = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])
GD = Grasp([0.015, -0.015, 0], [0.015, 0.015, 0], [1, 0, 0, 0])
ACTION = "/dmg_executor/execute"


def box_cloud_in_holder():
    """The box's exact surface in the object frame (the holding tcp at the start: box z along the grasp line)."""
    P, N = ycb_shape("gelatin_box").sample_surface(8000, rng=0)
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # about x by +90 degrees: mesh z -> -y, y -> z
    return P @ R.T, N @ R.T


@pytest.fixture
def nodes(launch_node, tmp_path):
    planner = launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path / 'graphs'}"],
        ready_service=(ManageGraphs, "/dmg_planner/manage_graphs"),
    )
    sim = launch_node(
        ["sim_node", "--ros-args", "-p", "object:=gelatin_box", "-p", "object_rpy:=[1.5707963,0.0,0.0]",
         "-p", "object_xyz:=[0.0,0.0,0.0]", "-p", "exact:=true", "-p", "depth_rate:=0.0"],
    )  # fmt: skip
    executor = launch_node(["executor_node", "--ros-args", "-p", "use_sim_time:=true"])
    return planner, sim, executor


def last_message(node, msg_type, topic: str, timeout: float, what: str):
    """The newest message on topic once one has come (spinning the test's node), or fail naming what."""
    got = []
    sub = node.create_subscription(msg_type, topic, got.append, 10)
    deadline = time.monotonic() + timeout
    while not got and time.monotonic() < deadline:
        node.test_executor.spin_once(timeout_sec=0.1)
    node.destroy_subscription(sub)
    assert got, what
    return got[-1]


def wait_for_joint_states(node, timeout: float = 60.0) -> None:
    """Until sim_node publishes (it takes a few seconds to start on a loaded machine)."""
    from sensor_msgs.msg import JointState

    last_message(node, JointState, "/joint_states", timeout, "sim_node published no joint_states")


class Client:
    """An ExecutePlan client on the test's node, collecting feedback."""

    def __init__(self, node):
        self.node, self.feedback = node, []
        self.client = ActionClient(node, ExecutePlan, ACTION)
        assert self.client.wait_for_server(timeout_sec=60), "executor_node's action did not appear"
        wait_for_joint_states(node)
        # wait_for_server sees the server from this side only; until the server has matched this
        # client's response readers too, an answer can be lost (the lost-response race of ROS 2
        # services, ros2/rmw_cyclonedds#187, ros2/rmw_fastrtps#467; a first goal went unanswered for
        # 30 s here on a loaded machine, even after a second of discovery). So goals without motions
        # (refused at once: "the goal has no motions") until one is answered, accepted and finished.
        for _ in range(12):
            handle = self._answer(self.client.send_goal_async(ExecutePlan.Goal()), 5.0)
            if handle is not None and self._answer(handle.get_result_async(), 5.0) is not None:
                break
        else:
            raise AssertionError("executor_node answered none of 12 goals without motions")

    def _answer(self, future, timeout: float):
        """The future's result, or None when it is not done within timeout s."""
        self.node.test_executor.spin_until_future_complete(future, timeout_sec=timeout)
        return future.result() if future.done() else None

    def spin_until(self, future, timeout: float):
        self.node.test_executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), f"no answer within {timeout} s"
        return future.result()

    def send(self, goal, timeout: float = 120.0, on_feedback=None):
        def fb(msg):
            self.feedback.append(msg.feedback)
            if on_feedback:
                on_feedback(msg.feedback)

        handle = self.spin_until(self.client.send_goal_async(goal, feedback_callback=fb), 30)
        assert handle.accepted
        return handle, self.spin_until(handle.get_result_async(), timeout).result


def plan_goal(call, object_id="gelatin_box") -> ExecutePlan.Goal:
    P, N = box_cloud_in_holder()
    req = PlanInHand.Request(object_id=object_id, cloud=arrays_to_msg(P, N))
    req.initial_grasp, req.desired_grasp = grasp_to_msg(GI), grasp_to_msg(GD)
    res = call(PlanInHand, "/dmg_planner/plan", req, timeout=60)
    assert res.success, res.message
    goal = ExecutePlan.Goal(object_id=object_id, motions=res.motions, cloud=arrays_to_msg(P, N))
    goal.initial_grasp, goal.desired_grasp = grasp_to_msg(GI), grasp_to_msg(GD)
    return goal


def truth_pose(node, timeout=10.0) -> np.ndarray:
    """The box's position in the holding tcp from the sim's truth topic [m]."""
    from geometry_msgs.msg import PoseStamped

    p = last_message(
        node, PoseStamped, "/sim/truth/object_pose", timeout, "no truth from sim_node"
    ).pose.position
    return np.array([p.x, p.y, p.z])


def test_a_plan_is_executed_with_feedback_at_every_phase(nodes, call, ros_client_node):
    goal = plan_goal(call)
    before = truth_pose(ros_client_node)
    client = Client(ros_client_node)
    _, result = client.send(goal)
    assert result.success, result.message
    assert result.motions_done == len(goal.motions)
    # the loop's state in the result's fields, as the message words it (here the box's tag faces away)
    assert not result.measured and "as planned (no tag in view)" in result.message, result.message
    assert f"({result.replans} replans, {result.corrections} corrections)" in result.message
    phases = [f.phase for f in client.feedback]
    assert phases[0] == "plan" and {"approach", "contact", "push", "release", "retreat"} <= set(phases)
    moved = truth_pose(ros_client_node) - before
    # fingertips 15 mm along +x over the box = the box 15 mm along -x in the holder (truth, not the plan)
    assert moved[0] == pytest.approx(-0.015, abs=1.5e-3) and abs(moved[1]) < 1e-4, moved
    assert all(n.proc.poll() is None for n in nodes)


def test_bad_goals_get_their_reason_and_the_node_keeps_serving(nodes, call, ros_client_node):
    goal = plan_goal(call)
    client = Client(ros_client_node)
    empty = ExecutePlan.Goal(object_id="gelatin_box", cloud=goal.cloud)
    assert "no motions" in client.send(empty)[1].message
    unknown = plan_goal(call)
    unknown.object_id = "never_planned"
    assert "knows no object" in client.send(unknown)[1].message
    elsewhere = plan_goal(call)
    elsewhere.initial_grasp = grasp_to_msg(GD)
    out = client.send(elsewhere)[1]
    assert not out.success and "away from the one held now" in out.message
    no_cloud = plan_goal(call)
    no_cloud.cloud = arrays_to_msg(np.zeros((0, 3)))
    assert "no cloud" in client.send(no_cloud)[1].message
    unpaired = plan_goal(call)  # replans would send the planner overrides it cannot pair up
    unpaired.parameter_names = ["zeta"]
    out = client.send(unpaired)[1]
    assert not out.success and "1 parameter names but 0 values" in out.message, out.message
    assert all(n.proc.poll() is None for n in nodes)


def test_a_second_goal_is_refused_and_cancel_mid_push_stops_both_arms(nodes, call, ros_client_node):
    from sensor_msgs.msg import JointState

    goal = plan_goal(call)
    client = Client(ros_client_node)
    handle_box, at_push = [], threading.Event()

    def on_fb(fb):
        if fb.phase == "push":
            at_push.set()

    handle = client.spin_until(
        client.client.send_goal_async(goal, feedback_callback=lambda m: on_fb(m.feedback)), 30
    )
    handle_box.append(handle)
    deadline = time.monotonic() + 90
    while not at_push.is_set() and time.monotonic() < deadline:
        ros_client_node.test_executor.spin_once(timeout_sec=0.05)
    assert at_push.is_set(), "the push phase never started"
    second = client.spin_until(client.client.send_goal_async(goal), 30)  # while the first one runs
    busy = client.spin_until(second.get_result_async(), 30).result
    assert not busy.success and "busy" in busy.message
    client.spin_until(handle.cancel_goal_async(), 30)
    result = client.spin_until(handle.get_result_async(), 60).result
    assert "cancelled" in result.message and result.motions_done < len(goal.motions) + 1
    states = []
    t0 = time.monotonic()
    sub = ros_client_node.create_subscription(
        JointState,
        "/joint_states",
        lambda m: states.append((time.monotonic() - t0, np.array(m.position))),
        50,
    )
    while time.monotonic() - t0 < 1.2:
        ros_client_node.test_executor.spin_once(timeout_sec=0.05)
    ros_client_node.destroy_subscription(sub)
    # messages already on their way when the hold arrived are skipped (bench_cancel.py measures the time)
    settled = [q for t, q in states if t > 0.3]
    assert len(settled) > 5
    assert np.max(np.abs(settled[-1] - settled[0])) < 1e-4  # at rest: the controllers hold


def test_replans_ask_the_planner_with_the_plans_own_criterion_and_parameters():
    """Bug it catches: replans and corrections from a measured grasp sent with the planner's defaults
    (the shortest path, full-shape parameters) instead of those the plan was made with. In the demo a
    6 mm corrective slide on the completed hammer then found no path within the default max_it, where
    with the plan's partial-shape parameters it is one push. An in-process executor_node asks a
    stand-in planner service, which records the request."""
    import os

    import rclpy
    from rclpy.executors import MultiThreadedExecutor

    from dmg_executor.executor_node import ExecutorNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=1 + os.getpid() % 200)
    seen = []

    def planner(request, response):
        seen.append(request)
        response.success, response.message = False, "stand-in planner"
        return response

    node = ExecutorNode(context=context)
    stand_in = rclpy.create_node("stand_in_planner", context=context)
    stand_in.create_service(PlanInHand, "/dmg_planner/plan", planner)
    spinner = MultiThreadedExecutor(num_threads=2, context=context)
    spinner.add_node(node)
    spinner.add_node(stand_in)
    thread = threading.Thread(target=spinner.spin, daemon=True)
    thread.start()
    try:
        goal = ExecutePlan.Goal(object_id="hammer", criterion=PlanInHand.Request.CRITERION_CERTAINTY)
        goal.parameter_names, goal.parameter_values = ["zeta", "max_it"], [0.003, 300.0]
        with pytest.raises(Exception, match="stand-in planner"):
            node._replan(goal, GI, GD)
        (request,) = seen
        assert request.object_id == "hammer" and request.criterion == PlanInHand.Request.CRITERION_CERTAINTY
        assert list(request.parameter_names) == ["zeta", "max_it", "held_start"]  # the goal's, and G is held
        assert list(request.parameter_values) == [0.003, 300.0, 1.0]
        assert request.cloud.width * request.cloud.height == 0  # the stored graph, no cloud sent
    finally:
        spinner.shutdown()
        node.destroy_node()
        stand_in.destroy_node()
        rclpy.shutdown(context=context)


def test_a_slow_sim_is_waited_for_on_its_clock_and_one_that_stops_ends_the_goal(
    launch_node, call, ros_client_node, tmp_path
):
    """Bug it catches: the executor timing phases, gripper moves and image waits on the wall clock.
    A sim that runs slower than real time (here at half pace, as a loaded machine runs it) then
    fails every phase with "did not reach the end of a phase within settle_s"; on the sim's /clock
    (use_sim_time) it waits as long as the robot takes. And a clock that stops (the sim gone
    mid-push) ends the goal with that reason instead of waiting for ever."""
    launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path / 'graphs'}"],
        ready_service=(ManageGraphs, "/dmg_planner/manage_graphs"),
    )
    sim = launch_node(
        ["sim_node", "--ros-args", "-p", "object:=gelatin_box", "-p", "object_rpy:=[1.5707963,0.0,0.0]",
         "-p", "object_xyz:=[0.0,0.0,0.0]", "-p", "exact:=true", "-p", "depth_rate:=0.0", "-p", "rgb_rate:=0.0",
         "-p", "real_time_factor:=0.5"],
    )  # fmt: skip
    executor = launch_node(
        ["executor_node", "--ros-args", "-p", "use_sim_time:=true", "-p", "settle_s:=0.3"],
    )  # fmt: skip
    from rosgraph_msgs.msg import Clock

    goal = plan_goal(call)
    before = truth_pose(ros_client_node)
    client = Client(ros_client_node)
    ticks = []
    sub = ros_client_node.create_subscription(
        Clock, "/clock", lambda m: ticks.append((time.monotonic(), m.clock.sec + 1e-9 * m.clock.nanosec)), 100
    )
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        ros_client_node.test_executor.spin_once(timeout_sec=0.05)
    ros_client_node.destroy_subscription(sub)
    (w0, c0), (w1, c1) = ticks[0], ticks[-1]
    assert 0.1 < (c1 - c0) / (w1 - w0) < 0.6, ticks  # the sim's clock at half the wall's pace, at most
    _, result = client.send(goal, timeout=240)
    assert result.success, result.message
    moved = truth_pose(ros_client_node) - before
    assert moved[0] == pytest.approx(-0.015, abs=1.5e-3), moved

    back = ExecutePlan.Goal(object_id="gelatin_box", cloud=goal.cloud)
    req = PlanInHand.Request(
        object_id="gelatin_box", initial_grasp=grasp_to_msg(GD), desired_grasp=grasp_to_msg(GI)
    )
    res = call(PlanInHand, "/dmg_planner/plan", req, timeout=60)
    assert res.success, res.message
    back.motions, back.initial_grasp, back.desired_grasp = res.motions, grasp_to_msg(GD), grasp_to_msg(GI)
    stopped = threading.Event()

    def on_feedback(fb):
        if fb.phase == "approach" and not stopped.is_set():
            stopped.set()
            sim.proc.kill()

    t0 = time.monotonic()
    _, result = client.send(back, timeout=60, on_feedback=on_feedback)
    assert stopped.is_set() and not result.success
    assert "clock stood still" in result.message, result.message
    assert time.monotonic() - t0 < 60  # (clock_stall_s is 5 s)
    assert executor.proc.poll() is None


@pytest.mark.parametrize(
    "bad, why",
    [
        ("real_time_factor:=0.0", "real_time_factor (0.0) must be positive"),
        ("rate:=-250.0", "must be positive"),
        ("max_lag_s:=-1.0", "max_lag_s (-1.0) must be 0 or more"),
    ],
)
def test_bad_sim_clock_parameters_stop_the_start_with_the_reason(bad, why, ros_domain):
    import os
    import subprocess
    import sys
    from pathlib import Path

    out = subprocess.run(
        [str(Path(sys.executable).parent / "sim_node"), "--ros-args", "-p", "rgb_rate:=0.0", "-p", bad],
        capture_output=True, text=True, timeout=120, env={**os.environ, **ros_domain},
    )  # fmt: skip
    assert out.returncode == 2 and why in out.stderr and "Traceback" not in out.stderr, out.stderr


@pytest.mark.parametrize(
    "bad, why",
    [
        ("clock_stall_s:=.nan", "clock_stall_s=nan: a finite float is expected"),
        ("clock_stall_s:=-1.0", "clock_stall_s=-1.0 must be positive"),
        ("settle_s:=-0.5", "settle_s=-0.5 must be 0 or more"),
        ("image_wait_s:=soon", "image_wait_s='soon': a finite float is expected"),
        ("holder:=left", "holder and pusher must be right and left, one each"),
        ("tag_family:=36h12", "tag_family='36h12' is none of"),
        ("tag_refine:=sharp", "tag_refine='sharp' is none of"),
        ("max_replans:=-1", "max_replans and max_corrections must be 0 or more"),
    ],
)
def test_bad_executor_parameters_stop_the_start_with_the_reason(bad, why, ros_domain):
    import subprocess
    import sys
    from pathlib import Path

    out = subprocess.run(
        [str(Path(sys.executable).parent / "executor_node"), "--ros-args", "-p", bad],
        capture_output=True, text=True, timeout=120, env=ros_domain,
    )  # fmt: skip
    assert out.returncode == 2 and why in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_bad_executor_parameter_changes_are_refused_and_the_node_keeps_its_values(
    launch_node, call, ros_client_node
):
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import Parameter

    from dmg_msgs.action import ExecutePlan as Action

    node = launch_node(["executor_node", "--ros-args", "-p", "clock_stall_s:=5"])  # an int for a float: fine
    assert ActionClient(ros_client_node, Action, ACTION).wait_for_server(timeout_sec=60)

    def set_param(name: str, value):
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return call(SetParameters, "/dmg_executor/set_parameters", request).results[0]

    for name, value, why in [
        ("clock_stall_s", float("nan"), "a finite float is expected"),
        ("replan_tol_m", 0.0, "replan_tol_m must be positive"),
        ("holder", "left", "read only"),
        ("rgb_topic", "/elsewhere", "read only"),
    ]:
        refused = set_param(name, value)
        assert not refused.successful and why in refused.reason, (name, refused.reason)
    assert set_param("clock_stall_s", 2.5).successful
    got = call(
        GetParameters,
        "/dmg_executor/get_parameters",
        GetParameters.Request(names=["clock_stall_s", "holder"]),
    ).values
    assert got[0].type == ParameterType.PARAMETER_DOUBLE and got[0].double_value == 2.5
    assert got[1].string_value == "right"
    assert node.proc.poll() is None


@pytest.mark.parametrize("publisher", [False, True])
def test_a_stalled_clock_ends_a_wait_at_once_without_a_sim_and_later_with_one(publisher):
    """executor_node's waits on the sim's clock (use_sim_time): with nothing publishing /clock a
    clock that stands still for clock_stall_s ends the wait with that reason; while a node publishes
    it (a sim starved of the CPU on a loaded machine, here one that keeps sending the same time) the
    wait goes on, CLOCK_STALL_PUBLISHED times as long. Catches the publisher not counted (every such
    start of the demo ended after 5 s) or a stalled sim waited for without end."""
    import threading as th

    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from dmg_executor.exceptions import ExecutorError
    from dmg_executor.executor_node import CLOCK_STALL_PUBLISHED, ExecutorNode

    context = rclpy.Context()
    rclpy.init(context=context)
    overrides = [Parameter("use_sim_time", value=True), Parameter("clock_stall_s", value=0.5)]
    node = ExecutorNode(context=context, parameter_overrides=overrides)
    sim = Node("frozen_clock", context=context)
    frozen = Clock()
    frozen.clock.sec = 1000
    if publisher:
        pub = sim.create_publisher(Clock, "/clock", 10)
        sim.create_timer(0.05, lambda: pub.publish(frozen))
    spinner = MultiThreadedExecutor(num_threads=2, context=context)
    spinner.add_node(node)
    spinner.add_node(sim)
    th.Thread(target=spinner.spin, daemon=True).start()
    try:
        if publisher:  # the frozen time has arrived, and the publisher is seen
            deadline = time.monotonic() + 10
            while (node.now() < 999 or node.count_publishers("/clock") == 0) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert node.now() == pytest.approx(1000.0)
        t0 = time.monotonic()
        with pytest.raises(ExecutorError) as e:
            node._wait_for(lambda: None, wait_s=100.0, period=0.05)
        waited = time.monotonic() - t0
    finally:
        spinner.shutdown()
        node.destroy_node()
        sim.destroy_node()
        rclpy.shutdown(context=context)
    assert "the clock stood still" in str(e.value)
    if publisher:
        assert "publish /clock: the sim is not stepping" in str(e.value)
        assert waited >= CLOCK_STALL_PUBLISHED * 0.5
    else:
        assert "nothing publishes /clock" in str(e.value) and waited < 2.0

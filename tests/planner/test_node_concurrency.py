"""planner_node: a request on one object does not wait for a long request on another."""

from __future__ import annotations

import rclpy.executors

from dmg_msgs.srv import PlanInHand
from dmg_perception.shapes import ycb_shape
from dmg_planner.cloud import ObjectCloud
from dmg_planner.grasp import Grasp
from dmg_planner.tasks import rotate_about_line

from .helpers import box_cloud
from .test_node import GD, GI, PLAN, request


def test_requests_on_different_objects_run_side_by_side(launch_node, ros_client_node, tmp_path):
    launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path}"], ready_service=(PlanInHand, PLAN)
    )
    # Slow: a dense hammer and a task its handle cannot reach (the graph grows for all max_it iterations).
    P, N = ycb_shape("hammer").sample_surface(80000, rng=0)
    hammer = ObjectCloud(P - [0.05, 0, 0], N)
    gi = Grasp([0.0, -0.0145, 0.0], [0.0, 0.0145, 0.0], [1, 0, 0, 0])
    moved = Grasp(gi.g1 + [-0.04, 0, 0], gi.g2 + [-0.04, 0, 0], gi.q_wxyz)
    slow_req = request("hammer", hammer, gi, rotate_about_line(moved, 0.8))
    slow_req.parameter_names, slow_req.parameter_values = ["max_it"], [400.0]
    # Fast: a pure rotation on a small box.
    fast_req = request("box", box_cloud(3000), GI, Grasp(GI.g1, GI.g2, GD.q_wxyz))

    client = ros_client_node.create_client(PlanInHand, PLAN)
    assert client.wait_for_service(timeout_sec=10)
    executor: rclpy.executors.Executor = ros_client_node.test_executor
    slow = client.call_async(slow_req)
    executor.spin_until_future_complete(slow, timeout_sec=0.3)  # let the slow request reach the node first
    fast = client.call_async(fast_req)
    executor.spin_until_future_complete(fast, timeout_sec=60)
    assert fast.done() and fast.result().success, fast.result().message if fast.done() else "no answer"
    assert not slow.done(), "the long request on another object finished first: nothing ran side by side"
    executor.spin_until_future_complete(slow, timeout_sec=120)
    assert slow.done() and slow.result().stats.expansions > 0

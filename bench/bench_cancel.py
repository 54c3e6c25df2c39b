"""Cancel benchmark: time from a cancel request in the middle of a push to both arms at rest.

    nice .venv/bin/python bench/bench_cancel.py [--trials 5]

Starts planner_node, sim_node (the gelatin box, zero-noise) and executor_node as processes on a
private loopback domain, plans a 15 mm slide, sends the plan as an ExecutePlan goal and cancels it
0.3 s into the push phase. "At rest" is the first /joint_states message after which the arm joints
move less than 1e-5 rad over the next 0.2 s; the time is from the cancel request to that message.
Prints one line per trial and a JSON object last.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ["ROS_DOMAIN_ID"] = str(1 + (os.getpid() + 50) % 100)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from dmg_msgs.action import ExecutePlan  # noqa: E402
from dmg_msgs.srv import PlanInHand  # noqa: E402
from dmg_perception.shapes import ycb_shape  # noqa: E402
from dmg_planner.grasp import Grasp  # noqa: E402
from dmg_planner.planner_node import grasp_to_msg  # noqa: E402
from dmg_planner.pointcloud2 import arrays_to_msg  # noqa: E402

BIN = Path(sys.executable).parent
GI = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])
GD = Grasp([0.015, -0.015, 0], [0.015, 0.015, 0], [1, 0, 0, 0])


def start(argv, log):
    return subprocess.Popen([str(BIN / argv[0]), *argv[1:]], stdout=log, stderr=subprocess.STDOUT)


def stop(procs) -> None:
    for p in procs:
        p.send_signal(signal.SIGINT)
        p.wait(15)


def wait(node, future, timeout):
    t0 = time.monotonic()
    while not future.done() and time.monotonic() - t0 < timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
    if not future.done():
        raise RuntimeError(f"no answer within {timeout} s")
    return future.result()


def goal(node) -> ExecutePlan.Goal:
    P, N = ycb_shape("gelatin_box").sample_surface(8000, rng=0)
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    cloud = arrays_to_msg(P @ R.T, N @ R.T)
    client = node.create_client(PlanInHand, "/dmg_planner/plan")
    client.wait_for_service(timeout_sec=60)
    req = PlanInHand.Request(object_id="gelatin_box", cloud=cloud)
    req.initial_grasp, req.desired_grasp = grasp_to_msg(GI), grasp_to_msg(GD)
    res = wait(node, client.call_async(req), 60)
    g = ExecutePlan.Goal(object_id="gelatin_box", motions=res.motions, cloud=cloud)
    g.initial_grasp, g.desired_grasp = grasp_to_msg(GI), grasp_to_msg(GD)
    return g


def trial(node, client, g, states) -> float:
    phase = []
    h = wait(node, client.send_goal_async(g, feedback_callback=lambda m: phase.append(m.feedback.phase)), 30)
    t_end = time.monotonic() + 90
    while "push" not in phase and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.02)
    t_push = time.monotonic()
    while time.monotonic() - t_push < 0.3:
        rclpy.spin_once(node, timeout_sec=0.01)
    states.clear()
    t_cancel = time.monotonic()
    wait(node, h.cancel_goal_async(), 30)
    wait(node, h.get_result_async(), 60)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.5:
        rclpy.spin_once(node, timeout_sec=0.01)
    for i, (t, q) in enumerate(states):
        later = [q2 for t2, q2 in states[i:] if t2 - t <= 0.2]
        if t - states[0][0] < 1.3 and np.max(np.abs(np.array(later) - q)) < 1e-5:
            return t - t_cancel
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="dmg_cancel_"))
    log = open(tmp / "nodes.log", "wb")  # noqa: SIM115
    planner = start(["planner_node", "--ros-args", "-p", f"graph_dir:={tmp / 'graphs'}"], log)
    rclpy.init()
    node = Node("bench_cancel")
    states: list = []
    node.create_subscription(
        JointState,
        "/joint_states",
        lambda m: states.append((time.monotonic(), np.array(m.position[:14]))),
        100,
    )
    times = []
    try:
        g = goal(node)
        for k in range(args.trials):  # a fresh robot each time: a cancelled push leaves the pad on the object
            robot = [
                start(["sim_node", "--ros-args", "-p", "object:=gelatin_box", "-p", "object_rpy:=[1.5707963,0.0,0.0]",
                       "-p", "object_xyz:=[0.0,0.0,0.0]", "-p", "exact:=true", "-p", "depth_rate:=0.0",
                       "-p", "rgb_rate:=0.0"], log),
                start(["executor_node", "--ros-args", "-p", "use_sim_time:=true"], log),
            ]  # fmt: skip
            client = ActionClient(node, ExecutePlan, "/dmg_executor/execute")
            try:
                if not client.wait_for_server(timeout_sec=60):
                    raise RuntimeError(f"executor_node did not start; see {tmp / 'nodes.log'}")
                times.append(trial(node, client, g, states))
                print(f"trial {k}: cancel to rest {1000 * times[-1]:.0f} ms", flush=True)
            finally:
                client.destroy()
                stop(robot)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        stop([planner])
    t = np.array(times) * 1000
    print(
        json.dumps(
            {
                "trials": len(t),
                "cancel_to_rest_ms_p50": float(np.nanmedian(t)),
                "cancel_to_rest_ms_max": float(np.nanmax(t)),
            }
        )
    )


if __name__ == "__main__":
    main()

"""planner_node keeps answering (issue 15): load, long requests, a time budget, SIGINT, bad overrides,
structural overrides of a stored graph, damaged files, colliding grasps, and plans that only reuse.

Long requests are made certain, not likely: `held_planner` starts the real node in a process where
a request grows its graph for real but never reaches its goal (mode "never": 20 ms an iteration,
so a request runs for minutes) or waits inside the path search until the test removes a file (mode
"held"). A file appears when a request first reaches that point.
"""

from __future__ import annotations

import io
import json
import math
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import rclpy.executors
import rclpy.qos
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

from dmg_msgs.srv import ManageGraphs, PlanInHand
from dmg_planner.exceptions import GraspError, PlannerError
from dmg_planner.geometry import axis_angle_matrix, matrix_to_quat
from dmg_planner.graph_file import graph_arrays, write_graph
from dmg_planner.grasp import Grasp
from dmg_planner.params import RANGES, DMGParams
from dmg_planner.planner import new_dmg, plan, working_copy
from dmg_planner.tasks import rotate_about_line

from .helpers import box_cloud
from .test_node import GD, GI, GRAPHS, PLAN, request

HELD_PLANNER = """
import os, pathlib, time
import dmg_planner.planner as planner
from dmg_planner.dmg import OnlineDMG
mode, real_search = os.environ["DMG_TEST_SEARCH"], planner.search
entered, hold = pathlib.Path(os.environ["DMG_TEST_ENTERED"]), pathlib.Path(os.environ["DMG_TEST_HOLD"])
def never_reachable(self, task):  # mode "never": growth goes on, 20 ms an iteration; no path is found
    entered.touch()
    time.sleep(0.02)
    return False
def held_search(*args, **kwargs):  # mode "held": wait in the search until the test lets it go on
    entered.touch()
    while hold.exists():
        time.sleep(0.01)
    return real_search(*args, **kwargs)
if mode == "never":
    OnlineDMG.reachable = never_reachable
else:
    planner.search = held_search
from dmg_planner.planner_node import main
main()
"""
# On a box with le = 2 mm the FIFO has thousands of nodes to expand: a request that never finds a
# path runs for minutes (20 ms an iteration), far longer than any wait below.
ENDLESS = {"le": 0.002, "max_it": 20000.0}
ROTATION = Grasp(GI.g1, GI.g2, matrix_to_quat(axis_angle_matrix([0, 1, 0], np.pi / 2)))  # no search needed
LIST = ManageGraphs.Request(operation=ManageGraphs.Request.LIST)
FAR = Grasp(GD.g1 + [0.015, 0, -0.03], GD.g2 + [0.015, 0, -0.03], GD.q_wxyz)  # beyond the graph GI -> GD grew


def held_planner(launch_node, tmp_path: Path, mode: str, *params: str):
    """The real planner node in a process whose search never succeeds or waits (see the docstring)."""
    env = {
        "DMG_TEST_SEARCH": mode,
        "DMG_TEST_ENTERED": str(tmp_path / "entered"),
        "DMG_TEST_HOLD": str(tmp_path / "hold"),
    }
    graphs = tmp_path / "graphs"
    argv = ["python", "-c", HELD_PLANNER, "--ros-args", "-p", f"graph_dir:={graphs}"]
    for p in params:
        argv += ["-p", p]
    return launch_node(argv, ready_service=(PlanInHand, PLAN), env=env)


def wait_for(path: Path, node, what: str, timeout: float = 60.0) -> None:
    """Wait until `path` exists (a request reached the search); fail if the node exits or it takes too long."""
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert node.proc.poll() is None, f"the node exited: {node.output()}"
        assert time.monotonic() < deadline, f"{what} did not happen within {timeout} s: {node.output()}"
        time.sleep(0.05)


def overrides(req: PlanInHand.Request, **values) -> PlanInHand.Request:
    req.parameter_names, req.parameter_values = list(values), [float(v) for v in values.values()]
    return req


def test_list_and_other_objects_answer_while_two_requests_grow_and_sigint_stops_the_node(
    launch_node, ros_client_node, call, tmp_path
):
    node = held_planner(launch_node, tmp_path, "never", "request_timeout_s:=600.0")
    client = ros_client_node.create_client(PlanInHand, PLAN)
    assert client.wait_for_service(timeout_sec=10)
    cloud = box_cloud(3000)
    endless = [client.call_async(overrides(request(i, cloud), **ENDLESS)) for i in ("a", "b")]
    ros_client_node.test_executor.spin_until_future_complete(endless[0], timeout_sec=0.5)
    wait_for(tmp_path / "entered", node, "a request reaching the search")

    listed = call(ManageGraphs, GRAPHS, LIST, timeout=30)  # used to time out: both threads were taken
    assert listed.success and list(listed.object_ids) == []
    other = call(PlanInHand, PLAN, request("c", box_cloud(2000), GI, ROTATION), timeout=30)
    assert other.success, other.message
    again = call(PlanInHand, PLAN, request("a", cloud), timeout=30)  # "a" is being planned: busy, at once
    assert not again.success and "busy" in again.message and "try again" in again.message
    assert not any(f.done() for f in endless)

    node.proc.send_signal(signal.SIGINT)  # used to wait for both requests to end (minutes)
    try:
        rc = node.proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        pytest.fail(f"SIGINT did not stop the node within 30 s while requests ran:\n{node.output()}")
    assert rc == 0, node.output()
    assert sorted(p.name for p in (tmp_path / "graphs").glob("*.dmg.npz")) == ["c.dmg.npz"]


def test_twenty_simultaneous_requests_on_two_ids_all_get_an_answer(launch_node, ros_client_node, tmp_path):
    launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path}"], ready_service=(PlanInHand, PLAN)
    )
    # the client's own queue must hold 20 answers too (the ROS default keeps 10)
    qos = rclpy.qos.QoSProfile(depth=100, reliability=rclpy.qos.ReliabilityPolicy.RELIABLE)
    client = ros_client_node.create_client(PlanInHand, PLAN, qos_profile=qos)
    assert client.wait_for_service(timeout_sec=10)
    cloud = box_cloud(2000)
    futures = [client.call_async(request(("a", "b")[i % 2], cloud)) for i in range(20)]
    executor: rclpy.executors.Executor = ros_client_node.test_executor
    deadline = time.monotonic() + 120
    while not all(f.done() for f in futures) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    answered = [f.result() for f in futures if f.done()]
    assert len(answered) == 20, f"{20 - len(answered)} of 20 requests were never answered"
    for r in answered:
        assert r.success or "busy" in r.message, r.message
    assert sum(r.success for r in answered) >= 2  # the first on each id plans


def test_a_request_stops_at_its_time_budget_and_leaves_the_stored_graph(launch_node, call, tmp_path):
    node = held_planner(launch_node, tmp_path, "never", "request_timeout_s:=0.5")
    first = call(PlanInHand, PLAN, request("box", box_cloud(3000), GI, ROTATION))  # no search: stored
    assert first.success, first.message
    stored = tmp_path / "graphs" / "box.dmg.npz"
    before = stored.read_bytes()

    slow = call(PlanInHand, PLAN, overrides(request("box"), **ENDLESS), timeout=60)  # used to run for minutes
    assert not slow.success
    assert "time budget of 0.5 s exceeded" in slow.message and "graph of 'box' is unchanged" in slow.message
    assert slow.stats.expansions > 0  # it did grow, on a copy
    assert stored.read_bytes() == before
    listed = call(ManageGraphs, GRAPHS, LIST)
    assert listed.stats[0].nodes == first.stats.nodes and listed.stats[0].edges == first.stats.edges
    assert node.proc.poll() is None


def test_bad_and_structural_overrides_are_refused_and_the_graph_survives(launch_node, call, tmp_path):
    node = launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path}"], ready_service=(PlanInHand, PLAN)
    )
    first = call(PlanInHand, PLAN, request("box", box_cloud(3000)))
    assert first.success, first.message
    path = tmp_path / "box.dmg.npz"
    before, stat = path.read_bytes(), path.stat()

    refused = {
        "be=2.7 is not a whole number": {"be": 2.7},
        "be=inf is not a finite number": {"be": math.inf},
        "max_it=1e+09 is out of range": {"max_it": 1e9},
        "xi=0 is out of range": {"xi": 0.0},
        "le=0.001 m is out of range": {"le": 0.001},
        "contact_tol=nan is not a finite number": {"contact_tol": math.nan},
        "goal_radius=-1 m is out of range": {"goal_radius": -1.0},
        "theta_step_deg=5 would change the structure of the stored graph (built with theta_step_deg=10)": {
            "theta_step_deg": 5.0
        },
        "be=8 would change the structure of the stored graph (built with be=5)": {"be": 8.0},
        "palm_margin=0.005 would change": {"palm_margin": 0.005},
    }
    for why, values in refused.items():
        res = call(PlanInHand, PLAN, overrides(request("box", gd=FAR), **values))
        assert not res.success and why in res.message, (values, res.message)
    same = call(PlanInHand, PLAN, overrides(request("box"), be=5, theta_step_deg=10))  # its own values: fine
    assert same.success, same.message
    assert path.read_bytes() == before

    # a plan that only reuses the graph (no growth, no cloud) does not rewrite its file
    reuse = call(PlanInHand, PLAN, request("box"))
    assert reuse.success and reuse.stats.reused and reuse.stats.expansions == 0
    assert (path.stat().st_ino, path.stat().st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)

    # the graph is whole: a request that grows it succeeds, and the file it writes loads again
    grown = call(PlanInHand, PLAN, request("box", gd=FAR))
    assert grown.success and grown.stats.expansions > 0, grown.message
    assert path.read_bytes() != before
    loaded = call(
        ManageGraphs, GRAPHS, ManageGraphs.Request(operation=ManageGraphs.Request.LOAD, object_id="box")
    )
    assert loaded.success and loaded.stats[0].nodes == grown.stats.nodes, loaded.message
    assert node.proc.poll() is None


def test_the_first_request_fixes_the_structure_of_a_new_graph(launch_node, call, tmp_path):
    launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path}"], ready_service=(PlanInHand, PLAN)
    )
    first = call(PlanInHand, PLAN, overrides(request("box", box_cloud(3000)), be=8, theta_step_deg=5))
    assert first.success, first.message
    # used to store be=5, theta_step_deg=10 with arrays of 8 and 72 columns: the next request broke it
    again = call(PlanInHand, PLAN, request("box", gd=FAR))
    assert again.success and again.stats.expansions > 0, again.message
    header = json.loads(np.load(tmp_path / "box.dmg.npz")["header"].tobytes())
    assert header["params"]["be"] == 8 and header["params"]["theta_step_deg"] == 5


def _with_header(src: Path, dst: Path, **params) -> None:
    """Copy graph file src to dst with some header parameters changed (the array checksum still holds)."""
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays.pop("header").tobytes())
    header["params"].update(params)
    blob = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    with open(dst, "wb") as f:
        np.savez(f, header=blob, **arrays)


def test_damaged_graph_files_are_refused_and_the_node_keeps_serving(launch_node, call, tmp_path):
    good = tmp_path / "good.dmg.npz"
    dmg = new_dmg(box_cloud(2000), DMGParams())
    assert plan(dmg, GI, GD).success
    with open(good, "wb") as f:
        write_graph(dmg, f)
    graphs = tmp_path / "graphs"
    (graphs / "exports").mkdir(parents=True)
    # at start-up: be = Infinity (JSON allows it; the checksum covers the arrays) used to raise
    # OverflowError out of the store and kill the node before it served anything
    _with_header(good, graphs / "inf.dmg.npz", be=math.inf)
    (graphs / "ok.dmg.npz").write_bytes(good.read_bytes())
    node = launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={graphs}"], ready_service=(PlanInHand, PLAN)
    )
    assert list(call(ManageGraphs, GRAPHS, LIST).object_ids) == ["ok"]
    assert (graphs / "inf.dmg.npz.damaged").exists()

    exports = graphs / "exports"
    _with_header(good, exports / "inf.dmg.npz", be=math.inf)
    _with_header(good, exports / "nan.dmg.npz", le=math.nan)
    _with_header(good, exports / "wrong_be.dmg.npz", be=7)  # arrays of 5 columns
    _with_header(good, exports / "step.dmg.npz", theta_step_deg=1e-300)
    data = good.read_bytes()
    (exports / "cut.dmg.npz").write_bytes(data[: len(data) // 2])
    (exports / "flipped.dmg.npz").write_bytes(
        data[:200] + bytes(b ^ 0xFF for b in data[200:400]) + data[400:]
    )
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("header.npy", b"not an array")
    (exports / "junk.dmg.npz").write_bytes(buf.getvalue())
    for name in ("inf", "nan", "wrong_be", "step", "cut", "flipped", "junk"):
        req = ManageGraphs.Request(operation=ManageGraphs.Request.LOAD, object_id="ok", path=name)
        res = call(ManageGraphs, GRAPHS, req)
        assert not res.success and res.message, (name, res.message)
        assert node.proc.poll() is None, f"LOAD of {name} killed the node:\n{node.output()}"
    listed = call(ManageGraphs, GRAPHS, LIST)
    assert list(listed.object_ids) == ["ok"] and listed.stats[0].nodes == len(dmg.nodes)
    assert call(PlanInHand, PLAN, request("ok")).success


def test_a_grasp_whose_gripper_collides_is_refused_with_the_nearest_free_angle(launch_node, call, tmp_path):
    dmg = new_dmg(box_cloud(3000), DMGParams())
    center = Grasp([0.0, -0.015, 0.0], [0.0, 0.015, 0.0], [1, 0, 0, 0])
    turned = rotate_about_line(center, np.radians(90))  # approach along x: the palm is inside the box
    with pytest.raises(
        GraspError, match=r"desired grasp's gripper collides .* nearest free angle is -90 deg"
    ):
        dmg.check_grasp(turned, desired=True)
    with pytest.raises(GraspError, match="initial grasp's gripper collides"):
        plan(dmg, turned, GD)  # used to plan from a one-angle Theta the robot cannot hold
    assert len(dmg.nodes) == 0  # refused before the graph changed
    assert dmg.check_grasp(center, desired=True)  # the nearest free angle is free

    launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path}"], ready_service=(PlanInHand, PLAN)
    )
    res = call(PlanInHand, PLAN, request("box", box_cloud(3000), GI, turned))
    assert not res.success and "desired grasp's gripper collides" in res.message, res.message


def bulged_box():
    """A box cloud bulging 4.5 mm into where finger 1 is at GI (a reconstruction error beside the pad),
    and GI slid 4 cm along x, away from the bulge."""
    box = box_cloud(3000)
    g = np.array([-0.02, -0.0195, -0.045])  # below the box, beside finger 1
    bump = g + np.array([[dx, 0.0, dz] for dx in (-0.009, -0.007, -0.005) for dz in (-0.003, 0.0, 0.003)])
    cloud = type(box)(np.r_[box.points, bump], np.r_[box.normals, np.tile([0.0, -1.0, 0.0], (len(bump), 1))])
    return cloud, Grasp(GI.g1 + [0.04, 0, 0], GI.g2 + [0.04, 0, 0], GI.q_wxyz)


def test_a_held_initial_grasp_the_cloud_puts_in_collision_is_trusted_only_with_held_start():
    """A completed cloud bulges 4.5 mm into where finger 1 is (a reconstruction error beside the pad):
    the planner refuses that grasp as the initial one, but with held_start (the closed loop's replans:
    the grasp is measured, the gripper is there) it plans from it; a desired grasp there is still
    refused. Catches held_start ignored, or applied to the desired grasp too."""
    cloud, slid = bulged_box()
    dmg = new_dmg(cloud, DMGParams())
    with pytest.raises(GraspError, match="initial grasp's gripper collides"):
        plan(dmg, GI, slid)
    held = new_dmg(cloud, DMGParams(held_start=True))
    res = plan(held, GI, slid)
    assert res.success, res.message
    with pytest.raises(GraspError, match="desired grasp's gripper collides"):
        plan(held, slid, GI)


def test_the_closed_loops_in_process_replanner_trusts_the_held_grasp_and_restores_the_graphs_params():
    """feedback.replanner (the benches' closed loop) asks as executor_node does: from the bulged cloud's
    grasp it plans (held_start) where plain plan() refuses, and dmg keeps its own params for later
    requests. Catches a replanner without held_start (the closed-loop bench's can 7: its measured grasp
    refused) or one that leaves held_start set on the graph."""
    from dmg_executor.feedback import replanner

    cloud, slid = bulged_box()
    dmg = new_dmg(cloud, DMGParams())
    motions = replanner(dmg)(GI, slid)
    assert motions and motions[0].type == "translation"
    assert dmg.params.held_start is False
    with pytest.raises(GraspError, match="initial grasp's gripper collides"):
        plan(dmg, GI, slid)


def test_plan_stops_at_its_budget_and_a_working_copy_leaves_the_original():
    dmg = new_dmg(box_cloud(3000), DMGParams())
    assert plan(dmg, GI, GD).success
    _, before = graph_arrays(dmg)
    copy = working_copy(dmg)
    spent = plan(copy, GI, FAR, budget_s=0.0)  # spent before the first iteration
    assert not spent.success and spent.stats["stopped"] and spent.stats["iterations"] == 0
    assert spent.message.startswith("time budget of 0 s exceeded")
    cancelled = plan(working_copy(dmg), GI, FAR, cancelled=lambda: True)
    assert not cancelled.success and "shutting down" in cancelled.message
    grown = plan(copy, GI, FAR)
    assert grown.success and grown.stats["iterations"] > 0 and len(copy.nodes) > len(dmg.nodes)
    _, after = graph_arrays(dmg)
    assert before.keys() == after.keys() and all(np.array_equal(before[k], after[k]) for k in before)


def test_a_working_copy_keeps_its_nodes_when_the_original_grows():
    """The nodes are shared until one graph changes one (Graph.own): either way the other is untouched."""
    dmg = new_dmg(box_cloud(3000), DMGParams())
    assert plan(dmg, GI, GD).success
    copy = working_copy(dmg)
    _, before = graph_arrays(copy)
    grown = plan(dmg, GI, FAR)
    assert grown.success and grown.stats["iterations"] > 0 and len(dmg.nodes) > len(copy.nodes)
    _, after = graph_arrays(copy)
    assert before.keys() == after.keys() and all(np.array_equal(before[k], after[k]) for k in before)


def test_bad_node_parameters_stop_the_start_and_are_refused_at_run_time(
    launch_node, call, tmp_path, ros_domain
):
    for bad, why in (
        ("be:=2.7", "be=2.7 is not a whole number"),
        ("request_timeout_s:=0.0", "request_timeout_s=0 s is out of range"),
        ("executor_threads:=1", "executor_threads=1 is out of range"),
    ):
        out = subprocess.run(
            [
                str(Path(sys.executable).parent / "planner_node"),
                "--ros-args",
                "-p",
                f"graph_dir:={tmp_path}",
                "-p",
                bad,
            ],
            capture_output=True,
            text=True,
            timeout=120,
            env=ros_domain,  # the test run's private domain, loopback only
        )
        assert out.returncode == 2 and why in out.stderr and "Traceback" not in out.stderr, (bad, out.stderr)

    node = launch_node(
        [
            "planner_node",
            "--ros-args",
            "-p",
            f"graph_dir:={tmp_path}",
            "-p",
            "le:=0.01",
            "-p",
            "request_timeout_s:=5",
        ],
        ready_service=(PlanInHand, PLAN),
    )  # an int for a float parameter is fine
    setp = "/dmg_planner/set_parameters"

    def set_param(name: str, value) -> SetParameters.Response:
        return call(
            SetParameters,
            setp,
            SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]),
        )

    refused = set_param("zeta", -1.0).results[0]
    assert not refused.successful and "zeta=-1 m is out of range" in refused.reason
    assert not set_param("executor_threads", 4).results[0].successful  # read only
    assert set_param("request_timeout_s", 2.5).results[0].successful
    assert set_param("max_it", 300).results[0].successful
    assert call(PlanInHand, PLAN, request("box", box_cloud(2000))).success
    assert node.proc.poll() is None


@pytest.mark.parametrize("name", sorted(RANGES))
def test_every_range_end_plans_or_refuses_without_a_crash(name):
    """No value inside the ranges raises IndexError, OverflowError or the like (be=inf used to)."""
    cloud = box_cloud(1500)
    for value in RANGES[name]:
        try:
            dmg = new_dmg(cloud, DMGParams().replace(**{name: value}))
            plan(dmg, GI, GD, budget_s=1.0)
            plan(working_copy(dmg), GI, FAR, budget_s=1.0)
        except PlannerError:  # a grasp that no longer fits (palm_margin 20 mm): refused with the reason
            pass

"""A stored graph that cannot serve a new start is grown afresh (planner.plan_reusing), as planner_node
and the closed loop's replans do.

The scene is the demo's (scripts/demo.py): the true hammer in the holding gripper's frame, slide 3 cm
along the handle and turn 20 degrees; the replan starts 1 cm along the slide, as a measured grasp does.
"""

from __future__ import annotations

import sys

import numpy as np
from conftest import ROOT

from dmg_executor.sim import HeldObjectSim
from dmg_planner.cloud import ObjectCloud
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan, plan_reusing, working_copy
from dmg_planner.replay import replay

sys.path.insert(0, str(ROOT / "scripts"))
from demo import PARTIAL, demo_task  # noqa: E402  (the demo's task, defined once)


def _scene():
    """The true hammer's surface in the holding gripper's frame, the demo's Gi and Gd, and the
    replan's start G, 1 cm along the slide."""
    sim = HeldObjectSim()
    T = sim.tcp_T_object
    P, N = sim.shape.sample_surface(20000, rng=0)
    truth = ObjectCloud(P @ T[:3, :3].T + T[:3, 3], N @ T[:3, :3].T)
    Gi, Gd = demo_task()
    return truth, Gi, Gd, Grasp(Gi.g1 + [-0.01, 0, 0], Gi.g2 + [-0.01, 0, 0], Gi.q_wxyz)


def _described(motions) -> list:
    """Each motion's type and its numbers (finger 1's end or the angle), to 1e-9."""
    return [
        (m.type, np.round(m.finger1 if m.type == "translation" else m.angle, 9).tolist()) for m in motions
    ]


def _worn_out_graph(cloud: ObjectCloud, Gi: Grasp, Gd: Grasp):
    """The demo task's graph, then what a stored graph can come to around a new start: every node
    expanded already and its edges dropped (pushes no pusher could press from earlier starts)."""
    dmg = new_dmg(cloud, DMGParams().replace(**PARTIAL))
    assert plan(dmg, Gi, Gd, "certainty").success
    for a, b in list(dmg.edges):
        dmg.drop_edge(a, b)
    dmg.visited |= set(range(len(dmg.nodes)))
    dmg.queue.clear(), dmg.queue_single.clear(), dmg.backlog.clear()
    return dmg


def test_a_stored_graph_without_a_path_from_a_new_start_is_grown_afresh():
    """Catches: plan_reusing answering with the stored graph's failure (no fallback), a fallback that
    loses the request's parameters, or a fresh graph's plan that is not the plan a new graph gives."""
    truth, Gi, Gd, G = _scene()
    stored = _worn_out_graph(truth, Gi, Gd)

    alone = plan(working_copy(stored), G, Gd, "certainty")
    assert not alone.success  # the stored graph alone has no path from G

    res, graph = plan_reusing(working_copy(stored), G, Gd, "certainty")
    assert res.success and res.stats["regrown"], res.message
    assert "grown afresh" in res.message
    assert graph.params == stored.params and len(graph.nodes) < len(stored.nodes)
    new = plan(new_dmg(truth, stored.params), G, Gd, "certainty")
    assert _described(res.motions) == _described(new.motions)
    rr = replay(truth, GripperModel.from_config(), G, Gd, res.motions)
    assert rr.valid, rr.problems

    again, same = plan_reusing(graph, G, Gd, "certainty")  # the graph it returned serves the next replan
    assert again.success and not again.stats["regrown"] and same is graph


def test_planner_node_answers_from_a_graph_grown_afresh_and_stores_it(launch_node, call, tmp_path):
    """planner_node on a stored graph (LOADed, no cloud in the request) that has no path from the
    request's start: the answer is the fresh graph's plan, and the fresh graph replaces the stored one.
    Catches planner_node planning with plan() alone, or keeping the worn-out graph."""
    from dmg_msgs.srv import ManageGraphs, PlanInHand
    from dmg_planner.graph_file import write_graph
    from dmg_planner.planner_node import grasp_to_msg

    truth, Gi, Gd, G = _scene()
    stored = _worn_out_graph(truth, Gi, Gd)
    (tmp_path / "exports").mkdir()
    with open(tmp_path / "exports" / "hammer.dmg.npz", "wb") as f:
        write_graph(stored, f)
    plan_srv, graphs_srv = "/dmg_planner/plan", "/dmg_planner/manage_graphs"
    launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path}"], ready_service=(PlanInHand, plan_srv)
    )
    load = ManageGraphs.Request(operation=ManageGraphs.Request.LOAD, object_id="hammer", path="hammer")
    assert call(ManageGraphs, graphs_srv, load).success
    req = PlanInHand.Request(object_id="hammer", criterion=PlanInHand.Request.CRITERION_CERTAINTY)
    req.initial_grasp, req.desired_grasp = grasp_to_msg(G), grasp_to_msg(Gd)
    answer = call(PlanInHand, plan_srv, req)
    assert answer.success and "grown afresh" in answer.message, answer.message
    listed = call(ManageGraphs, graphs_srv, ManageGraphs.Request(operation=ManageGraphs.Request.LIST))
    assert list(listed.object_ids) == ["hammer"] and listed.stats[0].nodes < len(stored.nodes)
    again = call(PlanInHand, plan_srv, req)  # the stored graph is the fresh one now
    assert again.success and again.stats.reused and "grown afresh" not in again.message

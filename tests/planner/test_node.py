"""planner_node across processes: plans, reuses its graph (also after a restart), survives bad requests."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dmg_msgs.msg import Grasp as GraspMsg
from dmg_msgs.msg import InHandMotion
from dmg_msgs.srv import ManageGraphs, PlanInHand
from dmg_planner.geometry import axis_angle_matrix, matrix_to_quat
from dmg_planner.graph_file import write_graph
from dmg_planner.grasp import Grasp
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan, working_copy
from dmg_planner.planner_node import grasp_to_msg
from dmg_planner.pointcloud2 import arrays_to_msg, msg_to_arrays

from .helpers import box_cloud, uncertain_patch_box

PLAN = "/dmg_planner/plan"
GRAPHS = "/dmg_planner/manage_graphs"
GI = Grasp([-0.02, -0.015, -0.01], [-0.02, 0.015, -0.01], [1, 0, 0, 0])
GD = Grasp(
    [0.02, -0.015, 0.01], [0.02, 0.015, 0.01], matrix_to_quat(axis_angle_matrix([0, 1, 0], -np.pi / 2))
)


def request(object_id: str, cloud=None, gi: Grasp = GI, gd: Grasp = GD) -> PlanInHand.Request:
    req = PlanInHand.Request(
        object_id=object_id, initial_grasp=grasp_to_msg(gi), desired_grasp=grasp_to_msg(gd)
    )
    if cloud is not None:
        req.cloud = arrays_to_msg(cloud.points, cloud.normals, cloud.f)
    return req


def test_pointcloud2_round_trip():
    c = box_cloud(500)
    P, N, F = msg_to_arrays(arrays_to_msg(c.points, c.normals, np.full(len(c), 0.5)))
    assert np.allclose(P, c.points, atol=1e-7) and np.allclose(N, c.normals, atol=1e-6)
    assert np.allclose(F, 0.5)
    P2, N2, F2 = msg_to_arrays(arrays_to_msg(c.points))
    assert N2 is None and F2 is None and P2.shape == (500, 3)


def test_plan_reuse_restart_and_bad_requests(launch_node, call, tmp_path):
    argv = ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path}"]
    node = launch_node(argv, ready_service=(PlanInHand, PLAN))
    cloud = box_cloud(5000)

    first = call(PlanInHand, PLAN, request("box", cloud))
    assert first.success, first.message
    assert not first.stats.reused and first.stats.expansions > 0 and first.stats.nodes > 4
    kinds = {m.type for m in first.motions}
    assert kinds == {0, 1}  # rotations and translations
    assert abs(first.final_grasp.finger1.x - 0.02) < 1e-6 and abs(first.final_grasp.finger1.z - 0.01) < 1e-6

    again = call(PlanInHand, PLAN, request("box"))  # no cloud: the stored graph
    assert again.success and again.stats.reused and again.stats.expansions == 0

    listed = call(ManageGraphs, GRAPHS, ManageGraphs.Request(operation=ManageGraphs.Request.LIST))
    assert list(listed.object_ids) == ["box"] and listed.stats[0].nodes == again.stats.nodes
    stored = (tmp_path / "box.dmg.npz").read_bytes()

    # bad requests: success=False with a message, and the stored graph untouched
    unknown = call(PlanInHand, PLAN, request("never_seen"))
    assert not unknown.success and "never_seen" in unknown.message
    off = call(
        PlanInHand, PLAN, request("box", gd=Grasp([0.02, -0.05, 0.01], [0.02, 0.015, 0.01], [1, 0, 0, 0]))
    )
    assert not off.success and "off the object" in off.message
    odd = request("box")
    odd.desired_grasp = GraspMsg(finger1=odd.desired_grasp.finger1, finger2=odd.desired_grasp.finger2)
    odd.desired_grasp.orientation.w = 0.5
    bad_q = call(PlanInHand, PLAN, odd)
    assert not bad_q.success and "not unit" in bad_q.message
    nan_cloud = box_cloud(300)
    nan_cloud.points[3] = np.nan
    nan = call(PlanInHand, PLAN, request("box", nan_cloud))
    assert not nan.success and "non-finite" in nan.message
    empty = request("other")
    empty.cloud = arrays_to_msg(np.zeros((0, 3)))
    assert not call(PlanInHand, PLAN, empty).success
    bad_param = request("box")
    bad_param.parameter_names, bad_param.parameter_values = ["no_such"], [1.0]
    assert "unknown planner parameter" in call(PlanInHand, PLAN, bad_param).message
    assert (tmp_path / "box.dmg.npz").read_bytes() == stored
    assert node.proc.poll() is None

    # a restart finds the graph on disk and plans on it without growing
    assert node.stop() == 0
    launch_node(argv, ready_service=(PlanInHand, PLAN))
    after = call(PlanInHand, PLAN, request("box"))
    assert after.success and after.stats.reused and after.stats.expansions == 0

    # a new cloud of the known object updates the stored graph instead of starting over
    updated = call(PlanInHand, PLAN, request("box", box_cloud(5000, seed=3)))
    assert updated.success and updated.stats.reused and updated.stats.nodes >= 0.8 * after.stats.nodes


def test_the_certainty_criterion_reaches_the_search_and_overrides_stay_with_their_request(
    launch_node, call, tmp_path
):
    """Planted bugs caught: the request's criterion ignored (always the shortest path) or mapped the
    wrong way, or the most certain path straightened across the patch afterwards (params.shortcut in the
    working tree of this writing: its straight push reports certainty 0.95 over f 0.05); a request's
    parameter overrides left on the stored graph (its file's header, the next request) or on the
    node's parameters (the next request plans with max_it=1)."""
    cloud, Gi, Gd = uncertain_patch_box()
    dmg = new_dmg(cloud)  # grown over the whole box: a way around the patch exists
    dmg.grow(dmg.add_task(Gi, Gd), solved=lambda: False, max_it=300)
    (tmp_path / "exports").mkdir()
    with open(tmp_path / "exports" / "patch.dmg.npz", "wb") as f:
        write_graph(dmg, f)
    launch_node(
        ["planner_node", "--ros-args", "-p", f"graph_dir:={tmp_path}"], ready_service=(PlanInHand, PLAN)
    )
    load = ManageGraphs.Request(operation=ManageGraphs.Request.LOAD, object_id="patch", path="patch")
    assert call(ManageGraphs, GRAPHS, load).success

    answers = {}
    for criterion in (PlanInHand.Request.CRITERION_SHORTEST, PlanInHand.Request.CRITERION_CERTAINTY):
        req = request("patch", None, Gi, Gd)
        req.criterion = criterion
        answers[criterion] = call(PlanInHand, PLAN, req)
        assert answers[criterion].success and answers[criterion].stats.reused, answers[criterion].message
    short = answers[PlanInHand.Request.CRITERION_SHORTEST]
    sure = answers[PlanInHand.Request.CRITERION_CERTAINTY]
    for answer, criterion in ((short, "shortest"), (sure, "certainty")):  # each as the core plans it
        core = plan(working_copy(dmg), Gi, Gd, criterion)
        assert len(answer.motions) == len(core.motions)
        for m, c in zip(answer.motions, core.motions, strict=True):
            if c.type == "rotation":
                assert m.type == InHandMotion.ROTATION and m.angle == pytest.approx(c.angle)
            else:
                assert m.type == InHandMotion.TRANSLATION
                assert [m.finger1.x, m.finger1.y, m.finger1.z] == pytest.approx(c.finger1, abs=1e-9)
        assert answer.certainty == pytest.approx(core.certainty)

    def crosses_the_patch(answer) -> bool:
        """Whether finger 1 slides over the uncertain patch (|x|, |z| < 12 mm) on some translation."""
        at, crossed = np.asarray(Gi.g1), False
        for m in answer.motions:
            if m.type == InHandMotion.TRANSLATION:
                to = np.array([m.finger1.x, m.finger1.y, m.finger1.z])
                on = at + np.linspace(0, 1, 50)[:, None] * (to - at)
                crossed |= bool(np.any((np.abs(on[:, 0]) < 0.012) & (np.abs(on[:, 2]) < 0.012)))
                at = to
        return crossed

    assert crosses_the_patch(short) and not crosses_the_patch(sure)  # the most certain goes around it

    # overrides: max_it=1 and a wider zeta for one request only
    once = request("box", box_cloud(3000))
    once.parameter_names, once.parameter_values = ["max_it", "zeta"], [1.0, 0.005]
    first = call(PlanInHand, PLAN, once)
    assert not first.success and "max_it=1" in first.message, first.message
    header = json.loads(np.load(tmp_path / "box.dmg.npz")["header"].tobytes())
    defaults = DMGParams()
    assert (header["params"]["max_it"], header["params"]["zeta"]) == (defaults.max_it, defaults.zeta)
    after = call(PlanInHand, PLAN, request("box"))  # no overrides: the node's max_it again
    assert after.success and after.stats.expansions > 1, after.message

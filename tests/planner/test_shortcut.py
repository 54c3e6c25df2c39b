"""M with the fewest motions along a found path (dmg_planner.shortcut, params.shortcut).

The demo's task (scripts/demo.py: slide the grasp 3 cm along the hammer's handle, turn it by 20
degrees) on the true hammer in the holder's gripper frame and on hammer clouds shaped like the
completed ones (noisy, f 0.5 on the hidden side), every plan replayed on
the TRUE hammer; then each check a shortcut must pass, on a box where one thing at a time blocks
the straight push (the gripper along the way, the surface under it, its push point).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest
from conftest import ROOT

from dmg_executor.sim import HeldObjectSim
from dmg_perception.shapes import ycb_shape
from dmg_planner.cloud import ObjectCloud
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan
from dmg_planner.replay import replay
from dmg_planner.search import Path, to_motions
from dmg_planner.shortcut import fewest_motions
from dmg_planner.tasks import make_tasks

from .helpers import BOX, prism_cloud

sys.path.insert(0, str(ROOT / "scripts"))
from demo import PARTIAL, demo_task  # noqa: E402  (the demo's task, defined once)


@pytest.fixture(scope="module")
def hammer():
    """The true hammer's surface in the holding gripper's frame, where the demo's task is posed."""
    sim = HeldObjectSim()  # the demo's scene: the hammer held 5 cm along its handle
    T = sim.tcp_T_object

    def sample(n: int, seed: int):
        P, N = sim.shape.sample_surface(n, rng=seed)
        return P @ T[:3, :3].T + T[:3, 3], N @ T[:3, :3].T

    return sample


def unshortened(dmg, res, Gi, Gd):
    """M of the same path as the planner made it before the shortcut (merged collinear pushes)."""
    dmg.params = dataclasses.replace(dmg.params, shortcut=False)
    return to_motions(dmg, res.path, Gi, Gd)[0]


def test_the_demo_task_on_the_true_hammer_is_one_push_and_one_turn(hammer):
    """The straight 3 cm slide is one push, not the path's three edges. Catches: no shortcut (the
    unmerged path's 3 translations and a rotation), a turn by another angle, a plan off the hammer."""
    truth = ObjectCloud(*hammer(20000, 0))
    Gi, Gd = demo_task()
    dmg = new_dmg(truth, DMGParams().replace(**PARTIAL))
    res = plan(dmg, Gi, Gd, "certainty")
    assert res.success, res.message
    assert [m.type for m in res.motions] == ["translation", "rotation"]
    assert np.degrees(res.motions[1].angle) == pytest.approx(20.0, abs=1e-6)
    rr = replay(truth, GripperModel.from_config(), Gi, Gd, res.motions)
    assert rr.valid, rr.problems
    assert rr.err_p_cm < 1e-6 and rr.err_o_percent < 1e-6
    dmg.params = dataclasses.replace(dmg.params, merge_pushes=False)
    assert len(unshortened(dmg, res, Gi, Gd)) == 4  # the path's own edges: 3 pushes and the turn


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_the_demo_task_on_a_completed_like_hammer_takes_fewer_motions(hammer, seed):
    """On a hammer cloud as completion leaves it (noisy, f 0.5 on the hidden side, the handle's end
    filled in), the planner's path takes three pushes along the handle and the turn edge by edge; the
    shortcut plan is one push and the demo's 20 degree turn and replays valid on the TRUE hammer.
    Catches: a shortcut that keeps every edge, two turns not merged into one, a shortcut through the
    gripper or off the true surface."""
    rng = np.random.default_rng(seed)
    P, N = hammer(12000, seed + 1)
    hidden = P[:, 2] < 0  # the side away from a camera above
    P = P + rng.normal(0, 0.0015, P.shape) * np.where(hidden, 1.0, 0.5)[:, None]
    cloud = ObjectCloud(P, None, np.where(hidden, 0.5, 0.9))
    truth = ObjectCloud(*hammer(20000, 0))
    Gi, Gd = demo_task()
    dmg = new_dmg(cloud, DMGParams().replace(**PARTIAL))
    res = plan(dmg, Gi, Gd, "certainty")
    assert res.success, res.message
    dmg.params = dataclasses.replace(dmg.params, merge_pushes=False)
    before = unshortened(dmg, res, Gi, Gd)
    assert len(res.motions) < len(before)
    assert [m.type for m in res.motions] == ["translation", "rotation"]
    assert np.degrees(res.motions[1].angle) == pytest.approx(20.0, abs=1e-6)
    rr = replay(truth, GripperModel.from_config(), Gi, Gd, res.motions)
    assert rr.valid, rr.problems
    assert rr.err_p_cm < 1e-6 and rr.err_o_percent < 1e-6


def box_path(cloud: ObjectCloud, detour_z: float = -0.025):
    """A DMG on the box with the nodes of Gi (x = -25 mm), Gd (x = +25 mm) and a grasp below the
    straight way (x = 0, z = detour_z), edges Gi -> detour -> Gd made by OnlineDMG.connect ((3), (4),
    Theta; tnp 0.6 lets the diagonal pushes pass (3); without the pusher's reach, which refuses the
    detour's first push: it would carry the pusher's pad under the holding fingers), and that path
    (finger 1 principal)."""
    dmg = new_dmg(cloud, DMGParams(tnp=0.6, pusher_reach=False))
    Gi = Grasp([-0.025, -0.015, 0.0], [-0.025, 0.015, 0.0], [1, 0, 0, 0])
    Gd = Grasp([0.025, -0.015, 0.0], [0.025, 0.015, 0.0], [1, 0, 0, 0])
    Gb = Grasp([0.0, -0.015, detour_z], [0.0, 0.015, detour_z], [1, 0, 0, 0])
    task = dmg.add_task(Gi, Gd)
    b1, b2 = dmg.grasp_nodes(Gb, desired=False)
    assert dmg.connect([(task.ni1, b1), (b1, task.nd1)]) == [True, True]
    nodes = [task.ni1, b1, task.nd1]
    path = Path(nodes, [dmg.nodes[n].p_opp for n in nodes], 1, 0.0, 0.0)
    return dmg, path, Gi, Gd


def box_points(n: int = 12000) -> tuple[np.ndarray, np.ndarray]:
    from dmg_perception.shapes import make_box

    return make_box(*BOX).sample_surface(n, rng=0)


def test_a_straight_push_replaces_a_detour_on_a_clean_box():
    """Catches: shortcuts never taken, or taken without the path's grasps as their ends."""
    dmg, path, Gi, Gd = box_path(ObjectCloud(*box_points()))
    M, final = fewest_motions(dmg, path, Gi, Gd)
    assert [m.type for m in M] == ["translation"]
    assert np.allclose(M[0].finger1, Gd.g1) and np.allclose(M[0].finger2, Gd.g2)
    assert np.allclose(M[0].push_direction, [-1, 0, 0])
    assert np.allclose(dmg.cloud.points[dmg.cloud.nearest(M[0].push_point)[1][0]][0], BOX[0] / 2, atol=0.002)
    assert replay(dmg.cloud, dmg.gripper, Gi, Gd, M).valid


def test_the_last_turn_reaches_the_desired_angle_free_in_its_own_bin_at_the_goal_node():
    """Gi's approach lies 3.5 degrees below a Theta bin's centre of the goal node's frame and Gd's 3.5
    above it, 7 degrees on: both in that bin, the only one free at the goal node. The plan slides to
    Gd and turns by the 7 degrees. Catches the desired angle read at the grid state nearest to it
    (10 degrees from Gi: the next bin, blocked), which ended the plan at Gi's angle, 7 degrees off
    (a closed-loop correction then kept missing by 4 % of err_o)."""
    from dmg_planner.geometry import axis_angle_matrix, matrix_to_quat

    dmg = new_dmg(ObjectCloud(*box_points()), DMGParams(pusher_reach=False))
    step = np.radians(dmg.params.theta_step_deg)
    y = np.array([0.0, 1.0, 0.0])  # the grasp line; its frame's angle zero is the object's z
    qi, qd = (matrix_to_quat(axis_angle_matrix(y, a * step)) for a in (-0.35, 0.35))
    Gi = Grasp([-0.025, -0.015, 0.0], [-0.025, 0.015, 0.0], qi)
    Gd = Grasp([0.025, -0.015, 0.0], [0.025, 0.015, 0.0], qd)
    task = dmg.add_task(Gi, Gd)
    assert dmg.connect([(task.ni1, task.nd1)]) == [True]
    goal = dmg.nodes[task.nd1]
    assert dmg.angle_bin(goal, Gi.R[:, 2]) == dmg.angle_bin(goal, Gd.R[:, 2]) == 0
    goal.Theta = np.zeros_like(goal.Theta)
    goal.Theta[0] = True  # only the bin of both approaches is free at the goal node
    path = Path([task.ni1, task.nd1], [Gi.g2, Gd.g2], 1, 0.0, 0.0)
    M, final = fewest_motions(dmg, path, Gi, Gd)
    assert [m.type for m in M] == ["translation", "rotation"], M
    assert np.isclose(M[1].angle, 0.7 * step)
    assert np.allclose(final.R, Gd.R, atol=1e-9)


def test_a_post_the_finger_would_sweep_through_keeps_the_detour():
    """A few points 4 mm outside the -y face at x = 0, z = -10 mm: in finger 1's way while it slides
    straight at z = 0, clear of it at the three grasps. Catches: Theta not checked along the way."""
    P, N = box_points()
    g = np.stack(np.meshgrid(np.linspace(-2e-3, 2e-3, 5), np.linspace(-2e-3, 2e-3, 5)), -1).reshape(-1, 2)
    post = np.c_[g[:, 0], np.full(len(g), -BOX[1] / 2 - 0.004), -0.010 + g[:, 1]]
    cloud = ObjectCloud(np.r_[P, post], np.r_[N, np.tile([0.0, -1.0, 0.0], (len(post), 1))])
    dmg, path, Gi, Gd = box_path(cloud)
    M, _ = fewest_motions(dmg, path, Gi, Gd)
    assert [m.type for m in M] == ["translation", "translation"]
    assert M[0].finger1[2] == pytest.approx(-0.025)


def test_a_hole_under_the_straight_way_keeps_the_detour():
    """The -y face has no points within 8 mm of (x, z) = (0, 0): finger 1 would slide over a hole.
    Catches: the swept contacts not checked against the surface."""
    P, N = box_points()
    hole = (P[:, 1] < -BOX[1] / 2 + 1e-6) & (np.hypot(P[:, 0], P[:, 2]) < 0.008)
    dmg, path, Gi, Gd = box_path(ObjectCloud(P[~hole], N[~hole]))
    M, _ = fewest_motions(dmg, path, Gi, Gd)
    assert [m.type for m in M] == ["translation", "translation"]


def test_no_push_point_straight_ahead_keeps_the_detour():
    """The +x face has no points within 10 mm of z = 0, where the straight push's ray from the grasp
    centre leaves the box (as the completed hammer lacks its handle's end cap); the detour's pushes
    press elsewhere. Catches: a shortcut without a push point that passes (3)."""
    P, N = box_points()
    gone = (P[:, 0] > BOX[0] / 2 - 1e-6) & (np.abs(P[:, 2]) < 0.010)
    dmg, path, Gi, Gd = box_path(ObjectCloud(P[~gone], N[~gone]))
    M, _ = fewest_motions(dmg, path, Gi, Gd)
    assert [m.type for m in M] == ["translation", "translation"]


def test_a_push_point_failing_the_motion_cone_keeps_the_detour():
    """The box's +x end is a wedge (apex at x = 80 mm): the straight push presses on it 57 degrees from
    the push direction, |n . t| = 0.55 < tnp = 0.6, while the detour's second push presses on the
    wedge's upper face nearly head-on. Catches: a shortcut whose push point fails (3)."""
    x0, z0 = BOX[0] / 2, BOX[2] / 2
    cloud = prism_cloud([(-x0, -z0), (0.025, -z0), (0.080, 0.0), (0.025, z0), (-x0, z0)], BOX[1], 12000)
    dmg, path, Gi, Gd = box_path(cloud)
    M, _ = fewest_motions(dmg, path, Gi, Gd)
    assert [m.type for m in M] == ["translation", "translation"]


def test_table_one_box_tasks_never_take_more_motions_and_never_turn_twice_in_a_row():
    """Table I's gelatin box tasks (the first 5 of bench_planner's seed 0): M never has more motions than
    the unshortened M of the same path, never two rotations in a row, replays valid on the box and
    reaches Gd exactly. Catches: rotations not merged, a worse search than the edge-by-edge one."""
    gripper = GripperModel.from_config()
    P, N = ycb_shape("gelatin_box").sample_surface(20000, rng=1)
    fewer = 0
    for T in make_tasks(P, N, 5, 0, gripper):
        cloud = T.cloud()
        dmg = new_dmg(cloud, DMGParams(), gripper)
        res = plan(dmg, T.Gi, T.Gd, "shortest")
        if not res.success:
            continue
        before = unshortened(dmg, res, T.Gi, T.Gd)
        assert len(res.motions) <= len(before)
        fewer += len(res.motions) < len(before)
        kinds = [m.type for m in res.motions]
        assert ("rotation", "rotation") not in set(zip(kinds[:-1], kinds[1:], strict=True))
        rr = replay(cloud, gripper, T.Gi, T.Gd, res.motions)
        assert rr.valid, rr.problems
        assert rr.err_p_cm < 1e-6 and rr.err_o_percent < 1e-3
    assert fewer >= 3


def _described(motions):
    return [
        (m.type, np.round(np.r_[m.finger1 if m.type == "translation" else m.angle], 9).tolist())
        for m in motions
    ]


def test_a_replan_reusing_the_graphs_memo_gives_the_plan_a_fresh_one_gives():
    """The shortcut search keeps what a straight push's geometry and its free angles come to in the
    graph's memo, shared with working copies (a replan on a stored graph reuses it). A replan then
    gives the same M as one with an empty memo, also with a request's override that changes what a
    shortcut may do (tnp 0.3 and 0.97: looser and stricter pushes, (3); each changes M on two of these
    tasks). Catches a memo key without a parameter it
    depends on (the override would get the default's shortcuts) or results that differ from fresh ones."""
    from dmg_planner.planner import working_copy

    gripper = GripperModel.from_config()
    P, N = ycb_shape("gelatin_box").sample_surface(20000, rng=1)
    checked = 0
    for T in make_tasks(P, N, 5, 0, gripper):
        dmg = new_dmg(T.cloud(), DMGParams(), gripper)
        if not plan(dmg, T.Gi, T.Gd, "shortest").success:
            continue
        for params in (dmg.params, dmg.params.replace(tnp=0.3), dmg.params.replace(tnp=0.97)):
            warm = working_copy(dmg)
            warm.params = params
            fresh = working_copy(dmg)
            fresh.params, fresh._memo = params, {}
            a, b = plan(warm, T.Gi, T.Gd, "shortest"), plan(fresh, T.Gi, T.Gd, "shortest")
            assert a.success == b.success and _described(a.motions) == _described(b.motions)
            checked += 1
    assert checked >= 9

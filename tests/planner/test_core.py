"""Planner core against geometry one can check by hand on a box (object frame: grasp across y)."""

from __future__ import annotations

import numpy as np
import pytest

from dmg_planner.cloud import ObjectCloud
from dmg_planner.dmg import motion_cone_ok
from dmg_planner.exceptions import CloudError, GraspError
from dmg_planner.geometry import axis_angle_matrix, err_o_percent, matrix_to_quat, reference_direction
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel, theta_runs
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan
from dmg_planner.replay import replay
from dmg_planner.search import search

from .helpers import BOX, box_cloud, prism_cloud, uncertain_patch_box

Y = np.array([0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def box():
    return box_cloud(6000)


@pytest.fixture(scope="module")
def gripper():
    return GripperModel.from_config()


def theta_at(cloud, gripper, x, z):
    """Theta of finger 1 on the -y face at (x, z); bin k is approach cos(10k) z + sin(10k) x."""
    p = np.array([x, -0.015, z])
    return gripper.free_angles(cloud.collision_points, p, Y, reference_direction(Y)[0], 0.030, 36)


def test_err_o_of_90_degrees_is_54_1():
    q = matrix_to_quat(axis_angle_matrix([0, 0, 1], np.pi / 2))
    assert err_o_percent([1, 0, 0, 0], q) == pytest.approx(54.1, abs=0.05)
    assert err_o_percent(q, -q) == pytest.approx(0.0)


def test_theta_at_the_centre_keeps_the_palm_off_the_long_sides(box, gripper):
    free = theta_at(box, gripper, 0.0, 0.0)
    # palm towards -z or +z: the face reaches 36.6 mm < 38 mm behind the fingertip -> free
    assert free[0] and free[18]
    # palm towards -x or +x: 44.6 mm of face behind the fingertip -> blocked
    assert not free[9] and not free[27]
    assert len(theta_runs(free)) == 2


def test_theta_near_an_edge_opens_towards_the_edge(box, gripper):
    free = theta_at(box, gripper, 0.040, 0.0)
    assert free[27]  # approach -x, palm over the near edge (4.6 mm of face)
    assert not free[9]  # approach +x, palm over 84.6 mm of face
    assert free.sum() > theta_at(box, gripper, 0.0, 0.0).sum()


def test_push_point_is_on_the_face_a_pusher_can_press_and_motion_cone(box):
    """Fingertips moving by t = +x over the box: the box moves by -x in the gripper, so it is pressed at
    its +x face (outward normal +x, against the push direction -x)."""
    params = DMGParams()
    p1, p2 = np.array([[0.0, -0.015, 0.0]]), np.array([[0.0, 0.015, 0.0]])
    t = np.array([[0.012, 0.0, 0.0]])
    pp = box.push_point(p1, p2, t)
    assert pp[0] >= 0
    assert box.points[pp[0], 0] == pytest.approx(0.0446, abs=0.002)
    assert box.normals[pp[0]] @ np.array([1.0, 0, 0]) > 0.99
    assert motion_cone_ok(box, params, pp, t)[0]
    diag = np.array([[0.012, 0.0, 0.012]])
    pp_d = box.push_point(p1, p2, diag)  # hits the +z face: |n . t| = 0.71 < tnp = 0.8
    assert box.points[pp_d[0], 2] == pytest.approx(0.03655, abs=0.002)
    assert not motion_cone_ok(box, params, pp_d, diag)[0]
    assert motion_cone_ok(box, params.replace(tnp=0.7), pp_d, diag)[0]


def test_opposite_point_is_across_the_box(box):
    j = box.opposite(np.array([[0.01, -0.015, 0.01]]), Y, 0.07)[0]
    assert box.points[j, 1] == pytest.approx(0.015, abs=1e-6)
    assert np.hypot(box.points[j, 0] - 0.01, box.points[j, 2] - 0.01) < box.hit_radius


def test_points_within_a_radius_are_every_point_that_close_and_no_other(box):
    rng = np.random.default_rng(3)
    P = box.points
    for p, r in [(P[0], 0.004), (P[77] + 0.002, 0.012), (P[5], 0.03), (np.zeros(3), 0.02), (P[9], 1.0)]:
        want = np.flatnonzero(np.linalg.norm(P - p, axis=1) <= r)
        assert np.array_equal(box.within(p, r), want), (p, r)
    far = box.hi + 0.05  # outside the cloud's box: nothing, not an index error
    assert len(box.within(far, 0.01)) == 0
    for p in P[rng.integers(0, len(P), 50)] + rng.normal(0, 0.005, (50, 3)):
        r = rng.uniform(0.001, 0.04)
        assert np.array_equal(box.within(p, r), np.flatnonzero(np.linalg.norm(P - p, axis=1) <= r))


def test_edge_exists_in_one_direction_only():
    # left side vertical (normal -x), right side slanted 50 degrees (|n . x| = 0.77 < 0.8); fingertips
    # moving by t = +x need the prism pushed towards -x at its slanted right side: refused
    cloud = prism_cloud([(-0.04, -0.03), (0.04, -0.03), (-0.01, 0.03), (-0.04, 0.03)], 0.030)
    dmg = new_dmg(cloud)
    A = dmg.create_nodes(np.array([-0.010, -0.015, 0.0]), Y)
    B = dmg.create_nodes(np.array([0.002, -0.015, 0.0]), Y)
    a, b = next((a, b) for a in A for b in B if dmg.overlap(a, b))  # the runs with the palm towards -z
    assert dmg.connect([(a.id, b.id)]) == [True]  # connected: one of the two directions passes (3)
    assert (a.id, b.id) not in dmg.edges  # t = +x, pushed at the slanted face
    assert (b.id, a.id) in dmg.edges  # t = -x, pushed at the vertical face
    assert dmg.comp_of(a.id) == dmg.comp_of(b.id)


def test_components_do_not_merge_across_an_edge(gripper):
    cube = box_cloud(6000, size=(0.03, 0.03, 0.03))
    dmg = new_dmg(cube, DMGParams(max_it=60))
    Gi = Grasp([0.0, -0.015, 0.0], [0.0, 0.015, 0.0], [1, 0, 0, 0])
    # desired across x: on other faces, so the graph keeps growing over the whole cube
    Gd = Grasp.from_frame([-0.015, 0.0, 0.005], [0.015, 0.0, 0.005], [0, 0, 1])
    res = plan(dmg, Gi, Gd)
    assert not res.success
    normals = {}
    for n in dmg.nodes:
        normals.setdefault(dmg.comp_of(n.id), []).append(n.a)
    axes = {tuple(np.round(np.abs(n.a))) for n in dmg.nodes}
    assert len(axes) >= 2, "the graph should have spread to more than one pair of faces"
    for members in normals.values():
        A = np.abs(np.array(members))
        assert np.all(A @ A[0] > 0.95), "a component spans faces with different normals"
    for a, b in dmg.edges:
        assert abs(dmg.nodes[a].a @ dmg.nodes[b].a) > 0.95


def test_plan_on_the_box_with_a_90_degree_rotation_replays(box):
    dmg = new_dmg(box)
    Gi = Grasp([-0.02, -0.015, -0.01], [-0.02, 0.015, -0.01], [1, 0, 0, 0])
    # approach -x (palm over the near +x edge), a -90 degree turn about the grasp line
    Gd = Grasp([0.02, -0.015, 0.01], [0.02, 0.015, 0.01], matrix_to_quat(axis_angle_matrix(Y, -np.pi / 2)))
    res = plan(dmg, Gi, Gd)
    assert res.success, res.message
    kinds = [m.type for m in res.motions]
    assert "rotation" in kinds and "translation" in kinds
    turn = sum(m.angle for m in res.motions if m.type == "rotation")
    assert np.cos(turn) == pytest.approx(0.0, abs=0.02) and np.sin(turn) == pytest.approx(-1.0, abs=0.02)
    rr = replay(box, dmg.gripper, Gi, Gd, res.motions)
    assert rr.valid, rr.problems
    assert rr.err_p_cm < 0.56 and rr.err_o_percent < 3.2
    for m in res.motions:
        if m.type == "translation":
            assert abs(m.finger1[1] + 0.015) < 1e-3 and abs(m.finger2[1] - 0.015) < 1e-3
            assert np.linalg.norm(m.push_direction) == pytest.approx(1.0)
    # every push is pressable: the box's true outward normal at the push point (from its size, not
    # from the cloud) opposes the direction the box is pushed in
    moves = [m for m in res.motions if m.type == "translation"]
    assert moves
    for m in moves:
        k = int(np.argmax(np.abs(m.push_point) / (np.array(BOX) / 2)))
        n_true = np.sign(m.push_point[k]) * np.eye(3)[k]
        assert n_true @ m.push_direction < -0.8, (m.push_point, m.push_direction)
    # the second request on the same graph reuses it and grows nothing
    again = plan(dmg, Gi, Gd)
    assert again.success and again.stats["reused"] and again.stats["expansions"] == 0


def test_bad_clouds_are_rejected():
    with pytest.raises(CloudError):
        ObjectCloud(np.zeros((0, 3)))
    P = box_cloud(200).points.copy()
    P[5, 1] = np.nan
    with pytest.raises(CloudError):
        ObjectCloud(P)
    with pytest.raises(CloudError):
        ObjectCloud(np.zeros((100, 2)))


def test_bad_grasps_are_rejected(box):
    with pytest.raises(GraspError, match="not unit"):
        Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0.2, 0, 0])
    with pytest.raises(GraspError):
        Grasp([0, -0.015, np.nan], [0, 0.015, 0], [1, 0, 0, 0])
    dmg = new_dmg(box)
    off = Grasp([0, -0.05, 0], [0, 0.015, 0], [1, 0, 0, 0])
    ok = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])
    with pytest.raises(GraspError, match="off the object"):
        plan(dmg, off, ok)
    tilted = Grasp([0.01, -0.015, 0], [0.01, 0.015, 0], matrix_to_quat(axis_angle_matrix([0, 0, 1], 0.6)))
    with pytest.raises(GraspError, match="grasp line"):
        plan(dmg, ok, tilted)
    wide = Grasp([0, -0.015, 0], [0, 0.075, 0], [1, 0, 0, 0])
    with pytest.raises(GraspError):
        plan(dmg, ok, wide)


def test_a_pure_rotation_needs_no_translation(box):
    dmg = new_dmg(box)
    Gi = Grasp([0.04, -0.015, 0.0], [0.04, 0.015, 0.0], [1, 0, 0, 0])
    Gd = Grasp(Gi.g1, Gi.g2, matrix_to_quat(axis_angle_matrix(Y, np.radians(-90))))  # palm over the +x edge
    res = plan(dmg, Gi, Gd)
    assert res.success, res.message
    assert [m.type for m in res.motions] == ["rotation"]
    assert res.motions[0].angle == pytest.approx(-np.pi / 2)  # the way that stays inside Theta
    rr = replay(box, dmg.gripper, Gi, Gd, res.motions)
    assert rr.valid and rr.err_o_percent < 0.1


def test_a_desired_grasp_near_the_initial_one_is_reached_by_one_push_without_growing(box):
    """A correction of a few mm (the closed loop's replans ask for them): the final approach's direct
    edge is tried from the initial grasp's own nodes, so the plan is one straight slide found before
    any expansion. Bug it catches: only expanded nodes try the final approach, and the path goes out
    to a node le away and back (or, where that node's push cannot be pressed, is not found)."""
    dmg = new_dmg(box)
    # near the +x edge, where the palm clears the box
    Gi = Grasp([0.04, -0.015, 0.0], [0.04, 0.015, 0.0], [1, 0, 0, 0])
    Gd = Grasp([0.035, -0.015, -0.002], [0.035, 0.015, -0.002], [1, 0, 0, 0])
    res = plan(dmg, Gi, Gd)
    assert res.success, res.message
    assert res.stats["iterations"] == 0, res.stats
    assert [m.type for m in res.motions] == ["translation"]
    assert np.allclose(res.motions[0].finger1, Gd.g1) and np.allclose(res.motions[0].finger2, Gd.g2)
    rr = replay(box, dmg.gripper, Gi, Gd, res.motions)
    assert rr.valid and rr.err_p_cm < 0.01, rr


def test_a_desired_grasp_half_a_mm_from_a_stored_one_is_reached_exactly(box):
    """A second request on the same graph whose desired grasp lies 0.5 mm from the first one's (a
    closed-loop correction's target moved onto the line of a slide) ends at its own contacts. Bug it
    catches: the stored desired node reused for it (they were reused within 1 mm), so the plan ends
    0.5 mm off, by a push slanted towards the old node."""
    dmg = new_dmg(box)
    Gi = Grasp([0.0, -0.015, 0.0], [0.0, 0.015, 0.0], [1, 0, 0, 0])
    Gd = Grasp([0.03, -0.015, 0.0], [0.03, 0.015, 0.0], [1, 0, 0, 0])
    assert plan(dmg, Gi, Gd).success
    near = Grasp(Gd.g1 + [0.0, 0.0, 0.0005], Gd.g2 + [0.0, 0.0, 0.0005], Gd.q_wxyz)
    res = plan(dmg, Gi, near)
    assert res.success, res.message
    assert np.linalg.norm(res.final_grasp.g1 - near.g1) < 1e-6, res.final_grasp.g1
    assert replay(box, dmg.gripper, Gi, near, res.motions).valid


def test_the_long_axis_of_a_handle_face_and_none_on_a_square_face(box):
    """ObjectCloud.face_axis: along the bar on a bar's side (what the closed loop's corrections keep
    to, and the planner's expansion direction on a handle), none on the box's broad face."""
    bar = box_cloud(6000, size=(0.2, 0.03, 0.025))
    axis = bar.face_axis(np.array([0.0, -0.015, 0.0]), Y, 0.03, 0.002)
    assert axis is not None and abs(axis[0]) > 0.99, axis
    assert box.face_axis(np.array([0.0, -0.015, 0.0]), Y, 0.03, 0.002) is None


def test_certainty_criterion_avoids_an_uncertain_patch():
    cloud, Gi, Gd = uncertain_patch_box()  # the patch lies across the straight way, on both faces
    dmg = new_dmg(cloud)
    task = dmg.add_task(Gi, Gd)
    dmg.grow(task, solved=lambda: False, max_it=300)  # a graph that covers the faces around the patch
    short, sure = search(dmg, task, "shortest"), search(dmg, task, "certainty")
    assert short is not None and sure is not None

    def f_min(path):
        return min(dmg.nodes[n].f for n in path.nodes)

    assert f_min(short) == pytest.approx(0.05)  # the shortest way crosses the patch
    assert f_min(sure) == pytest.approx(0.9)  # the most certain one goes around it

    def length(path):
        return sum(dmg.edges[e].length for e in zip(path.nodes[:-1], path.nodes[1:], strict=True))

    assert length(sure) > length(short)
    assert sure.certainty / (len(sure.nodes) - 1) > short.certainty / (len(short.nodes) - 1)


def test_ply_without_normals_gets_outward_normals(tmp_path):
    import open3d as o3d

    from dmg_planner.cloud import load_cloud

    truth = box_cloud(4000)
    path = tmp_path / "box.ply"
    o3d.io.write_point_cloud(str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(truth.points)))
    cloud = load_cloud(path)
    agree = np.sum(cloud.normals * truth.normals, axis=1)
    assert np.mean(agree < 0) < 0.01  # outward, not just parallel
    assert np.mean(agree > 0.9) > 0.8  # (k-neighbour normals blur near the edges)
    assert np.allclose(cloud.f, 1.0)


def points_in_yumi_gripper(P: np.ndarray, g1: np.ndarray, R: np.ndarray, w: float) -> int:
    """How many of P lie in the YuMi gripper at finger-1 contact g1, axes R (x, y = grasp line, z = approach),
    opening w: the boxes of robots/yumi/config/gripper.yaml written out here with their numbers (fingers
    22 mm wide, 8 mm deep, 40 mm long; the palm 69 x 83 mm from 40 - 2 mm behind the tips; 2 mm of
    contact tolerance), so that a wrong size inside GripperModel cannot agree with itself."""
    x, y, z = ((P - g1) @ R).T
    finger = (np.abs(x) < 0.011) & (z > -0.040) & (z < 0)
    pads = finger & (((y < -0.002) & (y > -0.008)) | ((y > w + 0.002) & (y < w + 0.008)))
    palm = (np.abs(x) < 0.0345) & (np.abs(y - w / 2) < 0.0415) & (z < -0.038)
    return int(np.count_nonzero(pads | palm))


def test_theta_agrees_with_the_gripper_boxes_written_out(box, gripper):
    """Theta (closed form, all angles at once) against point-in-box tests of the gripper's own sizes.

    Planted bugs caught (which the old comparison with GripperModel.collisions, sharing every size and
    palm_clearance with free_angles, let pass): palm_clearance = finger_length + palm_margin; the
    palm's width and depth swapped; an angle off by one bin."""
    rng = np.random.default_rng(0)
    idx = rng.integers(len(box), size=12)
    p, a = box.points[idx], -box.normals[idx]
    # six openings as wide as the box across the contact (the other finger on the opposite face), six
    # anywhere in 10 to 70 mm (the fingers through the box)
    across = np.asarray(BOX)[np.argmax(np.abs(a), axis=1)] + rng.uniform(0, 0.002, 12)
    r, w = reference_direction(a), np.where(np.arange(12) < 6, across, rng.uniform(0.01, 0.07, 12))
    free = gripper.free_angles_many(box.collision_points, p, a, r, w, 36)
    assert 0.2 < free[:6].mean() < 0.8 and free[6:].any()
    for i in range(12):
        for k in range(36):
            th = np.radians(10 * k)
            z = np.cos(th) * r[i] + np.sin(th) * np.cross(a[i], r[i])
            R = np.c_[np.cross(a[i], z), a[i], z]
            assert free[i, k] == (points_in_yumi_gripper(box.collision_points, p[i], R, w[i]) == 0), (i, k)
            assert gripper.collisions(box.collision_points, p[i], R, w[i]) == points_in_yumi_gripper(
                box.collision_points, p[i], R, w[i]
            )


def test_degenerate_and_oversized_clouds_are_rejected():
    with pytest.raises(CloudError, match="degenerate"):
        ObjectCloud(np.zeros((100, 3)))
    b = box_cloud(2000)
    P = np.r_[b.points, [[3.0, 3.0, 3.0]]]  # one far outlier: a grid of 10^10 cells
    with pytest.raises(CloudError, match="too large"):
        ObjectCloud(P, np.r_[b.normals, [[0.0, 0.0, 1.0]]])


def test_contact_tolerance_follows_the_cloud_noise(box):
    from dmg_planner.planner import contact_tolerance

    params = DMGParams()
    assert box.noise < 0.0003 and contact_tolerance(box, params) == pytest.approx(0.002)
    # a completed cloud (some points reconstructed, f 0.5) is smooth but its hidden side is off
    f = np.where(box.points[:, 2] > 0, 0.9, 0.5)
    assert contact_tolerance(ObjectCloud(box.points, box.normals, f), params) == pytest.approx(0.0035)
    rng = np.random.default_rng(0)
    noisy = ObjectCloud(box.points + rng.normal(0, 0.001, box.points.shape), box.normals)
    assert 0.0007 < noisy.noise < 0.002
    tol = contact_tolerance(noisy, params)
    assert 0.002 < tol <= 0.006
    # with 1 mm noise the gripper still finds free angles at the box's centre, and a plan
    dmg = new_dmg(noisy)
    assert dmg.gripper.contact_tol == pytest.approx(tol)
    assert dmg.gripper.min_hits == 3 and new_dmg(box).gripper.min_hits == 1
    Gi = Grasp([-0.02, -0.015, -0.01], [-0.02, 0.015, -0.01], [1, 0, 0, 0])
    Gd = Grasp([0.02, -0.015, 0.01], [0.02, 0.015, 0.01], matrix_to_quat(axis_angle_matrix(Y, -np.pi / 2)))
    assert plan(dmg, Gi, Gd).success


def test_a_lone_outlier_blocks_angles_only_when_one_hit_is_enough(box, gripper):
    import dataclasses

    p = np.array([0.040, -0.015, 0.0])  # near the +x edge: approach -x (bin 27) is free
    outlier = np.array([[0.040 + 0.045, 0.0, 0.0]])  # 45 mm beyond the edge, behind the palm at bin 27
    P = np.r_[box.collision_points, outlier]
    r = reference_direction(Y)[0]
    assert gripper.free_angles(box.collision_points, p, Y, r, 0.03, 36)[27]
    assert not gripper.free_angles(P, p, Y, r, 0.03, 36)[27]
    tolerant = dataclasses.replace(gripper, min_hits=3)
    assert tolerant.free_angles(P, p, Y, r, 0.03, 36)[27]


def test_ply_from_dmg_complete_keeps_certainty_and_normals(tmp_path):
    from dmg_perception.cloud_io import write_completed_ply
    from dmg_planner.cloud import load_cloud

    truth = box_cloud(3000)
    f = np.where(truth.points[:, 0] > 0, 0.9, 0.5)
    write_completed_ply(tmp_path / "po.ply", truth.points, truth.normals, f)
    cloud = load_cloud(tmp_path / "po.ply")
    assert np.allclose(cloud.f, f, atol=1e-6)
    assert np.allclose(cloud.normals, truth.normals, atol=1e-5)


def test_pusher_can_push_refuses_a_push_whose_pad_comes_beside_the_holding_fingers(gripper):
    """The closed form against the pad's band sampled densely along the push, on random pushes: the
    contact c - s t (s from 0 to 1) with the pad's reach across a surface of normal n never beside a
    holding finger (|x| < finger_width / 2 + 6 mm sqrt(1 - n_x^2)) while less than 2 mm + 6 mm
    sqrt(1 - n_z^2) beyond its tip, and the start outside pusher_can_reach's band. Catches: the
    band tested at the push's start or end only, the pad's reach or a sign of t wrong."""
    from dmg_planner.gripper import PUSH_PAD_REACH, PUSH_TIP_MARGIN

    rng = np.random.default_rng(0)
    x, z = np.eye(3)[0], np.eye(3)[2]
    s = np.linspace(0, 1, 1001)[:, None]
    through = 0
    for _ in range(3000):
        c, t = rng.uniform(-0.07, 0.07, 3), rng.uniform(-0.09, 0.09, 3)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        p = c - s * t
        w = gripper.finger_width / 2 + PUSH_PAD_REACH * np.sqrt(1 - n[0] ** 2)
        tip = PUSH_TIP_MARGIN + PUSH_PAD_REACH * np.sqrt(1 - n[2] ** 2)
        in_band = [((np.abs(p[:, 0]) < w + e) & (p[:, 2] < tip + e)).any() for e in (-2e-4, 2e-4)]
        if in_band[0] != in_band[1]:
            continue  # the way grazes the band's edge: between two samples
        want = bool(gripper.pusher_can_reach(c, x, z)) and not in_band[0]
        assert bool(gripper.pusher_can_push(c, t, n, x, z)) == want, (c, t, n)
        ends_in = (np.abs(p[[0, -1], 0]) < w) & (p[[0, -1], 2] < tip)
        through += bool(in_band[0] and not ends_in.any())
    assert through > 50  # ways that cross the band between two ends outside it
    # the box's +x face pushed towards the grasp: reachable until its end comes within 11 mm
    n_x = np.array([1.0, 0, 0])
    assert gripper.pusher_can_push([0.045, 0, 0], [0.024, 0, 0], n_x, x, z)
    assert not gripper.pusher_can_push([0.045, 0, 0], [0.036, 0, 0], n_x, x, z)
    assert not gripper.pusher_can_push([0.045, 0, 0], [0.090, 0, 0], n_x, x, z)  # through the fingers


def test_plans_push_the_box_only_where_the_pusher_clears_the_holding_fingers():
    """Gd 24, 34 and 36 mm towards the box's +x face (44.6 mm from the centre). 24 mm is one push of
    the +x face, ending 21 mm beside the grasp centre. One push of 34 or 36 mm would end 11 or 9 mm
    beside it, on the holding finger, where the executor's collision check refuses it
    (tests/executor/test_executor.py); the planner goes another way, every push of its M clear of
    the holding fingers all along at the angle M holds there (GripperModel.pusher_can_push, as the
    executor checks it). Catches: the whole push not tested on M (the shortcut's, the edge-by-edge
    M's), an M that keeps a push no pusher can press."""
    from dmg_executor.push import grasp_after

    Gi = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])
    box = box_cloud(20000)
    for dx in (0.024, 0.034, 0.036):
        Gd = Grasp([dx, -0.015, 0], [dx, 0.015, 0], [1, 0, 0, 0])
        dmg = new_dmg(box)
        res = plan(dmg, Gi, Gd, "shortest")
        assert res.success, (dx, res.message)
        assert replay(box, dmg.gripper, Gi, Gd, res.motions).valid
        pushes = [m for m in res.motions if m.type == "translation"]
        assert len(pushes) == (1 if dx < 0.03 else 2), (dx, res.message)
        G = Gi
        for m in res.motions:
            after = grasp_after(G, m)
            if m.type == "translation":
                centre = (G.g1 + G.g2) / 2
                c, t = m.push_point - centre, (after.g1 + after.g2) / 2 - centre
                n = box.normals[box.nearest(m.push_point[None])[1][0]]
                assert dmg.gripper.pusher_can_push(c, t, n, G.R[:, 0], G.R[:, 2]), (dx, c, t)
            G = after


def test_on_a_reconstructed_face_the_pad_lies_square_to_the_push():
    """The box's +x face reconstructed (f 0.5) with its normals tilted 30 degrees (as completion's
    often are): the executor lays its pad square to the push there (PushSettings.flat_min_f), so a
    30 mm slide ending 14.6 mm beside the grasp centre is one push; with the pad on the tilted
    normals it would reach 4 mm further towards the holding finger and the push would be refused.
    Catches: the planner's reach test on the cloud's normal where the executor does not use it."""
    from dmg_perception.shapes import make_box
    from dmg_planner.gripper import PAD_FLAT_MIN_F, pad_normal

    P, N = make_box(*BOX).sample_surface(20000, rng=0)
    face = P[:, 0] > BOX[0] / 2 - 1e-6
    tilt = np.radians(30)
    N = N.copy()
    N[face] = [np.cos(tilt), 0.0, np.sin(tilt)]
    cloud = ObjectCloud(P, N, np.where(face, 0.5, 1.0))
    Gi = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])
    Gd = Grasp([0.030, -0.015, 0], [0.030, 0.015, 0], [1, 0, 0, 0])
    dmg = new_dmg(cloud)
    res = plan(dmg, Gi, Gd, "shortest")
    assert res.success, res.message
    assert [m.type for m in res.motions] == ["translation"]
    pp = cloud.nearest(res.motions[0].push_point[None])[1][0]
    assert cloud.f[pp] < PAD_FLAT_MIN_F
    assert np.allclose(pad_normal(cloud, pp, np.array([0.03, 0, 0])), [1, 0, 0])
    x, z = np.eye(3)[0], np.eye(3)[2]
    c = res.motions[0].push_point
    assert not dmg.gripper.pusher_can_push(c, [0.03, 0, 0], cloud.normals[pp], x, z)  # on the tilted normal

"""The closed loop in the sim: the tag measures the grasp reached, and the loop corrects a slip that
open loop leaves (feedback.run_closed_loop, TagGrasp, sim.TagView)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from tag_scene import H_T_MESH

from dmg_executor.arms import DualArm
from dmg_executor.exceptions import ExecutorError, TagNotVisible
from dmg_executor.executor import Executor
from dmg_executor.feedback import (
    ContactOffset,
    LoopSettings,
    TagGrasp,
    grasp_errors,
    onto_cloud,
    replanner,
    run_closed_loop,
    view_in_object_frame,
    without_small_last_turn,
)
from dmg_executor.push import O_T_tcp
from dmg_executor.scenario import push_tasks
from dmg_executor.sim import HOLD_ARMS, PushSim, TagView
from dmg_executor.tag import find_tag
from dmg_executor.world import SlipModel, planar_motion
from dmg_perception.shapes import make_box
from dmg_planner.cloud import ObjectCloud
from dmg_planner.exceptions import PlannerError
from dmg_planner.grasp import Grasp
from dmg_planner.motions import Motion
from dmg_planner.planner import new_dmg, plan

BOX = (
    0.0892,
    0.0731,
    0.0300,
)  # the gelatin box held across its 30 mm, its top face to the camera (tag_scene)
GI = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])
GD = Grasp([0.02, -0.015, 0], [0.02, 0.015, 0], [1, 0, 0, 0])  # the grasp slid 2 cm along +x
SLIP = dict(share_min=0.4, share_max=0.4, turn_std=0.0, noise_std_m=0.0, noise_std_rad=0.0)  # 40 % lost


@pytest.fixture(scope="module")
def setup():
    arms = DualArm.from_config()
    shape = make_box(*BOX)
    P, N = shape.sample_surface(8000, rng=0)
    cloud = ObjectCloud(P @ H_T_MESH[:3, :3].T + H_T_MESH[:3, 3], N @ H_T_MESH[:3, :3].T)  # in O
    q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    dmg = new_dmg(cloud)
    first = plan(dmg, GI, GD, "shortest")
    assert first.success, first.message
    return Executor(arms), shape, cloud, q0, dmg, first.motions


def test_closed_loop_corrects_a_slip_that_open_loop_leaves(setup):
    """40 % of every push slips away. Open loop ends about 8 mm short; the closed loop measures the
    grasp with the tag (agreeing with the sim's truth within 0.5 mm), asks for a corrective plan on
    the same graph and ends within its 2 mm goal tolerance. Catches a loop that does not correct (no
    corrective plan at the end, or one from the planned instead of the measured grasp: it would
    think it had arrived) and a tag measurement in the wrong frame."""
    ex, shape, cloud, q0, dmg, motions = setup
    open_sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel(**SLIP))
    ex.run(open_sim, ex.plan(q0, motions, GI, cloud))
    open_err = grasp_errors(open_sim.grasp(), GD)[0]
    assert open_err > 0.005, open_err

    sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel(**SLIP))
    view = TagView(sim)
    rng = np.random.default_rng(0)
    eye = TagGrasp(ex, view.camera, lambda q: view.world_T_camera(), view.tag.id, view.tag.size)
    eye.anchor(view.image(rng), sim.q)
    seen = []

    def sense():
        G = eye.measure(view.image(rng), sim.q)
        seen.append(grasp_errors(G, sim.grasp())[0])
        return G

    loop = run_closed_loop(ex, sim, motions, GI, GD, cloud, sense, replanner(dmg), LoopSettings())
    truth = grasp_errors(sim.grasp(), GD)
    assert sim.held and loop.corrections >= 1 and loop.measured, loop.message
    assert max(seen) < 0.0005, seen
    assert truth[0] < 0.0025 and truth[0] < open_err / 2, (truth, open_err, loop.message)
    assert truth[1] < 1.5, truth


def test_without_the_tag_the_loop_runs_open_and_says_so(setup):
    """No tag in view: every motion counts as planned, nothing is corrected, the result says so."""
    ex, shape, cloud, q0, dmg, motions = setup
    sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel.exact())

    def blind():
        raise TagNotVisible(0, "36h11", ())

    loop = run_closed_loop(ex, sim, motions, GI, GD, cloud, blind, replanner(dmg))
    assert not loop.measured and loop.corrections == 0 and loop.replans == 0
    assert loop.motions_done == len(motions) and "no tag in view" in loop.message
    assert grasp_errors(loop.reached, GD)[0] < 1e-6  # the planned grasp


def test_measuring_before_anchoring_and_bad_settings_are_refused(setup):
    ex = setup[0]
    eye = TagGrasp(ex, None, lambda q: np.eye(4), 0, 0.03)
    with pytest.raises(ExecutorError, match="anchored"):
        eye.measure(np.zeros((4, 4, 3), np.uint8), setup[3])
    with pytest.raises(ExecutorError, match="positive"):
        LoopSettings(goal_tol_m=0.0)
    for bad in (-0.1, float("nan")):
        with pytest.raises(ExecutorError, match="show_turn must be 0 or more"):
            LoopSettings(show_turn=bad)
        with pytest.raises(ExecutorError, match="show_shift must be 0 or more"):
            LoopSettings(show_shift=bad)
        with pytest.raises(ExecutorError, match="long_correction_m and long_correction_pct must be positive"):
            LoopSettings(long_correction_m=bad)
    with pytest.raises(ExecutorError, match="short_plan and long_correction must be 0 or more"):
        LoopSettings(long_correction=-1)
    with pytest.raises(ExecutorError, match="unknown corner refinement 'sharp'"):
        TagGrasp(ex, None, lambda q: np.eye(4), 0, 0.03, refine="sharp")


def test_a_measured_grasp_is_slid_onto_the_planners_cloud(setup):
    """A grasp measured on the true surface, 3 mm outside the cloud's faces (or 3 mm inside them),
    as a completed shape a few mm off the truth gives it: its fingertips come onto the cloud along
    the grasp line, Q unchanged, and the planner then takes it (off the cloud it refuses it).
    Catches a slide along the wrong axis, a changed Q, or the measured grasp sent as it is."""
    ex, shape, cloud, q0, dmg, motions = setup
    for off in (0.003, -0.003):
        G = Grasp([0.01, -0.015 - off, 0.002], [0.01, 0.015 + off, 0.002], [1, 0, 0, 0])
        S = onto_cloud(G, cloud)
        assert np.allclose(S.q_wxyz, G.q_wxyz)
        assert np.allclose(S.g1[[0, 2]], G.g1[[0, 2]]) and np.allclose(S.g2[[0, 2]], G.g2[[0, 2]])
        assert abs(S.g1[1] + 0.015) < 0.0006 and abs(S.g2[1] - 0.015) < 0.0006, (S.g1, S.g2)
    far = Grasp([0.01, -0.022, 0.002], [0.01, 0.022, 0.002], [1, 0, 0, 0])  # 7 mm off: refused as it is
    with pytest.raises(PlannerError):
        replanner(dmg)(far, GD)
    assert replanner(dmg)(onto_cloud(far, cloud), GD)


def test_a_measurement_far_off_the_plan_is_looked_at_again_and_otherwise_not_believed(setup):
    """A tag pose flipped by IPPE's ambiguity moves the measured grasp by centimetres. The first
    measurement after each motion is 5 cm off, the next one the truth: the loop uses the second and
    counts the first as not believed. When every look is that far off, the motion counts as planned.
    Catches a loop that believes any measurement (it would replan from 5 cm away) or never looks again."""
    ex, shape, cloud, q0, dmg, motions = setup
    sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel.exact())
    looks = []

    def flipping():
        looks.append(1)
        G = sim.grasp()
        if len(looks) % 2:  # every other look is an outlier
            return Grasp(G.g1 + [0.05, 0, 0], G.g2 + [0.05, 0, 0], G.q_wxyz)
        return G

    settings = LoopSettings(push_on=False)  # (push_on looks at the end of each push too)
    loop = run_closed_loop(ex, sim, motions, GI, GD, cloud, flipping, replanner(dmg), settings)
    assert loop.measured and loop.replans == 0 and "not believed" in loop.message, loop.message
    assert len(looks) == 2 * loop.motions_done
    assert grasp_errors(loop.reached, GD)[0] < 0.002

    sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel.exact())
    flips = []

    def always_off():  # flipped every time, never to the same place twice
        flips.append(1)
        G = sim.grasp()
        off = [0.05 if len(flips) % 2 else -0.05, 0, 0]
        return Grasp(G.g1 + off, G.g2 + off, G.q_wxyz)

    loop = run_closed_loop(
        ex, sim, motions, GI, GD, cloud, always_off, replanner(dmg), LoopSettings(sense_tries=2)
    )
    assert not loop.measured and loop.replans == 0 and loop.corrections == 0, loop.message
    assert grasp_errors(loop.reached, GD)[0] < 1e-6  # the planned grasp


def test_a_tag_hidden_by_the_parked_pusher_is_looked_at_from_another_park(setup):
    """The tag is seen only while the pusher's first joint is turned away from where it waited (as
    the parked forearm covered the hammer's head on the demo's frames): the loop parks the pusher
    elsewhere and measures every motion. With park_turn 0 it measures none. Catches the other
    parks not tried, or tried when the tag was seen."""
    ex, shape, cloud, q0, dmg, motions = setup
    j = ex.arms.arm(ex.pusher).q_idx[0]
    for turn in (0.5, 0.0):
        sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel.exact())

        def hidden_at_rest(sim=sim):
            if abs(sim.joint_positions()[j] - q0[j]) < 0.1:
                raise TagNotVisible(0)  # covered by the parked pusher
            return sim.grasp()

        loop = run_closed_loop(
            ex, sim, motions, GI, GD, cloud, hidden_at_rest, replanner(dmg), LoopSettings(park_turn=turn)
        )
        seen = [r.measured is not None for r in loop.reports]
        assert loop.motions_done == len(motions), loop.message
        assert all(seen) if turn else not any(seen), (turn, loop.message)
        assert grasp_errors(sim.grasp(), GD)[0] < 0.002


def test_a_tag_the_holder_hides_is_shown_to_the_camera(setup):
    """The tag is seen only while the holder's last joint is turned from where it holds the box (as
    the hammer's head turned behind the holding arm's own links on the demo's frame 0, seen from
    no park): the loop turns the hand, looks, turns it back, and measures every motion; the hand
    ends where it was and the grasp where planned. With show_turn 0 it measures none. Catches a
    show not tried, or a hand not turned back."""
    ex, shape, cloud, q0, dmg, motions = setup
    assert all(m.type == "translation" for m in motions)  # (the holder stays for these pushes)
    j = ex.arms.arm(ex.holder).q_idx[-1]
    for turn in (0.4, 0.0):
        sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel.exact())

        def hidden_unless_shown(sim=sim):
            if abs(sim.joint_positions()[j] - q0[j]) < 0.1:
                raise TagNotVisible(0)  # behind the holding arm
            return sim.grasp()

        settings = LoopSettings(park_turn=0.0, show_turn=turn, show_shift=0.0)
        loop = run_closed_loop(ex, sim, motions, GI, GD, cloud, hidden_unless_shown, replanner(dmg), settings)
        seen = [r.measured is not None for r in loop.reports]
        assert loop.motions_done == len(motions), loop.message
        assert all(seen) if turn else not any(seen), (turn, loop.message)
        assert abs(sim.joint_positions()[j] - q0[j]) < 1e-6  # turned back
        assert grasp_errors(sim.grasp(), GD)[0] < 0.002


def test_a_tag_behind_the_pusher_arm_is_shown_by_carrying_the_object_out(setup):
    """The tag is seen only while the holder's tcp is at least 4 cm from where it holds the box (as
    hammer 37 of the 45 closed-loop tasks lay behind the pusher arm's first links, which no park
    and no turn of the hand moved): the loop carries the object out by show_shift, looks, brings
    it back, and measures every motion; the holder ends where it was. With show_shift 0 it
    measures none. Catches a shift not tried, too short, or not brought back."""
    ex, shape, cloud, q0, dmg, motions = setup
    assert all(m.type == "translation" for m in motions)  # (the holder stays for these pushes)
    home = ex.arms.tcp_pose(q0, ex.holder)[:3, 3]
    for shift in (0.06, 0.0):
        sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel.exact())

        def hidden_unless_carried_out(sim=sim):
            if np.linalg.norm(ex.arms.tcp_pose(sim.joint_positions(), ex.holder)[:3, 3] - home) < 0.04:
                raise TagNotVisible(0)  # behind the pusher arm's first links
            return sim.grasp()

        settings = LoopSettings(park_turn=0.0, show_turn=0.0, show_shift=shift)
        loop = run_closed_loop(
            ex, sim, motions, GI, GD, cloud, hidden_unless_carried_out, replanner(dmg), settings
        )
        seen = [r.measured is not None for r in loop.reports]
        assert loop.motions_done == len(motions), loop.message
        assert all(seen) if shift else not any(seen), (shift, loop.message)
        assert np.linalg.norm(ex.arms.tcp_pose(sim.joint_positions(), ex.holder)[:3, 3] - home) < 1e-6
        assert grasp_errors(sim.grasp(), GD)[0] < 0.002


def test_a_slip_far_off_the_plan_seen_twice_is_believed(setup):
    """A real slip of 3 cm: two looks give the same grasp far off the plan (a flip would not). The
    measurement is believed and the loop stops going on as planned: it does not report the planned
    grasp. Catches a gate that throws away every measurement more than outlier_m off the plan
    (the demo then ran blind and ended 6.4 cm off, reporting 0.00 cm)."""
    import itertools

    from dmg_executor.feedback import _measure

    planned = Grasp([0.0, -0.015, 0.0], [0.0, 0.015, 0.0], [1, 0, 0, 0])
    slipped = Grasp([0.03, -0.015, 0.0], [0.03, 0.015, 0.0], [1, 0, 0, 0])
    noise = itertools.cycle([0.0, 0.001, -0.001])

    def looks():
        d = [next(noise), 0.0, 0.0]
        return Grasp(slipped.g1 + d, slipped.g2 + d, slipped.q_wxyz)

    G, measured, set_aside = _measure(looks, planned, LoopSettings())
    assert measured and set_aside == 0 and abs(G.g1[0] - 0.031) < 1e-9
    G, measured, _ = _measure(looks, planned, LoopSettings(agree_m=0.0))
    assert not measured and np.allclose(G.g1, planned.g1)


def test_a_new_view_comes_into_the_object_frame_with_the_measured_grasp(setup):
    """Perception's cloud after a push is in the holding tcp frame, where the object has moved by the
    push: with the grasp measured now it lands on the object-frame cloud the plan was made on (points
    and normals). Catches the inverse transform, or normals moved like points."""
    from dmg_executor.push import O_T_tcp

    ex, shape, cloud, q0, dmg, motions = setup
    G = Grasp(
        [0.012, -0.015, 0.003], [0.012, 0.015, 0.003], [np.cos(0.1), 0.0, np.sin(0.1), 0.0]
    )  # slid, turned
    H_T_O = np.linalg.inv(O_T_tcp(G))
    P_H = cloud.points @ H_T_O[:3, :3].T + H_T_O[:3, 3]
    N_H = cloud.normals @ H_T_O[:3, :3].T
    P_O, N_O = view_in_object_frame(P_H, N_H, G)
    np.testing.assert_allclose(P_O, cloud.points, atol=1e-9)
    np.testing.assert_allclose(N_O, cloud.normals, atol=1e-9)
    assert not np.allclose(P_H, cloud.points, atol=1e-3)  # the view itself is elsewhere


def _late_box():
    """The planner's cloud of the box with its pushed end 6 mm beyond the true one, its graph and the
    first plan of the 2 cm slide on it."""
    longer = make_box(BOX[0], BOX[1] + 0.006, BOX[2])  # the mesh's y is the object's x
    P, N = longer.sample_surface(8000, rng=0)
    cloud = ObjectCloud(P @ H_T_MESH[:3, :3].T + H_T_MESH[:3, 3] + [0.003, 0.0, 0.0], N @ H_T_MESH[:3, :3].T)
    dmg = new_dmg(cloud)
    first = plan(dmg, GI, GD, "shortest")
    assert first.success, first.message
    return cloud, dmg, first.motions


def test_a_push_that_meets_the_object_late_is_learned_and_the_correction_lengthened(setup):
    """The planner's cloud has the box's pushed end 6 mm beyond the true one (as a completed end
    lies 5 to 9 mm off on the recorded hammer frames): the 2 cm slide meets the real box 6 mm late
    and ends 6 mm short, and a 6 mm corrective push planned on the same cloud would not touch it at
    all. The loop learns the lost travel from the measured slide and lengthens the corrective push
    there, ending within its 2 mm goal tolerance; with the learning off (offset_reach_m 0) it stays
    about 6 mm short. Catches the offset not learned, not applied, or applied with the wrong sign."""
    ex, shape, _, q0, _, _ = setup
    cloud, dmg, motions = _late_box()
    ends = {}
    for reach in (0.015, 0.0):  # (push_on off: it would close the gap before the correction)
        sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel.exact())
        settings = LoopSettings(offset_reach_m=reach, push_on=False)
        loop = run_closed_loop(ex, sim, motions, GI, GD, cloud, sim.grasp, replanner(dmg), settings)
        assert sim.held and loop.measured, loop.message
        ends[reach] = grasp_errors(sim.grasp(), GD)[0]
        if reach:
            assert loop.corrections >= 1 and "later than the cloud said" in loop.message, loop.message
    assert ends[0.015] < 0.002 and ends[0.0] > 0.004, ends


def test_a_slide_measured_short_with_the_pusher_on_the_object_is_pushed_on(setup):
    """The box's pushed end lies 6 mm beyond the true one in the planner's cloud: the 2 cm slide meets
    the real box 6 mm late. Measured at the end of the push, with the pad still on the box, it is
    pushed on by the 6 mm it lacks before the pad lets go (Executor.push_on): the grasp ends within
    the 2 mm goal tolerance without a corrective push (no correction, no replan; the offset
    learning off, so that only pushing on can close the gap). With push_on off it ends about 6 mm
    short. Catches a push-on in the wrong direction, by the wrong distance, from the planned instead
    of the measured grasp, or one that never runs."""
    ex, shape, _, q0, _, _ = setup
    cloud, dmg, motions = _late_box()
    ends, loops = {}, {}
    for on in (True, False):
        sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel.exact())
        settings = LoopSettings(offset_reach_m=0.0, push_on=on, max_corrections=0, max_replans=0)
        loops[on] = run_closed_loop(ex, sim, motions, GI, GD, cloud, sim.grasp, replanner(dmg), settings)
        assert sim.held and loops[on].measured, loops[on].message
        ends[on] = grasp_errors(sim.grasp(), GD)[0]
    assert "1 translations pushed on" in loops[True].message, loops[True].message
    assert "pushed on" not in loops[False].message, loops[False].message
    assert ends[True] < 0.002 and ends[False] > 0.004, ends


def test_the_learned_offset_lengthens_a_push_by_what_its_own_point_needs():
    """A slide pushed at x = -120 mm along +x met the object 10 mm late: the true end lies at about
    -110 mm. A correction pushed at the same point is 10 mm longer; one pushed 4 mm further along
    the push (the top edge of the completed end, as on the demo's frames) 6 mm longer, one 3 mm
    nearer the pusher 13 mm, one beyond the true end not at all, one in another direction or far
    away not at all. Catches a constant lengthening (it overshot by 6 mm on frame 10 of hammer_40)."""
    offset = ContactOffset(np.array([-0.120, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), 0.010)
    G = Grasp([-0.02, -0.015, 0.0], [-0.02, 0.015, 0.0], [1, 0, 0, 0])
    s = LoopSettings()

    def slide(x: float, d=(1.0, 0.0, 0.0), z: float = 0.0) -> Motion:
        t = np.array([-0.005, 0.0, 0.0])  # the fingers 5 mm along -x: the object pushed along +x
        return Motion(
            "translation", finger1=G.g1 + t, finger2=G.g2 + t, push_point=[x, 0.0, z], push_direction=d
        )

    def extra(m: Motion) -> float:
        return float(np.linalg.norm(offset.lengthened(m, G, s).finger1 - G.g1) - 0.005)

    assert abs(extra(slide(-0.120)) - 0.010) < 1e-9
    assert abs(extra(slide(-0.116, z=0.007)) - 0.006) < 1e-9
    assert abs(extra(slide(-0.123)) - 0.013) < 1e-9
    assert abs(extra(slide(-0.108))) < 1e-12
    assert abs(extra(slide(-0.120, d=(0.0, 0.0, 1.0)))) < 1e-12
    assert abs(extra(slide(-0.100))) < 1e-12  # 20 mm away: beyond offset_reach_m


def between_the_fingers(G: Grasp, Gd: Grasp) -> Motion:
    """A translation from G to Gd pushed at G's centre, inside the holding gripper's reach (no pusher
    gets there), along the way from G to Gd as the planner would give it."""
    t = Gd.g1 - G.g1
    c = (G.g1 + G.g2) / 2
    return Motion(
        "translation", finger1=Gd.g1, finger2=Gd.g2, push_point=c, push_direction=-t / np.linalg.norm(t)
    )


def test_a_replan_whose_pushes_cannot_be_made_is_dropped_for_the_plan_in_hand(setup):
    """Bug it catches: a replan taken without checking its pushes. 40 % of every push slips away, so
    the loop asks for a replan after the first motion; the planner answers with a translation
    pushed between the holding fingers, which no pusher reaches. The loop keeps the plan it had
    (from the measured grasp), runs it to the end and says the replan failed (the corrective plan,
    as unreachable, then stops it); taken blindly, that replan would stop the loop after the first
    motion."""
    ex, shape, cloud, q0, dmg, _ = setup
    half = Grasp([0.01, -0.015, 0], [0.01, 0.015, 0], [1, 0, 0, 0])
    motions = [*plan(dmg, GI, half, "shortest").motions, *plan(dmg, half, GD, "shortest").motions]
    assert len(motions) == 2
    sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel(**SLIP))

    def unreachable(G, Gd):
        return [between_the_fingers(G, Gd)]

    loop = run_closed_loop(ex, sim, motions, GI, GD, cloud, sim.grasp, unreachable, LoopSettings())
    assert loop.replans == 0 and "replans failed" in loop.message, loop.message
    assert loop.motions_done == 2, loop.message  # both motions of the plan in hand ran


def held_deeper(shape, dz: float):
    """(H_T_mesh, cloud, dmg): the box held dz [m] further from the fingertips than in the other tests,
    its cloud in O and a fresh graph on it."""
    H_T_mesh = H_T_MESH.copy()
    H_T_mesh[2, 3] -= dz
    P, N = shape.sample_surface(8000, rng=0)
    cloud = ObjectCloud(P @ H_T_mesh[:3, :3].T + H_T_mesh[:3, 3], N @ H_T_mesh[:3, :3].T)
    return H_T_mesh, cloud, new_dmg(cloud)


@pytest.mark.parametrize("fallback", ["keep_depth_m", "keep_line_m"])
def test_a_correction_that_cannot_be_pushed_is_asked_again_at_the_depth_held_now(setup, fallback):
    """The desired grasp lies 1.5 mm deeper along the approach axis than the grasp held; a planner
    stand-in answers any plan that changes the depth with a push between the holding fingers (as the
    real planner does: a depth change needs a push point beside them), and the real plan otherwise.
    The loop asks again with the desired grasp at the depth held (LoopSettings.keep_depth_m), or
    moved onto the line the last slide ran along through the grasp held (keep_line_m, the other
    fallback off), and ends within 2.5 mm of the desired grasp; with the setting 0 it finds no
    corrective plan and stays about 1 cm off. Catches the fallback missing, or moving the target the
    wrong way."""
    ex, shape, _, q0, _, _ = setup
    dz = 0.0015  # the box 1.5 mm further from the fingertips than in the other tests
    H_T_mesh, cloud, dmg = held_deeper(shape, dz)
    deep = Grasp([0.02, -0.015, -dz], [0.02, 0.015, -dz], [1, 0, 0, 0])  # on the box's mid-plane
    half = Grasp([0.01, -0.015, 0], [0.01, 0.015, 0], [1, 0, 0, 0])
    first = plan(dmg, GI, half, "shortest")
    assert first.success, first.message
    real = replanner(dmg)

    def depth_unreachable(G, Gd):
        asked.append(Gd)
        if abs(((G.g1 + G.g2) / 2 - (Gd.g1 + Gd.g2) / 2)[2]) > 1e-4:
            return [between_the_fingers(G, Gd)]
        return real(G, Gd)

    ends = {}
    for keep in (0.0025, 0.0):
        asked = []
        slip = SlipModel(share_min=0.1, share_max=0.1, turn_std=0.0, noise_std_m=0.0, noise_std_rad=0.0)
        sim = PushSim(ex.arms, shape, q0, H_T_mesh, slip=slip)
        settings = LoopSettings(**{"keep_depth_m": 0.0, "keep_line_m": 0.0, fallback: keep})
        loop = run_closed_loop(
            ex, sim, first.motions, GI, deep, cloud, sim.grasp, depth_unreachable, settings
        )
        assert sim.held, loop.message
        ends[keep] = grasp_errors(sim.grasp(), deep)[0]
        if keep:
            assert loop.corrections >= 1, loop.message
            assert any(abs(D.g1[2]) < 1e-4 for D in asked), [D.g1 for D in asked]  # at the depth held
        else:
            assert "no corrective plan" in loop.message, loop.message
    assert ends[0.0025] < 0.0025 and ends[0.0] > 0.008, ends


def test_a_long_correction_is_taken_only_when_no_other_target_gives_a_shorter_one(setup):
    """The desired grasp lies 1.5 mm deeper than the grasp held (as above). A planner stand-in answers
    the desired grasp itself with the real slide at the depth held followed by two turns that undo
    each other (+5 and -5 degrees: more motions, each adding its error, as a real correction of a few
    mm can come back), and the depth-held target (keep_depth_m) with the real slide alone. With
    LoopSettings.short_plan 2 the loop asks for the next target and runs the slide; with short_plan 3
    it runs the three motions. Catches the first plan taken whatever its length."""
    ex, shape, _, q0, _, _ = setup
    dz = 0.0015
    H_T_mesh, cloud, dmg = held_deeper(shape, dz)
    deep = Grasp([0.02, -0.015, -dz], [0.02, 0.015, -dz], [1, 0, 0, 0])
    half = Grasp([0.01, -0.015, 0], [0.01, 0.015, 0], [1, 0, 0, 0])
    first = plan(dmg, GI, half, "shortest")
    assert first.success, first.message
    real = replanner(dmg)

    def padded(G, Gd):
        if abs(((G.g1 + G.g2) / 2 - (Gd.g1 + Gd.g2) / 2)[2]) > 1e-4:  # the desired grasp itself
            held = Grasp(Gd.g1 + [0, 0, dz], Gd.g2 + [0, 0, dz], Gd.q_wxyz)
            turn = np.radians(5.0)
            M = [*real(G, held), Motion("rotation", angle=turn), Motion("rotation", angle=-turn)]
        else:
            M = real(G, Gd)
        answered.append(len(M))
        return M

    ran = {}
    for short in (2, 9):
        answered = []
        slip = SlipModel(share_min=0.1, share_max=0.1, turn_std=0.0, noise_std_m=0.0, noise_std_rad=0.0)
        sim = PushSim(ex.arms, shape, q0, H_T_mesh, slip=slip)
        settings = LoopSettings(keep_line_m=0.0, short_plan=short)
        loop = run_closed_loop(ex, sim, first.motions, GI, deep, cloud, sim.grasp, padded, settings)
        assert sim.held, loop.message
        assert loop.corrections == 1, loop.message
        ran[short] = sum(r.stage == "correction" for r in loop.reports)
        if short == 2:  # the padded plan, then the slide (and turn), which ran
            # (its last turn, if any, can be too small to run)
            assert len(answered) == 2 and answered[0] > 2 >= answered[1] >= ran[2] >= 1, (ran, answered)
        else:  # the padded plan alone, short enough here, ran
            assert len(answered) == 1 and ran[9] == answered[0] > 2, (ran, answered)
    # the padded plan the only one (no depth fallback): a correction that long is not taken at all
    # from a grasp that is no miss (the plan in hand ends 1 cm short of Gd: a miss by the default
    # long_correction_m, so here only beyond 2 cm)
    answered = []
    sim = PushSim(ex.arms, shape, q0, H_T_mesh, slip=slip)
    settings = LoopSettings(keep_line_m=0.0, keep_depth_m=0.0, short_plan=2, long_correction_m=0.02)
    loop = run_closed_loop(ex, sim, first.motions, GI, deep, cloud, sim.grasp, padded, settings)
    assert loop.corrections == 0 and "more than 2" in loop.message, loop.message
    # ... unless the grasp held is a miss (1 cm off, more than the default long_correction_m): a miss
    # has no success to lose, and a correction of up to long_correction motions is taken
    answered = []
    sim = PushSim(ex.arms, shape, q0, H_T_mesh, slip=slip)
    settings = LoopSettings(keep_line_m=0.0, keep_depth_m=0.0, short_plan=2)
    loop = run_closed_loop(ex, sim, first.motions, GI, deep, cloud, sim.grasp, padded, settings)
    assert loop.corrections == 1 and 2 < answered[0] <= 4, (loop.message, answered)
    assert sum(r.stage == "correction" for r in loop.reports) > 2, loop.message  # its turns ran too


def test_a_correction_to_a_target_no_nearer_than_the_grasp_held_is_not_made(setup):
    """The desired grasp lies 2.5 mm deeper than the grasp held and the plan slides 1 cm towards it,
    10 % of which the release takes back. A planner stand-in answers a depth change with a push
    between the holding fingers (as above): only the depth-held and slide-line targets can be
    pushed, and each is as far from the desired grasp as the 2.5 mm the grasp already lacks. With
    LoopSettings.correction_gain_m (1 mm) the loop makes no correction and ends where the slide left
    it; with 0 it slides the last millimetre to a target that leaves the depth as it is. Catches a
    correction spent on a target that cannot bring the grasp nearer (each push adds its own error:
    such corrections turned a 2.3 mm grasp into a 3.1 mm miss on the closed-loop benchmark)."""
    ex, shape, _, q0, _, _ = setup
    dz = 0.0025
    H_T_mesh, cloud, dmg = held_deeper(shape, dz)
    half = Grasp([0.01, -0.015, 0], [0.01, 0.015, 0], [1, 0, 0, 0])
    deep_half = Grasp([0.01, -0.015, -dz], [0.01, 0.015, -dz], [1, 0, 0, 0])
    first = plan(dmg, GI, half, "shortest")
    assert first.success, first.message
    real = replanner(dmg)

    def depth_unreachable(G, Gd):
        if abs(((G.g1 + G.g2) / 2 - (Gd.g1 + Gd.g2) / 2)[2]) > 1e-4:
            return [between_the_fingers(G, Gd)]
        return real(G, Gd)

    done = {}
    for gain in (0.001, 0.0):
        slip = SlipModel(share_min=0.1, share_max=0.1, turn_std=0.0, noise_std_m=0.0, noise_std_rad=0.0)
        sim = PushSim(ex.arms, shape, q0, H_T_mesh, slip=slip)
        settings = LoopSettings(correction_gain_m=gain)
        loop = run_closed_loop(
            ex, sim, first.motions, GI, deep_half, cloud, sim.grasp, depth_unreachable, settings
        )
        assert sim.held, loop.message
        done[gain] = loop.corrections
        assert grasp_errors(sim.grasp(), deep_half)[0] > 0.0023, loop.message  # the depth is left as it is
    assert done[0.001] == 0 and done[0.0] >= 1, done


def test_a_turn_short_of_the_desired_angle_is_corrected_by_a_turn_alone(setup):
    """The plan is one 20 degree turn, half of which the release takes back; the contacts stay where
    they are (a turn about the grasp line), within the goal tolerance of the desired grasp's. A
    planner stand-in answers any target whose contacts differ from the grasp held by a few microns
    with five motions (as a plan to a desired grasp's exact contacts can come back: slides and the
    turn), more than a correction may take. The loop asks for the turn alone (the grasp held turned
    to the desired approach) and ends within the goal tolerance of the desired orientation. Catches the correction
    asked only for targets with the desired grasp's contacts (a demo frame ended 22 % off that way)."""
    ex, shape, cloud, q0, dmg, _ = setup
    turn = np.radians(20.0)
    Gd = Grasp(GI.g1, GI.g2, [np.cos(turn / 2), 0, np.sin(turn / 2), 0])  # about the grasp line (y)
    real = replanner(dmg)
    asked = []

    def contacts_exactly(G, T):
        asked.append(T)
        M = real(G, T)
        if np.allclose(G.g1, T.g1, atol=1e-9) and np.allclose(G.g2, T.g2, atol=1e-9):
            return M
        return [*M, *[Motion("rotation", angle=a) for a in (0.1, -0.1, 0.1, -0.1)]]

    slip = SlipModel(share_min=0.5, share_max=0.5, turn_std=0.0, noise_std_m=0.0, noise_std_rad=0.0)
    sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=slip)
    motions = [Motion("rotation", angle=turn)]
    loop = run_closed_loop(ex, sim, motions, GI, Gd, cloud, sim.grasp, contacts_exactly)
    assert sim.held, loop.message
    # within the loop's goal tolerance (each corrective turn loses half of itself too; 7.6 % without)
    assert grasp_errors(sim.grasp(), Gd)[1] <= LoopSettings().goal_tol_pct, loop.message
    assert loop.corrections >= 1 and all(r.kind == "rotation" for r in loop.reports), loop.message


def test_a_last_turn_too_small_to_replan_for_is_not_run():
    """A replan's last rotation of 0.5 degrees (0.3 %, under replan_tol_pct) is dropped; one of 5
    degrees, or a small one before a slide, is kept."""
    G = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])
    slide = Motion("translation", finger1=[0.01, -0.015, 0], finger2=[0.01, 0.015, 0])
    small, big = Motion("rotation", angle=np.radians(0.5)), Motion("rotation", angle=np.radians(5.0))
    s = LoopSettings()
    assert without_small_last_turn([slide, small], G, s) == [slide]
    assert without_small_last_turn([small], G, s) == []
    assert without_small_last_turn([slide, big], G, s) == [slide, big]
    assert without_small_last_turn([small, slide], G, s) == [small, slide]


def test_a_rotation_left_in_the_plan_in_hand_turns_to_the_planned_orientation(setup):
    """Bug it catches: the plan in hand run from the measured grasp with its rotation's planned angle.
    The box turns 4 degrees about the grasp line after the slide (injected as slip) and no replan can
    be had, so the loop goes on with its plan: the rotation must turn by 15 - 4 degrees, to the
    orientation the plan had, and the grasp ends within 1 % of the desired one; with the planned 15
    degrees it ends 4 degrees (about 2.5 %) past it."""
    ex, shape, cloud, q0, _, motions = setup
    turn = np.radians(15.0)
    rotated = Grasp(GD.g1, GD.g2, [np.cos(turn / 2), 0.0, np.sin(turn / 2), 0.0])
    sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel.exact())
    slipped = []

    def sense():
        if not slipped:  # after the first motion: the box turns by 4 degrees in the grip
            slipped.append(True)
            sim.obj.H_T_mesh = planar_motion(0.0, 0.0, np.radians(4.0)) @ sim.obj.H_T_mesh
        return sim.grasp()

    def no_path(G, Gd):
        raise PlannerError("no path (stand-in)")

    plan_in_hand = [*motions, Motion("rotation", angle=turn)]
    loop = run_closed_loop(ex, sim, plan_in_hand, GI, rotated, cloud, sense, no_path, LoopSettings())
    assert sim.held and loop.motions_done == len(plan_in_hand), loop.message
    assert "replans failed" in loop.message, loop.message
    assert grasp_errors(sim.grasp(), rotated)[1] < 1.0, (grasp_errors(sim.grasp(), rotated), loop.message)


def test_a_replan_longer_than_the_plan_in_hand_by_two_motions_is_not_taken(setup):
    """40 % of the slide slips away, so the loop asks for a replan with a 15 degree turn still in hand.
    A planner stand-in answers with the real plan's slide cut into three pushes along the same line
    (a plan two motions longer than the turn left in hand plus one: as a replan from a few mm off can
    come back with a detour, each motion adding its own error). The loop does not take it and goes on
    with the plan in hand from the measured grasp (its turn, then no correction of that length
    either). Catches a replan taken whatever its length (the loop would run 4 or more motions)."""
    ex, shape, cloud, q0, dmg, motions = setup
    turn = np.radians(15.0)
    rotated = Grasp(GD.g1, GD.g2, [np.cos(turn / 2), 0.0, np.sin(turn / 2), 0.0])
    real, asked = replanner(dmg), []

    def detour(G, Gd):
        M = list(real(G, Gd))
        assert M[0].type == "translation", M  # (the real replan slides first)
        t = np.asarray(M[0].finger1) - G.g1
        cut = [
            replace(M[0], finger1=M[0].finger1 - (1 - f) * t, finger2=M[0].finger2 - (1 - f) * t)
            for f in (1 / 3, 2 / 3, 1.0)
        ]
        asked.append(len(M) + 2)
        return [*cut, *M[1:]]

    sim = PushSim(ex.arms, shape, q0, H_T_MESH, slip=SlipModel(**SLIP))
    plan_in_hand = [*motions, Motion("rotation", angle=turn)]
    # (the long correction from a miss off: this test is the replan's rule, the one before the correction's)
    settings = LoopSettings(long_correction=0)
    loop = run_closed_loop(ex, sim, plan_in_hand, GI, rotated, cloud, sim.grasp, detour, settings)
    assert sim.held and asked, loop.message
    assert loop.replans == 0 and loop.motions_done == len(plan_in_hand), loop.message
    assert "more than 2" in loop.message, loop.message


def test_the_tag_is_glued_clear_of_the_fingers_at_the_desired_grasp():
    """TagView(clear_of=[Gd]) keeps the tag out from under the holding fingers at the desired grasp: with
    the box (the closed-loop bench's task 1) slid to Gd, the tag is seen; glued where the camera sees it
    at the start only, a finger covers it there. Catches clear_of ignored or the fingers put at the
    grasp held now instead of Gd."""
    arms = DualArm.from_config()
    q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    pt = push_tasks("gelatin_box", 7, 0)[1]
    seen = []
    for clear in ([], [pt.task.Gd]):
        sim = PushSim(arms, pt.shape, q0, pt.H_T_mesh, slip=SlipModel.exact())
        view = TagView(sim, clear_of=clear)
        G0 = sim.grasp()
        sim.obj.H_T_mesh = np.linalg.solve(O_T_tcp(pt.task.Gd), O_T_tcp(G0) @ sim.obj.H_T_mesh)  # at Gd
        np.testing.assert_allclose(sim.grasp().g1, pt.task.Gd.g1, atol=1e-9)
        try:
            find_tag(view.image(np.random.default_rng(0)), view.camera, 0, size=view.tag.size)
            seen.append(True)
        except TagNotVisible:
            seen.append(False)
    assert seen == [False, True]


def test_a_still_scene_is_not_rendered_again_but_a_moved_object_is(setup):
    """TagView keeps the last image's radiance while the robot and the object stand still (sim_node
    renders a 1080p frame every second) and adds new noise; the object moved 3 mm, the image shows
    it moved, and moved back, the first image again. Catches a cached image shown after a push (the
    tag would measure the grasp before it) and noise that repeats."""
    ex, shape, _, q0, _, _ = setup
    sim = PushSim(ex.arms, shape, q0, H_T_MESH.copy(), slip=SlipModel.exact(0))
    view = TagView(sim)
    rng = np.random.default_rng(0)
    still = view.image(None)
    noisy_a, noisy_b = view.image(rng).astype(int), view.image(rng).astype(int)
    assert np.abs(noisy_a - still).mean() < 3 and np.abs(noisy_a - noisy_b).mean() > 0.5
    at_start = sim.obj.H_T_mesh.copy()
    sim.obj.H_T_mesh = planar_motion(0.003, 0.0, 0.0) @ at_start  # 3 mm along x in the holder
    moved = view.image(None)
    assert (np.abs(moved.astype(int) - still).max(axis=2) > 60).sum() > 200  # the tag's edges moved
    sim.obj.H_T_mesh = at_start
    assert np.array_equal(view.image(None), still)

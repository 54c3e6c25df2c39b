"""The executor on the zero-noise sim: planned pushes move the true object as planned; a wrong push moves nothing.

The gelatin box (89 x 30 x 73 mm) is held across its 30 mm side at its centre, its faces along the
holding tcp's axes, so the expected grasps can be checked by hand: the object frame O is the holding
tcp at the start, finger 1 at (0, -15, 0) mm, finger 2 at (0, +15, 0) mm.
"""

from __future__ import annotations

import numpy as np
import pytest

from dmg_executor.arms import DualArm
from dmg_executor.exceptions import ExecutorError, PushPlanningError
from dmg_executor.executor import Executor
from dmg_executor.push import O_T_tcp, Phase, PushSettings, translation_push
from dmg_executor.sim import HOLD_ARMS, PushSim
from dmg_executor.world import SlipModel
from dmg_perception.shapes import make_box
from dmg_planner.cloud import ObjectCloud
from dmg_planner.geometry import axis_angle_matrix, err_o_percent, matrix_to_quat
from dmg_planner.grasp import Grasp
from dmg_planner.motions import Motion

BOX = (0.0892, 0.0300, 0.0731)
GI = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])


@pytest.fixture(scope="module")
def setup():
    arms = DualArm.from_config()
    shape = make_box(*BOX)
    P, N = shape.sample_surface(8000, rng=0)
    q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    return Executor(arms), shape, ObjectCloud(P, N), q0


def run(setup, motions):
    ex, shape, cloud, q0 = setup
    plan = ex.plan(q0, motions, GI, cloud)
    sim = PushSim(ex.arms, shape, q0, np.eye(4), slip=SlipModel.exact())
    done = ex.run(sim, plan)
    assert len(done) == len(plan.phases)
    return plan, sim


def slide(dx: float, pp_x: float, d_x: float) -> Motion:
    return Motion(
        "translation",
        finger1=GI.g1 + [dx, 0, 0],
        finger2=GI.g2 + [dx, 0, 0],
        push_point=np.array([pp_x, 0.0, 0.0]),
        push_direction=np.array([d_x, 0.0, 0.0]),
    )


def test_a_translation_moves_the_true_box_as_planned(setup):
    """Fingertips 15 mm along +x: the pusher presses the +x face and pushes the box 15 mm along -x."""
    plan, sim = run(setup, [slide(0.015, BOX[0] / 2, -1.0)])
    assert [ph.phase for ph in plan.phases] == list(Phase)
    G = sim.grasp()
    assert sim.held
    assert np.allclose(G.g1, [0.015, -0.015, 0.0], atol=1e-3), G.g1
    assert err_o_percent(G.q_wxyz, GI.q_wxyz) < 1.0


def test_a_rotation_turns_the_grasp_about_its_line(setup):
    angle = np.radians(20.0)
    plan, sim = run(setup, [Motion("rotation", angle=angle)])
    G = sim.grasp()
    want = matrix_to_quat(axis_angle_matrix([0, 1, 0], angle))
    assert sim.held
    assert err_o_percent(G.q_wxyz, want) < 1.5, np.degrees(2 * np.arccos(min(1, abs(G.q_wxyz @ want))))
    assert np.linalg.norm((G.g1 + G.g2) / 2) < 2e-3  # the contacts stay where they were on the box


def test_a_push_from_the_side_a_finger_would_pull_from_moves_nothing(setup):
    """The old planner's push point: the -x face for a push along -x. The pad comes to the -x face and
    moves away from it along -x: a pad cannot pull, so the box stays where it was."""
    plan, sim = run(setup, [slide(0.015, -BOX[0] / 2, -1.0)])
    G = sim.grasp()
    assert sim.held
    # the pad's preload on touching (0.5 mm) is all that moved it, not the 15 mm push
    assert np.linalg.norm(G.g1 - GI.g1) <= 0.7e-3, G.g1
    assert err_o_percent(G.q_wxyz, GI.q_wxyz) < 0.1


def test_a_push_point_beside_the_holding_fingers_is_refused_before_anything_moves(setup):
    ex, shape, cloud, q0 = setup
    behind = slide(0.015, 0.0, -1.0)
    behind.push_point = np.array([0.0, 0.0, -0.03])  # between the holding fingers, towards the palm
    with pytest.raises(PushPlanningError, match="motion 0, phase select contact"):
        ex.plan(q0, [behind], GI, cloud)


def test_a_push_that_would_end_beside_the_holding_fingers_is_refused_before_anything_moves(
    setup, monkeypatch
):
    """The +x face pushed 36 mm: the push starts 45 mm beside the grasp centre, where a pusher reaches,
    and ends 9 mm beside it, where the holding finger is (its side at 11 mm). The reach check refuses
    it at once; without that check the collision check of the real grippers refuses it too (the
    pusher's fingers meet the holding finger), so the refusal is the robot's, not the model's. A
    push ending 21 mm beside is planned. Catches: the reach checked at the push's start only."""
    import dmg_executor.push as push_module

    ex, shape, cloud, q0 = setup
    too_far = slide(0.036, BOX[0] / 2, -1.0)
    with pytest.raises(PushPlanningError, match="motion 0, phase select contact.*the push carries it to"):
        ex.plan(q0, [too_far], GI, cloud)
    monkeypatch.setattr(push_module, "check_reach", lambda *args, **kwargs: None)
    with pytest.raises(
        PushPlanningError, match="phase push: .*collision between gripper_l_finger_l_0 and gripper_r_finger"
    ):
        ex.plan(q0, [too_far], GI, cloud)
    monkeypatch.undo()
    plan = ex.plan(q0, [slide(0.024, BOX[0] / 2, -1.0)], GI, cloud)
    assert [ph.phase for ph in plan.phases] == list(Phase)


def test_a_plan_held_wider_than_the_holding_gripper_opens_is_refused_before_anything_moves(setup):
    """The planner takes grasps up to the 2018 DMG's 70 mm; the SmartGripper opens 50 mm. The can
    stand-in is 57.6 mm across its thinnest side: no YuMi holds it so."""
    ex, shape, cloud, q0 = setup
    wide = make_box(BOX[0], 0.0576, BOX[2])
    P, N = wide.sample_surface(8000, rng=0)
    Gw = Grasp([0, -0.0288, 0], [0, 0.0288, 0], [1, 0, 0, 0])
    m = Motion("translation", finger1=Gw.g1 + [0.015, 0, 0], finger2=Gw.g2 + [0.015, 0, 0],
               push_point=np.array([BOX[0] / 2, 0.0, 0.0]), push_direction=np.array([-1.0, 0.0, 0.0]))  # fmt: skip
    with pytest.raises(PushPlanningError, match="57.6 mm wide; the right gripper opens 50.0 mm at most"):
        ex.plan(q0, [m], Gw, ObjectCloud(P, N))


def test_an_empty_plan_and_a_bad_configuration_are_refused(setup):
    ex, shape, cloud, q0 = setup
    with pytest.raises(ExecutorError, match="no motions"):
        ex.plan(q0, [], GI, cloud)
    with pytest.raises(ExecutorError):
        ex.plan(q0[:5], [slide(0.015, BOX[0] / 2, -1.0)], GI, cloud)


def test_during_a_push_the_object_rides_on_the_pad(setup):
    """The collision checks of a push move the object with the pusher's pad (it sticks): at the push's
    end that carried pose is the plan's next grasp, within the IK's 1 mm; at its start, the grasp
    before. Catches a push checked with the object left where it was (a pusher base passing
    through the moved object goes unseen) or carried the wrong way."""
    from dmg_executor.push import O_T_tcp

    ex, shape, cloud, q0 = setup
    plan = ex.plan(q0, [slide(0.015, BOX[0] / 2, -1.0)], GI, cloud)
    push = next(ph for ph in plan.phases if ph.phase == Phase.PUSH)
    contact = next(ph for ph in plan.phases if ph.phase == Phase.CONTACT)
    start, end = push.object_pose(contact.path[-1]), push.object_pose(push.path[-1])
    assert np.allclose(start, np.linalg.inv(O_T_tcp(GI)), atol=1e-9)
    want = np.linalg.inv(O_T_tcp(plan.pushes[0].after))
    assert np.linalg.norm(end[:3, 3] - want[:3, 3]) < 1.5e-3, (end[:3, 3], want[:3, 3])


def test_a_push_that_no_try_plans_is_summed_up_in_a_few_reasons():
    """Hundreds of failed tries (a rotation's contacts x pusher orientations) come back as the
    commonest reasons with their counts, the furthest phase first, not one clause per try.
    Catches the summary listing every try, miscounting, or ranking an earlier phase first."""
    from dmg_executor.executor import _summary

    tried = [
        PushPlanningError(0, "approach", f"the hand at target {k}: collision between a and b")
        for k in range(300)
    ]
    tried += [
        PushPlanningError(0, "approach", f"no IK solution: the left tcp stays {k}.5 mm away")
        for k in range(50)
    ]
    tried += [
        PushPlanningError(0, "push", f"collision between c and object at waypoint {k}") for k in range(7)
    ]
    tried += [PushPlanningError(0, "contact", "the hand at target 3: collision between d and e")]
    text = _summary(tried)
    assert text.startswith("7 x push: collision between c and object at waypoint 0")
    assert "1 x contact:" in text and "300 x approach: the hand at target 0" in text
    assert text.endswith("50 more (1 other reasons)")
    assert len(text) < 400


def assert_slid_to_its_fingertips(setup, t: np.ndarray) -> None:
    """The translation t from GI, pressed where the ray from GI's centre along t meets the box (as
    the planner casts it), run on the exact sim: the box is held, ends with the fingertips within
    0.6 mm of GI's moved by t, and is not turned (err_o under 0.5 %)."""
    _, _, cloud, _ = setup
    pp = int(cloud.push_point(GI.g1[None], GI.g2[None], t[None])[0])
    m = Motion(
        "translation", finger1=GI.g1 + t, finger2=GI.g2 + t, push_point=cloud.points[pp],
        push_direction=-t / np.linalg.norm(t),
    )  # fmt: skip
    _, sim = run(setup, [m])
    assert sim.held
    assert np.linalg.norm(sim.grasp().g1 - m.finger1) < 0.0006, sim.grasp().g1
    assert err_o_percent(sim.grasp().q_wxyz, GI.q_wxyz) < 0.5


def test_a_push_15_degrees_off_the_faces_normal_carries_the_box_along_it(setup):
    """Bug it catches: the sim's pad carried the object only over the share of each sub-step that the
    depth-weighted mean penetration gave, less than the deepest sample's where the pad meets the face
    a hair tilted (as IK leaves it), so a slanted push left a third of its travel along the face
    behind: this one, 15 degrees off the face's normal and well inside its friction cone (mu 0.7),
    ended 1.9 mm short across. Sticking, the box follows the pad to the planned fingertips."""
    assert_slid_to_its_fingertips(setup, np.array([0.015, 0.0, -0.004]))


def test_a_push_25_degrees_off_the_faces_normal_does_not_turn_the_box(setup):
    """Bug it catches: where the pad's patch tilted against the face (the object turned a little
    under it), the sim pushed at the patch's depth-weighted centre by its mean depth and pushed the
    rest of the penetration out without friction, a push along the normal that turned the box further
    every sub-step: this push, 25 degrees off the face's normal (inside mu 0.7), turned the box by
    5.8 degrees and ended 4.3 mm off. A tilted rigid pad touches at its deepest point; pushed there,
    the contact turns the face back flush, and the box follows the pad to the planned fingertips."""
    a = np.radians(25.0)
    assert_slid_to_its_fingertips(setup, 0.015 * np.array([np.cos(a), 0.0, -np.sin(a)]))


def test_a_translation_from_a_measured_grasp_off_its_start_ends_at_the_plans_fingertips(setup):
    """Bug it catches: a translation of a plan made from GI run from a grasp measured 4 mm deeper
    (the closed loop goes on with the plan in hand) pushed along the plan's direction by the
    distance left, so it ended as far off the plan's fingertips as it started, beside them. Aimed at
    them from where it starts (its push point on the ray from that grasp's centre, as the planner
    casts it), the box ends where the plan has it."""
    ex, shape, cloud, q0 = setup
    G = Grasp(GI.g1 + [0, 0, 0.004], GI.g2 + [0, 0, 0.004], GI.q_wxyz)
    m = slide(0.015, BOX[0] / 2, -1.0)
    p = translation_push(0, m, G, cloud)
    t = m.finger1 - G.g1
    assert np.allclose(p.direction_O, -t / np.linalg.norm(t), atol=1e-9)
    r = p.contact_O - (G.g1 + G.g2) / 2  # on the ray from G's centre along t
    assert np.linalg.norm(np.cross(r, t)) / np.linalg.norm(t) < 0.002, p.contact_O
    plan = ex.plan(q0, [m], G, cloud)
    sim = PushSim(ex.arms, shape, q0, np.linalg.inv(O_T_tcp(G)), slip=SlipModel.exact())
    assert len(ex.run(sim, plan)) == len(plan.phases) and sim.held
    end = O_T_tcp(G) @ np.r_[sim.grasp().g1, 1.0]  # sim.grasp() is in the tcp frame at its start
    assert np.linalg.norm(end[:3] - m.finger1) < 0.0006, end[:3]


def test_a_translations_pad_is_square_to_the_push_where_the_cloud_is_reconstructed(setup):
    """Bug it catches: the pad laid flat on the cloud's normal at the push point where that normal is
    a guess. On a completed cloud it is often tens of degrees off the true surface's; here the
    normals around the push point are tilted 30 degrees about the grasp line and marked
    reconstructed (certainty f 0.5). A pad turned to them meets the true face with an edge and turns
    the box by more than a degree as it slides it; square to the push (the paper's fixture; flat
    where f >= PushSettings.flat_min_f) the box slides 15 mm and does not turn."""
    ex, shape, cloud, q0 = setup
    tilt = axis_angle_matrix(np.array([0.0, 1.0, 0.0]), np.radians(30.0))
    N, f = cloud.normals.copy(), np.ones(len(cloud))
    near = np.linalg.norm(cloud.points - [BOX[0] / 2, 0.0, 0.0], axis=1) < 0.02
    N[near], f[near] = N[near] @ tilt.T, 0.5
    tilted = ObjectCloud(cloud.points, N, f)
    m = slide(0.015, BOX[0] / 2, -1.0)
    assert np.allclose(translation_push(0, m, GI, tilted).normal_O, [1.0, 0.0, 0.0])  # square to the push
    seen = translation_push(0, m, GI, ObjectCloud(cloud.points, N))  # the same normals, certain: flat
    assert seen.normal_O @ [1.0, 0.0, 0.0] < 0.9
    turned = {}
    for flat_min_f in (0.9, 0.0):  # the default; flat everywhere
        exf = Executor(ex.arms, settings=PushSettings(flat_min_f=flat_min_f))
        _, sim = run((exf, shape, tilted, q0), [m])
        G = sim.grasp()
        turned[flat_min_f] = np.degrees(np.arccos(np.clip(G.R[:, 2] @ GI.R[:, 2], -1.0, 1.0)))
        if flat_min_f:
            assert np.allclose(G.g1, GI.g1 + [0.015, 0, 0], atol=5e-4), G.g1
    assert turned[0.9] < 0.2 and turned[0.0] > 1.0, turned


def test_the_planner_makes_no_push_whose_pad_would_lie_inside_the_object(setup):
    """The box reconstructed (f 0.5, as completion marks what it fills in), held 11.5 mm above its
    bottom face; the desired grasp 8 mm along +x and 4 mm down. The straight push's ray leaves the
    box through the bottom face 63 degrees off its normal (test (3) lets a reconstructed point
    through at 66), and there the pad, square to the push, would lie inside the box: the executor
    refuses that push with its collision check (the pusher meets the object), and gripper.pad_fits
    says so too. The planner's plan has no such push, and the executor plans every push of it.
    Catches: pad_fits not applied to the shortcut's, the merged or the graph's pushes of M."""
    from dmg_planner.gripper import pad_fits, pad_normal
    from dmg_planner.params import PARTIAL_SHAPE
    from dmg_planner.planner import new_dmg, plan

    ex, shape, _, q0 = setup
    P, N = shape.sample_surface(20000, rng=0)
    cloud = ObjectCloud(P, N, np.full(len(P), 0.5))
    Gi = Grasp([0, -0.015, -0.025], [0, 0.015, -0.025], [1, 0, 0, 0])
    t = np.array([0.008, 0.0, -0.004])
    Gd = Grasp(Gi.g1 + t, Gi.g2 + t, [1, 0, 0, 0])
    pp = int(cloud.push_point(Gi.g1[None], Gi.g2[None], t[None])[0])
    assert cloud.points[pp][2] < -BOX[2] / 2 + 1e-3  # on the bottom face
    assert not pad_fits(cloud, pp, pad_normal(cloud, pp, t))
    straight = Motion(
        "translation",
        finger1=Gd.g1,
        finger2=Gd.g2,
        push_point=cloud.points[pp],
        push_direction=-t / np.linalg.norm(t),
    )
    with pytest.raises(PushPlanningError, match="collision between gripper_l_[a-z_0-9]* and object"):
        ex.plan(q0, [straight], Gi, cloud)

    res = plan(new_dmg(cloud, PARTIAL_SHAPE), Gi, Gd, "shortest")
    assert res.success, res.message
    G = Gi
    for m in res.motions:
        if m.type == "translation":
            k = int(cloud.nearest(m.push_point[None])[1][0])
            assert pad_fits(cloud, k, pad_normal(cloud, k, np.asarray(m.finger1) - G.g1)), m
            G = Grasp(m.finger1, m.finger2, G.q_wxyz)
    ex.plan(q0, res.motions, Gi, cloud)  # every push can be made


def test_a_cloud_that_overlaps_the_holders_base_at_the_grasp_held_is_still_pushed(setup):
    """A completed cloud a few mm too big reaches into the holding gripper's base at the grasp held
    now (where the robot holds the object the real object is not): the plan's pushes are planned with
    that overlap allowed, and only the holder's: the push moves the true box as planned. Catches the
    start-of-motion check refusing it ("gripper_r_base_0 and object collide"), as it did a replan
    from a measured grasp in the live demo, or an allowance that reaches other geometries."""
    ex, shape, cloud, q0 = setup
    blob = np.array([[x, y, -0.06] for x in (-0.004, 0.0, 0.004) for y in (-0.004, 0.0, 0.004)])
    overlapping = ObjectCloud(
        np.r_[cloud.points, blob], np.r_[cloud.normals, np.tile([0.0, 0.0, -1.0], (9, 1))]
    )
    ex.checker.set_object(overlapping.points, ex.holder)
    assert ex.held_overlap(q0, GI) == {"gripper_r_base_0"}
    assert (
        ex.held_overlap(q0, GI) <= ex.holder_geometries and not ex.held_overlap(q0, GI) & ex.pusher_geometries
    )
    ex.checker.set_object(cloud.points, ex.holder)
    assert ex.held_overlap(q0, GI) == frozenset()  # the box alone stays clear of the base
    plan = ex.plan(q0, [slide(0.015, BOX[0] / 2, -1.0)], GI, overlapping)
    sim = PushSim(ex.arms, shape, q0, np.eye(4), slip=SlipModel.exact())
    assert len(ex.run(sim, plan)) == len(plan.phases)
    assert sim.held and np.allclose(sim.grasp().g1, [0.015, -0.015, 0.0], atol=1e-3)

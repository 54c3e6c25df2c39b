"""The held object's physics (dmg_executor.world): one-sided pushes, pad friction, the grip's freedom, slip, drop.

Frames: H is the holding tcp (y = grasp line, z = approach); the pusher's tcp P is placed in H. The
test box is 80 x 30 x 100 mm (x, y, z) centred on H's origin and held across its 30 mm (opening 30 mm).
The side pusher presses the box's +x face with the flat outer side of its closed pads: P's y axis is
-x of H, so the block's outer face (y_P = +8 mm) faces the box; its width (x_P) runs along z of H
and its length (z_P) along y of H. Pushes advance 0.4 mm per step (0.1 m/s at 250 Hz). The pads'
friction is the default (PAD_FRICTION) unless a test names mu; mu = 0 is the frictionless model.
"""

import math

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial.transform import Rotation

from dmg_executor.world import (
    PAD_FRICTION,
    HeldObject,
    PadGeometry,
    SlipModel,
    WorldError,
    grasp_in_object_frame,
    planar_motion,
    planar_parts,
)
from dmg_perception.shapes import pose, ycb_shape
from dmg_planner.geometry import axis_angle_matrix, err_o_percent, err_p, matrix_to_quat
from dmg_planner.grasp import Grasp

STEP = 0.0004  # [m] pusher advance per control step
BOX = (0.08, 0.03, 0.10)  # [m] the test box, centred on H's origin
FACE_X = BOX[0] / 2  # [m] its +x face
PAD_T = 0.008  # [m] half the closed block's thickness (one pad)
# P's axes in H for the side pusher: x_P = -z_H, y_P = -x_H (outer face towards -x), z_P = +y_H
R_SIDE = np.c_[[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
R_BACK = np.c_[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]  # the same, outer face towards +x


@pytest.fixture(scope="module")
def pads():
    return PadGeometry.from_config()


def box_mesh(x, y, z, centre=(0.0, 0.0, 0.0)):
    m = o3d.geometry.TriangleMesh.create_box(x, y, z)
    return m.translate((centre[0] - x / 2, centre[1] - y / 2, centre[2] - z / 2))


def held_box(pads, slip=None, **kwargs):
    return HeldObject(box_mesh(*BOX), np.eye(4), BOX[1], pads, slip or SlipModel.exact(), **kwargs)


def pusher(x, y=0.027, z=0.0, R=R_SIDE):
    """H_T_P: the pusher's tcp at (x, y, z) in H (y = 27 mm centres the 54 mm pads on the box)."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, (x, y, z)
    return T


def move(obj, H_T_P0, direction, distance, opening=0.0):
    """Step the pusher from H_T_P0 along `direction` (in H) by `distance` [m]; the step results."""
    obj.step(H_T_P0, opening)
    out = []
    for k in range(1, round(distance / STEP) + 1):
        T = H_T_P0.copy()
        T[:3, 3] += np.asarray(direction, float) * STEP * k
        out.append(obj.step(T, opening))
    return out


def inclined_box(pads, degrees, size=BOX, **kwargs):
    """The box turned by `degrees` about H's y axis, H_T_P of the block lying flat on its +x face, that face's normal.

    The block's face is centred where H's x axis meets the box's face: pushing along d = -x moves the
    push point on the line through the grasp centre, as the planner's push direction does.
    """
    R = axis_angle_matrix([0, 1, 0], math.radians(degrees))
    obj = HeldObject(box_mesh(*size), pose((0.0, 0.0, 0.0), R), size[1], pads, SlipModel.exact(), **kwargs)
    n = R[:, 0]  # the face's outward normal in H
    x = size[0] / 2 / n[0]  # the push point (x, 0, 0)
    return obj, pusher(x + PAD_T * n[0], z=PAD_T * n[2], R=R @ R_SIDE), n


def motion_since(obj, H_T_mesh0):
    """(vx [m], vz [m], angle [deg]) of the object's motion in H since it was at H_T_mesh0."""
    vx, vz, angle = planar_parts(obj.H_T_mesh @ np.linalg.inv(H_T_mesh0))
    return vx, vz, math.degrees(angle)


def penetration(obj, H_T_P, opening=0.0):
    """The deepest any surface sample lies inside the pusher's pads at H_T_P [m] (0 if none does)."""
    lo, hi = obj.pads.boxes(opening)
    P_T_mesh = np.linalg.inv(H_T_P) @ obj.H_T_mesh
    p = obj.points @ P_T_mesh[:3, :3].T + P_T_mesh[:3, 3]
    return max(0.0, *(-np.maximum(a - p, p - b).max(axis=1).min() for a, b in zip(lo, hi, strict=True)))


def assert_nothing_along_y(H_T_mesh):
    """The object neither moved along nor turned off the grasp line's direction."""
    assert abs(H_T_mesh[1, 3]) < 1e-12
    np.testing.assert_allclose(H_T_mesh[1, :3], [0.0, 1.0, 0.0], atol=1e-12)


def test_a_flat_push_through_the_grasp_line_translates_the_object_by_the_push(pads):
    obj = held_box(pads)
    results = move(obj, pusher(FACE_X + PAD_T), (-1, 0, 0), 0.03)
    vx, vz, angle = planar_parts(obj.H_T_mesh)
    assert vx == pytest.approx(-0.03, abs=5e-4)
    assert abs(vz) < 5e-4 and abs(math.degrees(angle)) < 0.1
    assert_nothing_along_y(obj.H_T_mesh)
    assert all(r.in_contact for r in results) and obj.held
    assert max(r.depth for r in results) == pytest.approx(STEP, abs=1e-5)
    np.testing.assert_allclose(results[-1].normal, [1, 0, 0], atol=0.05)  # the box's +x face
    # the object moved by -t in H, so the fingertips moved by +t over it: in O they are 3 cm along +x
    G = grasp_in_object_frame(np.eye(4), obj.H_T_mesh, obj.opening)
    assert 100 * err_p(G.g1, G.g2, [0.03, -0.015, 0], [0.03, 0.015, 0]) < 0.05  # [cm]
    assert err_o_percent(G.q_wxyz, [1, 0, 0, 0]) < 0.1


def test_a_frictionless_oblique_push_moves_the_object_only_along_the_face_normal(pads):
    # mu = 0: the pad slides 10 mm along z over the face while pressing it 30 mm along -x, its 22 mm
    # width straddling the grasp line throughout (z from -16..6 to -6..16 mm)
    obj = held_box(pads, mu=0.0)
    move(obj, pusher(FACE_X + PAD_T, z=-0.005), np.array([-3.0, 0.0, 1.0]) / math.sqrt(10), 0.0316)
    vx, vz, angle = planar_parts(obj.H_T_mesh)
    assert vx == pytest.approx(-0.03, abs=5e-4)
    assert abs(vz) < 5e-4 and abs(math.degrees(angle)) < 0.5
    assert_nothing_along_y(obj.H_T_mesh)


def test_an_oblique_push_within_the_friction_cone_drags_the_object_along(pads):
    # the same push with the rubber pads (18.4 deg off the face normal: tan = 1/3 < mu): the pad sticks
    # and the box follows it, 10 mm along z too. The force needed (along the push, through the grasp
    # centre) meets the face within the pad's patch all the way, so the box does not turn.
    assert PAD_FRICTION > 1 / 3
    obj = held_box(pads)
    move(obj, pusher(FACE_X + PAD_T, z=-0.005), np.array([-3.0, 0.0, 1.0]) / math.sqrt(10), 0.0316)
    vx, vz, angle = planar_parts(obj.H_T_mesh)
    assert vx == pytest.approx(-0.03, abs=5e-4) and vz == pytest.approx(0.01, abs=5e-4)
    assert abs(math.degrees(angle)) < 0.5
    assert_nothing_along_y(obj.H_T_mesh)


def test_a_face_inclined_within_the_friction_cone_follows_the_push(pads):
    # the box turned 20 deg about y: its +x face's normal n is 20 deg off the push direction d = -x,
    # the line from the push point through the grasp centre; the block lies flat on the face
    obj, H_T_P0, n = inclined_box(pads, 20.0, mu=0.8)
    H_T_mesh0 = obj.H_T_mesh.copy()
    results = move(obj, H_T_P0, (-1, 0, 0), 0.012)
    vx, vz, angle = motion_since(obj, H_T_mesh0)
    assert vx == pytest.approx(-0.012, abs=5e-4) and abs(vz) < 5e-4 and abs(angle) < 1.0
    assert all(r.in_contact for r in results) and obj.held
    assert_nothing_along_y(obj.H_T_mesh)
    # frictionless (the model before friction), the pad pushes the face along n only, through the
    # push point: off the grasp centre's line along n, so the box turns about the grasp line
    obj, H_T_P0, n = inclined_box(pads, 20.0, mu=0.0)
    H_T_mesh0 = obj.H_T_mesh.copy()
    move(obj, H_T_P0, (-1, 0, 0), 0.012)
    vx, vz, angle = motion_since(obj, H_T_mesh0)
    assert angle < -3.0
    assert math.degrees(math.acos(-(vx * n[0] + vz * n[2]) / math.hypot(vx, vz))) < 5.0  # along -n


@pytest.mark.parametrize("mu", [0.5, 0.8])
def test_a_face_inclined_beyond_the_friction_cone_slides_along_its_edge(pads, mu):
    # 45 deg off d, beyond the cone (26.6 deg for mu 0.5, 38.7 for 0.8): the pad slides over the face
    # and pushes along the cone's edge, atan(mu) off -n, not along d. On a 30 mm box the edge's line
    # through the grasp centre meets the face 15 mm x (1 - mu) from the push point, within the pad's
    # 22 mm width, so the box slides without turning.
    obj, H_T_P0, n = inclined_box(pads, 45.0, size=(0.03, 0.03, 0.10), mu=mu)
    H_T_mesh0 = obj.H_T_mesh.copy()
    move(obj, H_T_P0, (-1, 0, 0), 0.012)
    vx, vz, angle = motion_since(obj, H_T_mesh0)
    along_n = -(vx * n[0] + vz * n[2])
    # pushed out by the pad's advance along n
    assert along_n == pytest.approx(0.012 * math.cos(math.radians(45.0)), abs=2e-4)
    off_n = math.degrees(math.acos(along_n / math.hypot(vx, vz)))
    assert off_n == pytest.approx(math.degrees(math.atan(mu)), abs=1.0)
    assert abs(angle) < 1.0 and obj.held
    assert_nothing_along_y(obj.H_T_mesh)


def pushed_box(pads, distance=0.005, **kwargs):
    """The box after a flat push along -x by `distance` [m]; H_T_P of the block lying on its +x face."""
    obj = held_box(pads, **kwargs)
    move(obj, pusher(FACE_X + PAD_T), (-1, 0, 0), distance)
    return obj, pusher(obj.H_T_mesh[0, 3] + FACE_X + PAD_T)


@pytest.mark.parametrize("direction", [(0, 0, 1), (0.05, 0, 1), (1, 0, 1), (1, 0, 0)])  # along, away
def test_friction_never_pulls_nor_drags_a_surface_it_only_touches(pads, direction):
    obj, H_T_P0 = pushed_box(pads, mu=0.8)
    H_T_mesh = obj.H_T_mesh.copy()
    results = move(obj, H_T_P0, direction, 0.01)
    np.testing.assert_allclose(obj.H_T_mesh, H_T_mesh, atol=1e-12)  # the release's slip: rounding
    assert not any(r.depth > 0 for r in results)


def test_a_pad_sliding_along_a_face_drags_it_by_mu_times_its_press(pads):
    # a 30 mm box: after a 2 mm flat push the pad (centred 8 mm below H's x axis) slides 10 mm up (+z)
    # over the +x face (now at x = 13 mm) while pressing it 0.2 mm, far outside the cone: the force
    # lies on the cone's edge, (-1, mu) in (x, z), and its line through the grasp centre meets the face
    # at z = -13 mm x mu, within the pad's patch throughout (z from -19..3 to -9..13 mm), so the box
    # slides flush without turning (on the 80 mm box the line would miss the patch and turn the box)
    obj = HeldObject(box_mesh(0.03, 0.03, 0.10), np.eye(4), 0.03, pads, SlipModel.exact(), mu=0.5)
    move(obj, pusher(0.015 + PAD_T, z=-0.008), (-1, 0, 0), 0.002)
    H_T_mesh = obj.H_T_mesh.copy()
    move(obj, pusher(H_T_mesh[0, 3] + 0.015 + PAD_T, z=-0.008), np.array([-0.02, 0.0, 1.0]), 0.01)
    vx, vz, angle = motion_since(obj, H_T_mesh)
    assert vx == pytest.approx(-2e-4, abs=1e-5)  # pushed out by the press
    assert vz == pytest.approx(0.5 * -vx, rel=0.05) and abs(angle) < 0.05  # dragged along the cone's edge


def test_a_pusher_on_the_wrong_side_moving_away_moves_nothing(pads):
    obj = held_box(pads)  # the pusher touches the -x face from outside and moves on along -x
    results = move(obj, pusher(-FACE_X - PAD_T, R=R_BACK), (-1, 0, 0), 0.03)
    np.testing.assert_array_equal(obj.H_T_mesh, np.eye(4))
    assert not any(r.in_contact for r in results[1:]) and obj.held


def test_a_pusher_stopping_short_moves_nothing(pads):
    obj = held_box(pads)  # starts 5 mm off the +x face and stops 1 mm short of it
    results = move(obj, pusher(FACE_X + PAD_T + 0.005), (-1, 0, 0), 0.004)
    np.testing.assert_array_equal(obj.H_T_mesh, np.eye(4))
    assert not any(r.in_contact or r.depth > 0 for r in results)


def test_a_push_off_the_grasp_line_turns_the_object(pads):
    # a bar 20 x 30 x 120 mm reaching from z = -40 to +80 mm, pushed flat 29 to 51 mm off the axis
    obj = HeldObject(box_mesh(0.02, 0.03, 0.12, (0, 0, 0.02)), np.eye(4), 0.03, pads, SlipModel.exact())
    move(obj, pusher(0.01 + PAD_T, z=0.04), (-1, 0, 0), 0.005)
    vx, _, angle = planar_parts(obj.H_T_mesh)
    # turning is cheap (c = 10 mm): by hand, the first step turns by d z1 / (z1^2 + c^2) with the
    # nearest contact z1 = 29 mm, and translates by d c^2 / (z1^2 + c^2): 5 mm -> -8.8 deg, -0.5 mm
    assert math.degrees(angle) < -5.0 and abs(vx) < 1.5e-3
    assert_nothing_along_y(obj.H_T_mesh)


@pytest.mark.parametrize("mu", [0.0, PAD_FRICTION])
def test_turning_the_holder_while_the_pusher_holds_a_point_still_turns_the_object_back(pads, mu):
    # the holding gripper turns +20 deg about its grasp line; the pusher, still in the world, presses
    # the bar's +x face 29 to 51 mm off the axis, so in H it turns by -20 deg about y
    obj = HeldObject(
        box_mesh(0.02, 0.03, 0.12, (0, 0, 0.02)), np.eye(4), 0.03, pads, SlipModel.exact(), mu=mu
    )
    H_T_P0 = pusher(0.01 + PAD_T, z=0.04)
    obj.step(H_T_P0)
    for k in range(1, 501):
        H_T_P = planar_motion(0.0, 0.0, -math.radians(20.0) * k / 500) @ H_T_P0
        obj.step(H_T_P)
        assert penetration(obj, H_T_P) < 1e-9  # every sample pushed out, whatever friction left inside
    angle = math.degrees(planar_parts(obj.H_T_mesh)[2])
    # the model: the pad tilts against the face, so its far edge (L = 51 mm) binds; frictionless, each
    # step turns the object by L^2 / (L^2 + c^2) of the pusher's turn (c = 10 mm): 0.963 x -20 =
    # -19.26 deg. With friction the contact sticks at its centre of pressure r, ~1 mm inside that edge
    # at x = 10 mm: |r|^2 / (|r|^2 + c^2), the same to 0.01 deg (the push there is nearly normal).
    assert angle == pytest.approx(-20.0 * 0.051**2 / (0.051**2 + 0.01**2), abs=0.2)
    assert abs(angle + 20.0) < 1.0
    assert_nothing_along_y(obj.H_T_mesh) and obj.held
    # the planner's rotation motion: the gripper turned +19.26 deg about the grasp line in O
    G = grasp_in_object_frame(np.eye(4), obj.H_T_mesh, obj.opening)
    q = matrix_to_quat(axis_angle_matrix([0, 1, 0], -math.radians(angle)))
    assert err_o_percent(G.q_wxyz, q) < 0.01


def test_a_push_along_the_grasp_line_is_resisted_by_the_grip(pads):
    # the pad's outer side pressed on the box's +y face, 30 mm beside the holding finger, along -y
    R = np.c_[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]  # y_P = -y_H: outer face towards -y
    obj = held_box(pads)
    results = move(obj, pusher(0.03, y=BOX[1] / 2 + PAD_T, z=0.02, R=R), (0, -1, 0), 0.002)
    np.testing.assert_array_equal(obj.H_T_mesh, np.eye(4))
    assert results[-1].blocked and results[-1].depth == pytest.approx(0.002, abs=1e-5)


def push_and_retreat(obj, distance=0.03, retreat=0.01, gap=0.0):
    """Push the box's +x face from `gap` [m] off it by `distance` [m] along -x, then retreat along +x."""
    x = obj.H_T_mesh[0, 3] + FACE_X + PAD_T + gap
    results = move(obj, pusher(x), (-1, 0, 0), distance)
    return results + move(obj, pusher(x - distance), (1, 0, 0), retreat)


def test_slip_takes_back_its_share_of_the_push(pads):
    obj = held_box(pads, SlipModel(share_min=0.1, share_max=0.1, turn_std=0, noise_std_m=0, noise_std_rad=0))
    results = push_and_retreat(obj)
    vx, vz, angle = planar_parts(obj.H_T_mesh)
    assert vx == pytest.approx(-0.027, abs=5e-4)  # 10 % of 3 cm lost at release
    assert abs(vz) < 5e-4 and abs(math.degrees(angle)) < 0.1
    assert sum(r.released for r in results) == 1  # the retreating pusher did not push it again
    assert_nothing_along_y(obj.H_T_mesh)


def test_the_slip_is_given_back_only_as_far_as_the_retreating_pads_let_it(pads):
    """3 mm of a 3 cm push spring back at release while the pads back off 0.1 mm a step: the box
    follows the pads, never inside them, and has given back all 3 mm once they are clear. Catches the
    slip applied at once, which put the box 3 mm into pads 0.2 mm away (where a pad pushing it out
    again can turn it: a held hammer turned 37 degrees the wrong way)."""
    obj = held_box(pads, SlipModel(share_min=0.1, share_max=0.1, turn_std=0, noise_std_m=0, noise_std_rad=0))
    x = obj.H_T_mesh[0, 3] + FACE_X + PAD_T
    move(obj, pusher(x), (-1, 0, 0), 0.03)
    deepest = 0.0
    for k in range(1, 101):  # 1 cm back, 0.1 mm a step
        T = pusher(x - 0.03 + 1e-4 * k)
        obj.step(T)
        deepest = max(deepest, penetration(obj, T))
    assert deepest < 1e-4, deepest
    assert planar_parts(obj.H_T_mesh)[0] == pytest.approx(-0.027, abs=5e-4)


def test_slip_is_reproducible_with_its_seed(pads):
    def final(seed):
        obj = held_box(pads, SlipModel(share_min=0.05, share_max=0.2, seed=seed))
        for _ in range(2):
            push_and_retreat(obj, distance=0.011, retreat=0.02, gap=0.001)
        return obj.H_T_mesh

    a, b, c = final(3), final(3), final(4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-4
    assert -0.02 < a[0, 3] < -0.015  # two 1 cm pushes, each losing 5 to 20 % (plus noise)


def test_pushing_a_holding_fingertip_off_the_surface_drops_it_for_good(pads):
    obj = held_box(pads)
    results = move(obj, pusher(FACE_X + PAD_T), (-1, 0, 0), 0.06)
    dropped = [k for k, r in enumerate(results) if r.dropped]
    assert len(dropped) == 1 and not obj.held and not results[-1].held
    # the box's +x face left the fingertips (at x = 0) 3 mm behind: after a 43 mm push
    assert (dropped[0] + 1) * STEP == pytest.approx(FACE_X + 0.003, abs=STEP + 1e-6)
    H_T_mesh = obj.H_T_mesh.copy()
    assert all(np.array_equal(r.motion, np.eye(4)) for r in results[dropped[0] + 1 :])
    # later pushes, from any side, never move it again
    move(obj, pusher(H_T_mesh[0, 3] - FACE_X - PAD_T, R=R_BACK), (1, 0, 0), 0.02)
    np.testing.assert_array_equal(obj.H_T_mesh, H_T_mesh)
    assert not obj.held


def test_nothing_ever_moves_along_the_grasp_line():
    # the YCB hammer stand-in held across its handle, pushed by pad tips from random directions with
    # the fingers closed or open, slip on
    mesh = ycb_shape("hammer").mesh()
    rng = np.random.default_rng(0)
    moved = 0
    for trial in range(12):
        obj = HeldObject.from_config(mesh, pose((0.05, 0.0, 0.0)), slip=SlipModel(seed=trial))
        y0 = obj.H_T_mesh[1].copy()
        R = Rotation.random(random_state=trial).as_matrix()
        start = pose((rng.uniform(-0.05, 0.05), 0.0, 0.0) - 0.04 * R[:, 2], R)
        for r in move(obj, start, R[:, 2], 0.05, opening=rng.choice([0.0, 0.02])):
            assert abs(r.motion[1, 3]) < 1e-12
            np.testing.assert_allclose(r.motion[1, :3], [0, 1, 0], atol=1e-12)
        np.testing.assert_allclose(obj.H_T_mesh[1], y0, atol=1e-12)
        moved += np.linalg.norm(obj.H_T_mesh[:3, 3] - [0.05, 0.0, 0.0]) > 0.005
    assert moved >= 6  # the pushes did move it (they reach 1 cm into the handle's axis)


def test_a_closing_gripper_stops_at_the_surface_and_centres_the_object(pads):
    off = HeldObject(box_mesh(*BOX), pose((0.0, 0.004, 0.0)), 0.05, pads, held=False)
    assert off.close_on(0.05) == pytest.approx(BOX[1], abs=1e-4)
    assert abs(off.H_T_mesh[1, 3]) < 1e-4 and off.held  # slid 4 mm along y to meet both pads
    hammer = HeldObject.from_config(ycb_shape("hammer").mesh(), pose((0.05, 0.0, 0.0)))
    assert hammer.opening == pytest.approx(2 * 0.0145, abs=2e-4)  # the handle's diameter
    np.testing.assert_array_less(hammer.finger_gaps(), 1e-4)
    wide = HeldObject(box_mesh(0.08, 0.06, 0.10), np.eye(4), 0.05, pads, held=False)
    with pytest.raises(WorldError, match="wider than 50.0 mm"):
        wide.close_on(0.05)
    # a union mesh (the can stand-in: a rounded box, its core's faces inside) 57.6 mm across: a finger
    # closing from 50 mm inside it must not take the core's face 12 mm further in for the surface
    across_z = pose((0.0, 0.0, 0.0), np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]))
    can = HeldObject(ycb_shape("potted_meat_can").mesh(), across_z, 0.05, pads, held=False)
    with pytest.raises(WorldError, match="wider than 50.0 mm at the grasp .about 57.6 mm"):
        can.close_on(0.05)
    away = HeldObject(box_mesh(*BOX), pose((0.2, 0.0, 0.0)), 0.05, pads, held=False)
    with pytest.raises(WorldError, match="meets nothing"):
        away.close_on(0.05)


def test_bad_input_is_refused_with_a_message(pads):
    with pytest.raises(WorldError, match="no"):
        HeldObject(o3d.geometry.TriangleMesh(), np.eye(4), 0.03, pads)
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(WorldError, match="finite 4x4"):
        HeldObject(box_mesh(*BOX), bad, 0.03, pads)
    with pytest.raises(WorldError, match="not a rigid"):
        held_box(pads).step(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(WorldError, match="pusher_opening"):
        held_box(pads).step(np.eye(4), -0.01)
    with pytest.raises(WorldError, match="share_max < 1"):
        SlipModel(share_min=0.2, share_max=0.1)
    with pytest.raises(WorldError, match=r"10\.0, 10\.0 mm from the object's surface"):
        HeldObject(box_mesh(*BOX), np.eye(4), 0.05, pads)  # fingers 10 mm off both sides
    with pytest.raises(WorldError, match="pivot_radius"):
        held_box(pads, pivot_radius=0.0)
    for mu in (-0.1, math.nan, math.inf, "rubber"):
        with pytest.raises(WorldError, match="mu"):
            held_box(pads, mu=mu)


def test_the_held_grasp_is_expressed_in_the_initial_tcp_frame():
    H_T_mesh0 = pose((0.01, 0.0, 0.02), axis_angle_matrix([0, 1, 0], 0.3))
    G = grasp_in_object_frame(H_T_mesh0, planar_motion(-0.02, 0.01, 0.0) @ H_T_mesh0, 0.03)
    want = Grasp([0.02, -0.015, -0.01], [0.02, 0.015, -0.01], [1, 0, 0, 0])
    assert err_p(G.g1, G.g2, want.g1, want.g2) < 1e-12
    assert err_o_percent(G.q_wxyz, want.q_wxyz) < 1e-9

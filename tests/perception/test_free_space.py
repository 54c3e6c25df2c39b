"""The view's free space, the mirrored visible side and the filled holes in completion (issue 14)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from dmg_executor.sim import HeldObjectSim
from dmg_perception.camera import Camera
from dmg_perception.completion import ShapeCompleter, extended, holes_filled, mirror_about_grasp
from dmg_perception.contacts import finger_pads
from dmg_perception.free_space import SeenFree
from dmg_perception.pipeline import RobotView
from dmg_perception.shapes import held_pose, ycb_shape
from dmg_planner.cloud import ObjectCloud

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from demo import demo_task  # noqa: E402  (the demo's task, defined once)

from .test_contacts import held, held_view  # noqa: E402, F401  (the rendered held hammer, one fixture)


@pytest.fixture(scope="module")
def seen(held):  # noqa: F811
    """The held hammer's depth view (the same noisy frame as Pv) in the object (gripper) frame."""
    sim = held[3]
    depth = sim.depth(np.random.default_rng(3))
    return SeenFree(depth, sim.camera, np.linalg.inv(sim.world_T_tcp) @ sim.world_T_camera)


def test_free_space_is_in_front_of_the_view_and_never_on_the_object(held, seen):  # noqa: F811
    """Bug it catches: the comparison turned (points behind the surface called free), the noise
    margin dropped, or the pixel alone instead of its neighbourhood (5 % of the true surface free at
    the silhouettes). The true surface is not free (at most 0.5 %); the handle made 1.5 cm longer
    is, mostly (at least 70 % of the part beyond the true end); points 2 cm in front of the visible
    surface, towards the camera, all but always are; points 2 cm behind it never."""
    Pv, _, truth, _ = held
    P = truth.points
    assert seen.contains(P).mean() <= 0.005
    longer = P[P[:, 0] < -0.102] - [0.015, 0.0, 0.0]
    assert seen.contains(longer[longer[:, 0] < -0.12]).mean() >= 0.7
    to_camera = seen.object_T_camera[:3, 3] - Pv
    to_camera /= np.linalg.norm(to_camera, axis=1, keepdims=True)
    assert seen.contains(Pv + 0.02 * to_camera).mean() >= 0.95
    assert not seen.contains(Pv - 0.02 * to_camera).any()


def test_a_pixel_without_a_reading_says_nothing():
    """Bug it catches: NaN or 0 depth read as 'far' (every point in front of a hole carved away)."""
    camera = Camera(width=20, height=20, fx=20.0, fy=20.0, cx=10.0, cy=10.0)
    depth = np.full((20, 20), 1.0)
    depth[:, :10] = np.nan
    depth[:, 10:14] = 0.0
    s = SeenFree(depth, camera, np.eye(4))  # columns: u = 20 x / z + 10
    P = np.array([[-0.2, 0.0, 0.5], [0.05, 0.0, 0.5], [0.15, 0.0, 0.5], [0.36, 0.0, 1.2]])
    assert s.contains(P).tolist() == [False, False, True, False]


def test_the_mirror_is_the_plane_between_the_fingertips():
    """Bug it catches: a reflection about the wrong plane (through the origin, or along another axis)."""
    T1, T2 = np.eye(4), np.eye(4)
    T1[:3, 3], T2[:3, 3] = [0.01, -0.01, 0.0], [0.01, 0.03, 0.0]  # the plane y = 0.01
    pads = finger_pads(T1, T2, 0.02, 0.03, 0.005)
    P = np.array([[0.1, 0.0, 0.2], [0.0, 0.05, -0.1]])
    assert np.allclose(mirror_about_grasp(P, pads), [[0.1, 0.02, 0.2], [0.0, -0.03, -0.1]])


def test_holes_filled_close_an_open_tube():
    """Bug it catches: the filled surface not returned, returned where the cloud already is, or cut
    at Po's bounding cube (Open3D's default scale: an end at Po's extreme stays open). A tube of
    radius 15 mm without its end caps gets points on its axis beyond both ends, within 1.5 cm of
    them (measured 9 mm), and none within 3 mm of the tube's own points."""
    rng = np.random.default_rng(0)
    a, x = rng.uniform(0, 2 * np.pi, 6000), rng.uniform(-0.05, 0.05, 6000)
    tube = np.c_[x, 0.015 * np.cos(a), 0.015 * np.sin(a)]
    S = holes_filled(tube, 6, 0.003)
    on_axis = S[np.hypot(S[:, 1], S[:, 2]) < 0.005]
    assert -0.065 < on_axis[:, 0].min() < -0.05 and 0.05 < on_axis[:, 0].max() < 0.065
    assert ObjectCloud(tube).nearest(S)[0].min() > 0.003


def test_a_cloud_without_extent_has_no_holes_and_does_not_crash():
    """Bug it catches: coincident points handed to Open3D's Poisson reconstruction, which kills the
    process (a segmentation fault, measured), so a degenerate view would take perception_node down."""
    assert holes_filled(np.zeros((12, 3)), 6, 0.003).shape == (0, 3)
    assert holes_filled(np.zeros((0, 3)), 6, 0.003).shape == (0, 3)


def test_filled_holes_give_the_demos_slide_a_push_point_near_the_true_end(held):  # noqa: F811
    """Bug it catches: the holes not filled (the decoder mostly leaves the handle's end open: the ray
    of the demo's straight slide leaves the cloud without a push point, on 34 of 40 recorded frames),
    or the filled end not carved by the view (it lies 1 to 2 cm beyond the true end, where the
    decoded handle stops). On 6 noisy frames of the held hammer: with the holes filled the slide has
    a push point on more frames than without (measured 6 and 1), each within 1 cm of the true surface
    (measured 6.7 to 9.7 mm; without the view's free space up to 18.5 mm)."""
    _, pads, truth, sim = held
    Gi, Gd = demo_task()
    completer, object_T_camera = ShapeCompleter(), np.linalg.inv(sim.world_T_tcp) @ sim.world_T_camera
    found = {6: [], 0: []}
    for seed in range(10, 16):
        depth, Pv = held_view(sim, seed)
        seen = SeenFree(depth, sim.camera, object_T_camera)
        for close_depth, points in found.items():
            c = completer.complete(Pv, "hammer", pads=pads, free=seen, close_depth=close_depth)
            cloud = ObjectCloud(c.Po, c.normals, c.f)
            k = cloud.push_point(Gi.g1[None], Gi.g2[None], (Gd.g1 - Gi.g1)[None])[0]
            if k >= 0:
                points.append(cloud.points[k])
    assert len(found[6]) > len(found[0])
    assert truth.nearest(np.array(found[6]))[0].max() < 0.01


def test_the_mirrored_visible_side_brings_the_hidden_side_nearer_the_truth(held, seen):  # noqa: F811
    """Bug it catches: the mirror about the wrong plane or not used (mirror_tol ignored). On the held
    hammer Pv lies on the camera's side of the handle; mirrored about the grasp it is the side under
    g2, where the decoder is 1 to 3 mm off: Pr's median distance to the true surface falls (measured
    1.94 -> 1.66 mm without filling the holes)."""
    Pv, pads, truth, _ = held
    completer = ShapeCompleter()
    plain = completer.complete(Pv, "hammer", pads=pads, mirror_tol=0.0, close_depth=0)
    mirrored = completer.complete(Pv, "hammer", pads=pads, close_depth=0)
    before, after = (np.median(truth.nearest(c.Pr)[0]) for c in (plain, mirrored))
    assert after < before - 0.0002


def test_visible_points_inside_a_finger_are_dropped(held):  # noqa: F811
    """Bug it catches: Kinect points inside a holding finger (its own edge pixels, or noise behind a
    pad) kept in Pv: the planner then finds the initial grasp's finger in the object and refuses it.
    Points put 4 mm behind either pad (inside the finger) are gone from Po; those 1 mm behind (noise
    within finger_margin) and the rest of Pv stay, row for row."""
    Pv, pads, _, _ = held
    behind = np.array([p.tip + 0.01 * p.along - d * p.normal for p in pads for d in (0.004, 0.001)])
    c = ShapeCompleter().complete(np.r_[Pv, behind], "hammer", pads=pads, mls_k=0, close_depth=0)
    assert c.n_measured == len(Pv) + 2
    assert np.allclose(c.Po[: len(Pv)], Pv) and np.allclose(c.Po[len(Pv) : c.n_measured], behind[1::2])


def test_only_an_end_the_camera_did_not_see_is_drawn_on_and_only_while_hidden():
    """Bug it catches: an end the camera saw extended too, or the extension not stopping where the
    view stops hiding it. A rod along x, 1 m from the camera, behind a plate at 0.5 m (the gripper's
    shadow, say) that hides the rod and, beyond the plate's edge, the wall 2 m away; the camera saw
    the rod's +x end only. With the plate over everything the -x end goes on by the reach (2 cm) and
    the +x end does not move; with the plate's edge over x = -0.06 the -x end stops there (1 cm on)."""
    camera = Camera(width=400, height=400, fx=2000.0, fy=2000.0, cx=200.0, cy=200.0)  # 0.5 mm a pixel at 1 m
    x = np.linspace(-0.05, 0.05, 201)
    rod = np.concatenate([np.c_[x, np.full_like(x, y), np.ones_like(x)] for y in (-0.003, 0.0, 0.003)])
    seen_part = rod[rod[:, 0] > 0.045]
    for edge, reach, end in ((-1.0, 0.02, -0.07), (-0.06, 0.05, -0.06)):
        depth = np.full((400, 400), 0.5)  # the plate
        depth[:, : max(0, int(2000.0 * edge + 200.0))] = 2.0  # the wall, where the plate ends
        E = extended(rod, seen_part, SeenFree(depth, camera, np.eye(4)), reach)
        assert len(E) and E[:, 0].max() <= 0.05 + 1e-9, "the seen +x end was drawn on"
        assert abs(E[:, 0].min() - end) <= 0.002, (edge, E[:, 0].min())


def test_an_end_in_the_grippers_shadow_is_drawn_on_to_where_the_view_says_the_object_ends():
    """Bug it catches: the completed object's end left where the prior put it when the camera could not
    see past the holding gripper (CompletionSettings.extend_reach ignored, SeenFree.hidden turned, or
    an end the camera saw extended too). The spoon held 5 cm from its handle's end: the gripper hides
    that part of the handle, the prior makes it about 5 cm short, and the demo's slide along the
    handle has no object there (bench_bag_plans on spoon_40: 0 of 40 frames planned). Drawn on, the
    three rays along the handle beyond the fingers hit a face turned against them (normal within 60
    degrees) within 12 mm of the true end (measured 4 to 7 mm; 1 to 8 mm on two other noise seeds:
    where the view sees past the handle), none without, and the bowl's end, which the camera saw,
    stays put."""
    sim = HeldObjectSim(ycb_shape("spoon"), held_pose(-0.05))  # the handle's end at x = -0.055
    depth, Pv = held_view(sim, 5)
    pads = RobotView().finger_pads(sim.q)
    seen = SeenFree(depth, sim.camera, np.linalg.inv(sim.world_T_tcp) @ sim.world_T_camera)
    starts = np.array([[-0.02, y, 0.0] for y in (-0.004, 0.0, 0.004)])
    ray = np.tile([-1.0, 0.0, 0.0], (len(starts), 1))
    Po, hits = {}, {}
    for reach in (0.06, 0.0):
        c = ShapeCompleter().complete(Pv, "spoon", pads=pads, free=seen, extend_reach=reach)
        cloud = ObjectCloud(c.Po, c.normals, c.f)
        k = cloud.raycast(starts, ray, 0.0, cloud.diameter)
        k = k[k >= 0]
        Po[reach], hits[reach] = c.Po, cloud.points[k[cloud.normals[k, 0] < -0.5]]
    assert len(hits[0.0]) == 0 and len(hits[0.06]) == 3, {r: len(h) for r, h in hits.items()}
    assert np.abs(hits[0.06][:, 0] + 0.055).max() < 0.012, hits[0.06]
    assert abs(Po[0.06][:, 0].max() - Po[0.0][:, 0].max()) < 0.002


@pytest.mark.parametrize("seed", [2, 5])
def test_where_the_mirror_is_the_decoded_points_near_it_give_way(seed):
    """Bug it catches: decoded points kept beside the mirrored visible side (only those within
    visible_gap of it dropped). The gelatin box held across its 30 mm side (box_40's grasp): at the
    demo's desired grasp, 3 cm along the box, the decoded hidden face drifts up to 4 mm outside the
    true one, into finger 2's pad, and the planner refuses the turned grasp there (10 of 40 frames of
    box_40). With the mirrored side winning, the completed hidden face in that band lies within 2.5
    mm of the true face (99th percentile; measured 1.55 and 0.88 mm on these noise seeds, 3.59 and
    4.01 mm before)."""
    sim = HeldObjectSim(ycb_shape("gelatin_box"), held_pose(0.0, 90.0, 0.02))  # faces at y = +-15 mm
    depth, Pv = held_view(sim, seed)
    seen = SeenFree(depth, sim.camera, np.linalg.inv(sim.world_T_tcp) @ sim.world_T_camera)
    Po = ShapeCompleter().complete(Pv, "box", pads=RobotView().finger_pads(sim.q), free=seen).Po
    band = (Po[:, 1] > 0.008) & (Po[:, 0] < -0.02) & (Po[:, 0] > -0.04) & (np.abs(Po[:, 2]) < 0.008)
    assert band.sum() > 50
    assert np.percentile(Po[band, 1] - 0.015, 99) < 0.0025

"""The grasp's contacts as observations of the hidden side: finger pads, contact patch, completion with them."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

import yumi_description as yd
from dmg_executor.sim import HeldObjectSim
from dmg_perception.camera import depth_to_points
from dmg_perception.completion import ShapeCompleter
from dmg_perception.contacts import contact_patch, inside_fingers
from dmg_perception.pipeline import RobotView
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import pose, ycb_shape
from dmg_planner.cloud import ObjectCloud

GRASP_X = 0.05  # the demo's scene: the YCB hammer held by its handle, 5 cm from its origin


def held_view(sim: HeldObjectSim, seed: int):
    """One noisy depth frame of sim (seeded) and its Pv: self-filtered and segmented as perception_node does."""
    depth = sim.depth(np.random.default_rng(seed))
    shapes = yd.link_shapes(sim.model, sim.collision_model, sim.q, skip_links=yd.CAMERA_LINKS)
    f = SelfFilter(sim.camera).apply(depth, shapes, np.linalg.inv(sim.world_T_camera))
    P, _ = depth_to_points(f.depth, sim.camera)
    return depth, Segmenter().segment(P, sim.world_T_camera, sim.world_T_tcp).Pv


@pytest.fixture(scope="module")
def held():
    """One noisy frame of the simulated YuMi holding the hammer: Pv, the finger pads, the true surface."""
    sim = HeldObjectSim(ycb_shape("hammer"), pose((GRASP_X, 0.0, 0.0)))
    _, Pv = held_view(sim, 3)
    pads = RobotView().finger_pads(sim.q)
    T = sim.tcp_T_object
    S, N = sim.shape.sample_surface(20000, rng=0)
    return Pv, pads, ObjectCloud(S @ T[:3, :3].T + T[:3, 3], N @ T[:3, :3].T), sim


def offsets_under_finger(Po: np.ndarray, truth: ObjectCloud, side: int) -> np.ndarray:
    """Where Po lies along the true outward normal [m] (- inside) at the true surface under finger
    `side` (-1: g1, +1: g2) along the demo's slide, 0 to 3.5 cm along the handle."""
    path = np.array([[x, side * 0.0145, 0.0] for x in np.arange(0.0, -0.0351, -0.005)])
    at = truth.nearest(path)[1]
    near = cKDTree(Po).query(truth.points[at])[1]
    return np.einsum("ij,ij->i", Po[near] - truth.points[at], truth.normals[at])


def distance_under_finger(Po: np.ndarray, truth: ObjectCloud, side: int) -> float:
    """Median distance to the true surface [m] of Po's points within 4 mm of the line along which
    finger `side` slides (0 to 3.5 cm along the handle at y = side x 14.5 mm)."""
    near_line = (
        (np.hypot(Po[:, 1] - side * 0.0145, Po[:, 2]) < 0.004) & (Po[:, 0] <= 0) & (Po[:, 0] >= -0.035)
    )
    return float(np.median(truth.nearest(Po[near_line])[0]))


def test_finger_pads_are_the_fingertips_facing_each_other(held):
    """The pads come from the fingertip frames at the joint state: g1 and g2 of the grasp, 2 x the
    finger travel apart on the gripper's y axis, each facing the other, reaching towards the palm."""
    _, pads, _, sim = held
    p1, p2 = pads
    assert np.allclose(p1.tip, [0, -sim.finger, 0], atol=1e-6)
    assert np.allclose(p2.tip, [0, sim.finger, 0], atol=1e-6)
    assert np.allclose(p1.normal, [0, 1, 0]) and np.allclose(p2.normal, [0, -1, 0])
    assert np.allclose(p1.along, [0, 0, -1])  # the tcp's z points from the palm to the fingertips
    C = contact_patch(pads, 0.004)
    assert np.allclose(np.abs(C[:, 1]), sim.finger) and (C[:, 2] <= 1e-9).all()
    assert np.linalg.norm(C - np.where(C[:, 1:2] < 0, p1.tip, p2.tip), axis=1).max() <= 0.004 + 1e-9
    inside = inside_fingers(np.array([[0, sim.finger + 0.002, -0.01], [0, sim.finger - 0.002, -0.01]]), pads)
    assert inside.tolist() == [True, False]


def test_contacts_put_the_hidden_side_under_the_fingers_on_the_true_surface(held):
    """Bug it catches: the contact patch left out of Diff in (2) and (1) (contact_weight ignored),
    or the patch off the pad plane (3 mm behind it). Without the contacts the completed handle lies about
    2 mm inside the true surface under the hidden-side finger g2 along the demo's 3 cm slide (the
    planner refuses or misplaces grasps there); with them it must lie within 0.6 mm (median) and
    less than half as far off as without, while the visible side under g1 stays as good."""
    Pv, pads, truth, _ = held
    completer = ShapeCompleter()
    without = completer.complete(Pv, "hammer")
    with_contacts = completer.complete(Pv, "hammer", pads=pads)
    before, after = (offsets_under_finger(c.Po, truth, +1) for c in (without, with_contacts))
    print(f"g2 offsets without contacts {1000 * before} mm, with {1000 * after} mm")
    assert np.median(before) < -0.001  # the figure to beat: the current completion is inside there
    assert abs(np.median(after)) < 0.0006
    assert np.abs(after).mean() < 0.5 * np.abs(before).mean()
    d_before, d_after = (distance_under_finger(c.Po, truth, +1) for c in (without, with_contacts))
    print(f"Po under g2 to the true surface: {1000 * d_before:.2f} mm without, {1000 * d_after:.2f} with")
    assert d_after < 0.45 * d_before
    g1_before, g1_after = (offsets_under_finger(c.Po, truth, -1) for c in (without, with_contacts))
    assert np.abs(g1_after).mean() < np.abs(g1_before).mean() + 0.0003
    assert with_contacts.n_contact > 0 and not inside_fingers(with_contacts.Pr, pads).any()

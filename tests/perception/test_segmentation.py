"""Segmentation of the held object on rendered scenes: table and clutter go, the object stays."""

import numpy as np
import pytest

import yumi_description as yd
from dmg_executor.sim import HeldObjectSim
from dmg_perception.camera import depth_to_points
from dmg_perception.exceptions import CloudError
from dmg_perception.geometry import nn_distances
from dmg_perception.scene import OBJECT
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import make_hammer, pose, ycb_shape

from .conftest import tcp_T_hammer


def test_segments_the_hammer_from_table_and_clutter(held_hammer_cluttered):
    s = held_hammer_cluttered
    f = SelfFilter(s.camera).apply(s.frame.depth, s.shapes, np.linalg.inv(s.world_T_camera))
    P, pix = depth_to_points(f.depth, s.camera)
    seg = Segmenter().segment(P, s.world_T_camera, s.world_T_tcp)
    assert seg.table_removed > 1000
    truth = s.frame.labels.reshape(-1)[pix] == OBJECT
    chosen = np.zeros(len(P), bool)
    chosen[seg.indices] = True
    assert (truth & chosen).sum() / chosen.sum() > 0.98  # precision
    assert (truth & chosen).sum() / truth.sum() > 0.9  # recall
    # Pv is in the gripper (object) frame: on the hammer's surface placed by tcp_T_hammer
    surface, _ = ycb_shape("hammer").sample_surface(40000, rng=0)
    surface = surface @ tcp_T_hammer[:3, :3].T + tcp_T_hammer[:3, 3]
    assert np.median(nn_distances(seg.Pv, surface)) < 0.004


def test_nothing_near_the_grasp_is_an_error(held_hammer):
    s = held_hammer
    far = np.array([[5.0, 5.0, 5.0]] * 50)
    with pytest.raises(CloudError):
        Segmenter().segment(far, s.world_T_camera, s.world_T_tcp)
    with pytest.raises(CloudError):
        Segmenter().segment(np.full((20, 3), np.nan), s.world_T_camera, s.world_T_tcp)


def test_keeps_both_sides_of_a_thin_handle_behind_the_gripper():
    """A thin hammer handle is hidden by the fingers and the gripper body on one side of the grasp;
    the part beyond that gap is still the object (with a 4 cm seed radius it was dropped)."""
    hammer = make_hammer(0.30, 0.011, 0.122, 0.024, 0.026, round_head=True)
    sim = HeldObjectSim(hammer, pose((0.0, 0.0, 0.0)))  # held in the middle: ends at x = -0.15 and +0.15
    depth = sim.depth(np.random.default_rng(0))  # Kinect noise: edges lost around the fingers
    shapes = yd.link_shapes(sim.model, sim.collision_model, sim.q, skip_links=yd.CAMERA_LINKS)
    f = SelfFilter(sim.camera).apply(depth, shapes, np.linalg.inv(sim.world_T_camera))
    P, _ = depth_to_points(f.depth, sim.camera)
    Pv = Segmenter().segment(P, sim.world_T_camera, sim.world_T_tcp).Pv
    assert Pv[:, 0].max() > 0.12 and Pv[:, 0].min() < -0.12  # the head's side and the handle's end

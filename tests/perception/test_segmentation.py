"""Segmentation of the held object on rendered scenes: table and clutter go, the object stays."""

import numpy as np
import pytest

from dmg_perception.camera import depth_to_points
from dmg_perception.exceptions import CloudError
from dmg_perception.geometry import nn_distances
from dmg_perception.scene import OBJECT
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import ycb_shape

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

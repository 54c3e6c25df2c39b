"""Views of the held object fused in the gripper frame: less noisy than one frame, restarted when it moves."""

import numpy as np
import pytest

import yumi_description as yd
from dmg_executor.sim import HeldObjectSim
from dmg_perception.camera import depth_to_points
from dmg_perception.fusion import ViewFusion
from dmg_perception.geometry import nn_distances
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import pose, ycb_shape


def views(sim: HeldObjectSim, n: int, seed: int):
    """n noisy Kinect frames of the held object: (Pv in the gripper frame, gripper_T_camera)."""
    rng = np.random.default_rng(seed)
    shapes = yd.link_shapes(sim.model, sim.collision_model, sim.q, skip_links=yd.CAMERA_LINKS)
    self_filter, segmenter = SelfFilter(sim.camera), Segmenter()
    gripper_T_camera = np.linalg.inv(sim.world_T_tcp) @ sim.world_T_camera
    out = []
    for _ in range(n):
        f = self_filter.apply(sim.depth(rng), shapes, np.linalg.inv(sim.world_T_camera))
        P, _ = depth_to_points(f.depth, sim.camera)
        out.append((segmenter.segment(P, sim.world_T_camera, sim.world_T_tcp).Pv, gripper_T_camera))
    return out


@pytest.fixture(scope="module")
def held():
    sim = HeldObjectSim(ycb_shape("hammer"), pose((0.05, 0.0, 0.0)))
    S, _ = sim.shape.sample_surface(200000, rng=0)
    T = sim.tcp_T_object
    return sim, views(sim, 10, seed=11), S @ T[:3, :3].T + T[:3, 3]


def test_fused_cloud_is_less_noisy_than_one_frame(held):
    """Bug it catches: a fusion that keeps only the newest view, or averages points across pixels
    (the median per pixel of the newest camera): 10 fused frames must lie at least 35 % closer to
    the true surface (median and 90th percentile) than each single frame, and cover as much of it."""
    sim, vs, truth = held
    fusion = ViewFusion(window=10)
    for Pv, gripper_T_camera in vs:
        assert not fusion.add(Pv, gripper_T_camera, sim.camera)  # it stands still: no restart
    assert fusion.full and len(fusion) == 10
    F = fusion.fused()
    d_fused = nn_distances(F, truth)
    for Pv, _ in vs:
        d = nn_distances(Pv, truth)
        assert np.median(d_fused) < 0.65 * np.median(d)
        assert np.percentile(d_fused, 90) < 0.65 * np.percentile(d, 90)
    assert len(F) > 0.95 * np.mean([len(Pv) for Pv, _ in vs])
    # and the surface it covers is the views' own: every fused point has view points around it
    assert np.percentile(nn_distances(F, vs[-1][0]), 95) < 0.005


def test_one_view_is_itself_and_a_moved_object_restarts_the_window(held):
    """One view fused is that view; the robot moving (a push), or a view of the object moved 1 cm
    in the gripper, drops the older views (bug it catches: fusing across a push, which smears two
    poses into one cloud)."""
    sim, vs, _ = held
    fusion = ViewFusion(window=5)
    Pv, gTc = vs[0]
    fusion.add(Pv, gTc, sim.camera)
    assert np.allclose(np.sort(fusion.fused(), axis=0), np.sort(Pv, axis=0), atol=1e-9)
    fusion.add(*vs[1], sim.camera, q=sim.q)
    assert len(fusion) == 2
    assert not fusion.add(*vs[2], sim.camera, q=sim.q + 1e-4)  # the joints' noise: still
    assert fusion.add(*vs[3], sim.camera, q=sim.q + 0.01) and len(fusion) == 1  # a joint moved
    fusion.add(*vs[4], sim.camera)
    assert fusion.add(vs[5][0] + [0.0, 0.0, 0.01], gTc, sim.camera) and len(fusion) == 1  # pushed
    with pytest.raises(ValueError):
        ViewFusion(window=0)

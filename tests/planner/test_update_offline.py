"""Incremental update with a new cloud, and the offline (2018) DMG baseline, on the box."""

from __future__ import annotations

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.geometry import axis_angle_matrix, matrix_to_quat
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel
from dmg_planner.offline import OfflineDMG
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan
from dmg_planner.replay import replay

from .helpers import box_cloud

GI = Grasp([-0.02, -0.015, -0.01], [-0.02, 0.015, -0.01], [1, 0, 0, 0])
GD = Grasp(
    [0.02, -0.015, 0.01], [0.02, 0.015, 0.01], matrix_to_quat(axis_angle_matrix([0, 1, 0], -np.pi / 2))
)


def test_update_keeps_what_the_new_cloud_confirms_and_drops_the_rest():
    old = box_cloud(5000, seed=0)
    dmg = new_dmg(old)
    assert plan(dmg, GI, GD).success
    before = dmg.stats()
    # the same box seen again, now with f = 0.5 on its +x half ...
    new = box_cloud(5000, seed=1)
    f = np.where(new.points[:, 0] > 0, 0.5, 0.9)
    kept = dmg.updated(ObjectCloud(new.points, new.normals, f))
    assert dmg.stats() == before  # the stored graph is left as it was
    assert 0.8 * before["nodes"] <= kept.stats()["nodes"] <= before["nodes"]
    fs = {round(n.f, 2) for n in kept.nodes if n.id not in kept.desired}
    assert fs <= {0.5, 0.9, 1.0} and 0.5 in fs
    assert all(e.g <= 1.0 for e in kept.edges.values()) and any(e.g < 0.95 for e in kept.edges.values())
    again = plan(kept, GI, GD)
    assert again.success and again.stats["reused"]
    # ... and a cloud where the +x third of the box is gone: nodes there are dropped
    cut = new.points[:, 0] < 0.015
    smaller = dmg.updated(ObjectCloud(new.points[cut], new.normals[cut]))
    assert all(n.p[0] < 0.015 + 0.003 for n in smaller.nodes if n.id not in smaller.desired)
    assert smaller.stats()["nodes"] < kept.stats()["nodes"]


def test_offline_dmg_plans_on_the_whole_graph():
    """Planted bugs caught: another seed resolution than 13 mm (10 mm: 72 cells a face), the plan's
    rotations dropped (the gripper in the box, err_o 54 %), Theta ignored when choosing the path's angles (collisions)."""
    cloud = box_cloud(6000)
    gripper = GripperModel.from_config()
    off = OfflineDMG.build(cloud, gripper, DMGParams())
    s = off.stats()
    # 13 mm cells on the two 89 x 73 mm faces across 30 mm (8 x 6 = 48 cells each, a few of them two
    # nodes where Theta splits in two runs; measured 55 and 51), nothing on the faces too wide to grasp
    assert all(abs(abs(n.a[1]) - 1) < 0.05 for n in off.nodes)
    per_face = [sum(np.sign(n.a[1]) == side for n in off.nodes) for side in (1, -1)]
    assert all(44 <= k <= 60 for k in per_face), per_face
    assert s["components"] >= 2
    res = off.plan_offline(GI, GD)
    assert res.success, res.message
    rr = replay(cloud, gripper, GI, GD, res.motions)
    assert rr.valid, rr.problems  # every grasp on the way on the box, in range and free of it
    assert rr.err_p_cm < 1.0  # the goal is the nearest node: bounded by the seed resolution
    assert rr.err_o_percent < 1.0  # measured 0.0: the desired orientation, turned by 90 degrees
    assert all((a, b) in off.edges for a, b in zip(res.path.nodes[:-1], res.path.nodes[1:], strict=True))

"""plan(): one in-hand planning request on an online DMG (build or reuse, grow, search, motions)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.dmg import GrowStats, OnlineDMG
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel
from dmg_planner.motions import Motion
from dmg_planner.params import DMGParams
from dmg_planner.search import CRITERIA, Path, search, to_motions


@dataclass
class PlanResult:
    """The answer to one planning request."""

    success: bool
    message: str
    motions: list[Motion] = field(default_factory=list)
    final_grasp: Grasp | None = None
    certainty: float = 0.0
    stats: dict = field(default_factory=dict)
    path: Path | None = None

    def to_dict(self) -> dict:
        """The result as dmg-plan's --json object."""
        return {
            "success": self.success,
            "message": self.message,
            "motions": [m.to_dict() for m in self.motions],
            "final_grasp": self.final_grasp.to_dict() if self.final_grasp is not None else None,
            "certainty": float(self.certainty),
            "stats": self.stats,
        }


def contact_tolerance(cloud: ObjectCloud, params: DMGParams) -> float:
    """params.contact_tol, widened to 2.5 times the cloud's surface noise (at most 6 mm), and to
    3.5 mm on a completed cloud (some f below f_certain): its hidden side is that far off."""
    return gripper_for(cloud, params).contact_tol


def new_dmg(
    cloud: ObjectCloud, params: DMGParams | None = None, gripper: GripperModel | None = None
) -> OnlineDMG:
    """An empty online DMG for a cloud (the YuMi gripper, its contact tolerance fitted to the noise)."""
    params = params or DMGParams()
    return OnlineDMG(cloud, gripper or gripper_for(cloud, params), params)


def gripper_for(cloud: ObjectCloud, params: DMGParams) -> GripperModel:
    """The YuMi gripper with its contact tolerance and outlier count fitted to the cloud's noise."""
    gripper = GripperModel.from_config(palm_margin=params.palm_margin)
    return gripper.fitted_to(cloud, params.contact_tol, params.f_certain)


def plan(
    dmg: OnlineDMG, Gi: Grasp, Gd: Grasp, criterion: str = "shortest", t0: float | None = None
) -> PlanResult:
    """Grow dmg (Algorithm 1) until Gd is reachable from Gi, then search it (Sec. IV-F).

    Raises GraspError (dmg_planner.exceptions) for grasps that are off the object, too wide or badly oriented. A request
    without a solution returns success=False with the graph kept as it grew.
    """
    t0 = time.perf_counter() if t0 is None else t0
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; use {' or '.join(CRITERIA)}")
    reused = len(dmg.nodes) > 0
    task = dmg.add_task(Gi, Gd)
    found: dict = {}
    if np.linalg.norm(Gi.g1 - Gd.g1) < 1e-6 and np.linalg.norm(Gi.g2 - Gd.g2) < 1e-6:
        found["path"] = Path([task.ni1], [Gi.g2], 1, 0.0, 0.0)  # same contacts: a rotation at most

    def solved() -> bool:
        path = search(dmg, task, criterion)
        if path is not None:
            found["path"] = path
        return path is not None

    st = dmg.grow(task, solved) if not found else GrowStats(reached=True)
    stats = dict(dmg.stats(), expansions=st.expansions, iterations=st.iterations, reused=reused)
    path = found.get("path")
    if path is None:
        stats["time_s"] = time.perf_counter() - t0
        why = (
            "the queue ran empty"
            if not (dmg.queue or dmg.queue_single)
            else f"max_it={dmg.params.max_it} reached"
        )
        return PlanResult(False, f"no path from the initial to the desired grasp ({why})", stats=stats)
    motions, final = to_motions(dmg, path, Gi, Gd)
    stats["time_s"] = time.perf_counter() - t0
    n_rot = sum(m.type == "rotation" for m in motions)
    msg = (
        f"{len(motions) - n_rot} translations and {n_rot} rotations, principal finger {path.principal}, "
        f"{st.iterations} iterations"
    )
    return PlanResult(True, msg, motions, final, path.certainty, stats, path)

"""plan(): one in-hand planning request on an online DMG (build or reuse, grow, search, motions)."""

from __future__ import annotations

import copy
import dataclasses
import functools
import time
from dataclasses import dataclass, field

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.dmg import GrowStats, OnlineDMG
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel
from dmg_planner.motions import Motion
from dmg_planner.params import DMGParams
from dmg_planner.search import CRITERIA, Path, search, to_motions, unpressable_edge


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
    return _yumi_gripper(params.palm_margin).fitted_to(cloud, params.contact_tol, params.f_certain)


@functools.lru_cache(maxsize=8)
def _yumi_gripper(palm_margin: float) -> GripperModel:
    """GripperModel.from_config, read once per palm margin (reading the YAML takes 1.4 ms, a few % of a
    request); fitted_to returns a new gripper, so the one kept here is never changed."""
    return GripperModel.from_config(palm_margin=palm_margin)


def working_copy(dmg: OnlineDMG) -> OnlineDMG:
    """A copy of dmg that a request may grow while dmg itself stays as it is (the stored graph).

    The graph (edges, components, queues) is copied; the cloud, the gripper and the parameters,
    which a request never changes in place, are shared. The nodes are shared until one of the two
    graphs changes one (growth clears Phi and sets opposites): that graph copies it first
    (Graph.own). A component is copied (merges change its frame and count).
    """
    kw = {}
    for f in dataclasses.fields(dmg):
        v = getattr(dmg, f.name)
        if f.name in ("cloud", "gripper", "params"):
            kw[f.name] = v
        elif f.name == "comps":
            kw[f.name] = {c: dataclasses.replace(C) for c, C in v.items()}
        elif f.name == "out":
            kw[f.name] = {a: list(bs) for a, bs in v.items()}
        else:  # nodes (shared, above), edges (an Edge never changes), parent, queues, sets of node ids
            kw[f.name] = copy.copy(v)
    out = OnlineDMG(**kw)
    out._memo = dmg._memo  # same cloud and gripper: the same free angles and face patches
    out._shared = set(range(len(out.nodes)))
    dmg._shared = set(range(len(dmg.nodes)))  # dmg grown later copies its nodes too
    return out


def plan(
    dmg: OnlineDMG,
    Gi: Grasp,
    Gd: Grasp,
    criterion: str = "shortest",
    t0: float | None = None,
    budget_s: float | None = None,
    cancelled=None,
) -> PlanResult:
    """Grow dmg (Algorithm 1) until Gd is reachable from Gi, then search it (Sec. IV-F).

    Args:
        t0: time.perf_counter() at the start of the request (default: now). stats["time_s"] is the
            time from t0 to the end of this call: a caller that takes t0 before building the cloud
            (planner_node, the benchmarks) counts the cloud's KD-tree, ray grid and gripper fit in it.
            stats["split_s"] divides it: cloud (t0 to this call), growth (grasp checks, grasp nodes,
            Algorithm 1 without its searches), search (Dijkstra, Sec. IV-F) and motions (the path
            turned into M).
        budget_s: the request's time budget from t0 [s]; growth stops once it is spent.
        cancelled: returns True when growth must stop now (the node shutting down).

    Raises GraspError (dmg_planner.exceptions) for grasps that are off the object, too wide, badly
    oriented or whose gripper collides with the object at their own angle. A request without a
    solution returns success=False with the graph kept as it grew; one stopped by its budget or
    cancelled returns success=False with stats["stopped"] True (its partial growth is in dmg).
    """
    t_call = time.perf_counter()
    t0 = t_call if t0 is None else t0
    t_search, t_motions = [0.0], [0.0]
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; use {' or '.join(CRITERIA)}")
    thetas = dmg.check_grasp(Gi, desired=False), dmg.check_grasp(Gd, desired=True)  # before the graph changes
    reused = len(dmg.nodes) > 0
    task = dmg.add_task(Gi, Gd, thetas)
    found: dict = {}
    if np.linalg.norm(Gi.g1 - Gd.g1) < 1e-6 and np.linalg.norm(Gi.g2 - Gd.g2) < 1e-6:
        found["path"] = Path([task.ni1], [Gi.g2], 1, 0.0, 0.0)  # same contacts: a rotation at most

    def solved() -> bool:
        """A path whose M a pusher can press (params.pusher_reach): an edge M cannot press is dropped
        and the graph searched again (and grown further when no other path is left)."""
        while True:
            t = time.perf_counter()
            path = search(dmg, task, criterion)
            t_search[0] += time.perf_counter() - t
            if path is None:
                return False
            t = time.perf_counter()
            M = to_motions(dmg, path, Gi, Gd)
            bad = unpressable_edge(dmg, path, M[0], Gi) if dmg.params.pusher_reach else None
            t_motions[0] += time.perf_counter() - t
            if bad is None:
                found["path"], found["M"] = path, M
                return True
            dmg.drop_edge(*bad)
            if stop():  # the budget or a cancel: growth ends with no path
                return False

    def stop() -> bool:
        over = budget_s is not None and time.perf_counter() - t0 > budget_s
        return over or (cancelled is not None and cancelled())

    st = dmg.grow(task, solved, stop=stop) if not found else GrowStats(reached=True)
    stats = dict(dmg.stats(), expansions=st.expansions, iterations=st.iterations, reused=reused)
    stats["stopped"] = st.stopped
    t_grown = time.perf_counter()
    stats["time_s"] = t_grown - t0
    split = {
        "cloud": t_call - t0,
        "growth": t_grown - t_call - t_search[0] - t_motions[0],
        "search": t_search[0],
        "motions": t_motions[0],
    }
    stats["split_s"] = split
    path = found.get("path")
    if path is None:
        return PlanResult(False, _no_path_message(dmg, st, budget_s, stats["time_s"]), stats=stats)
    t = time.perf_counter()
    motions, final = found["M"] if "M" in found else to_motions(dmg, path, Gi, Gd)
    stats["time_s"] = time.perf_counter() - t0
    split["motions"] += stats["time_s"] - (t - t0)
    n_rot = sum(m.type == "rotation" for m in motions)
    msg = (
        f"{len(motions) - n_rot} translations and {n_rot} rotations, principal finger {path.principal}, "
        f"{st.iterations} iterations"
    )
    return PlanResult(True, msg, motions, final, path.certainty, stats, path)


def plan_reusing(
    dmg: OnlineDMG,
    Gi: Grasp,
    Gd: Grasp,
    criterion: str = "shortest",
    t0: float | None = None,
    budget_s: float | None = None,
    cancelled=None,
) -> tuple[PlanResult, OnlineDMG]:
    """plan() on dmg, a graph grown for earlier requests, and where that finds no path (not stopped by
    the budget or a cancel) plan() again on a graph grown afresh from this request's grasps on the same
    cloud, gripper and parameters. Returns the result and the graph it comes from (dmg, or the fresh
    graph when it found the path).

    Beyond the paper, which grows a graph per request: a stored graph's nodes and components were
    made from other starts, and growth through them makes no node near a stored one and never
    expands a stored node again, so it can miss a path that growth from this start finds at once (a
    grasp measured 5 mm deeper and 1 cm short of the goal: no path in 300 iterations on the stored
    graph, a path in 3 on a fresh one). The fresh graph shares dmg's memo (the same cloud and
    gripper); stats["regrown"] says whether it was used.
    """
    t0 = time.perf_counter() if t0 is None else t0
    res = plan(dmg, Gi, Gd, criterion, t0=t0, budget_s=budget_s, cancelled=cancelled)
    res.stats["regrown"] = False
    if res.success or res.stats["stopped"] or not res.stats["reused"]:
        return res, dmg
    fresh = OnlineDMG(dmg.cloud, dmg.gripper, dmg.params)
    fresh._memo = dmg._memo
    again = plan(fresh, Gi, Gd, criterion, t0=t0, budget_s=budget_s, cancelled=cancelled)
    again.stats["regrown"] = True
    if not again.success:
        res.message += f"; nor on a graph grown afresh from these grasps ({again.message})"
        res.stats["time_s"] = again.stats["time_s"]
        return res, dmg
    again.message += (
        f" (on a graph grown afresh from these grasps: the stored graph found no path in "
        f"{res.stats['iterations']} iterations)"
    )
    return again, fresh


def _no_path_message(dmg: OnlineDMG, st: GrowStats, budget_s: float | None, elapsed_s: float) -> str:
    """Why growth ended without a path: the budget, a cancel, an empty queue or max_it."""
    if st.stopped and budget_s is not None and elapsed_s > budget_s:
        return (
            f"time budget of {budget_s:g} s exceeded ({elapsed_s:.2f} s, {st.iterations} iterations) "
            "before a path was found"
        )
    if st.stopped:
        return f"stopped after {st.iterations} iterations ({elapsed_s:.2f} s): the planner is shutting down"
    why = (
        "the queue ran empty"
        if not (dmg.queue or dmg.queue_single)
        else f"max_it={dmg.params.max_it} reached"
    )
    return f"no path from the initial to the desired grasp ({why})"

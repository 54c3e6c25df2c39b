"""Perception to plan on every frame of a bag: how often does the demo's task plan on the completed cloud?

    dmg-record-sim --out out/bags/hammer_40 --frames 40 --seed 7      # once: 40 frames of the demo's scene
    nice .venv/bin/python bench/bench_bag_plans.py --bag out/bags/hammer_40 [--set iterations=40 ...] [--weights FILE]
    # another held object or grasp: the same --object/--grasp-x/--roll as recorded, e.g.
    dmg-record-sim --out out/bags/box_40 --frames 40 --seed 13 --object gelatin_box --grasp-x 0 --roll 90
    nice .venv/bin/python bench/bench_bag_plans.py --bag out/bags/box_40 --truth gelatin_box --object-class box \
        --grasp-x 0 --roll 90

For each depth image of the bag (with the nearest joint state and the latest camera_info), what
perception_node does (self-filter, segmentation into the gripper frame, completion with the given
settings, by default the node's), then what planner_node does with the completed cloud for the
demo's task (scripts/demo.py: slide the grasp 3 cm along the handle and turn it by 20 degrees, from
the grasp the bag's joint states hold, the
partial-shape parameters of Sec. V-B unless --param overrides them, most certain path), on a fresh
graph per frame; perception_node's free space (the frame's raw depth) unless --no-free-space. Reported:
frames that planned, why the others did not, the distance of the initial grasp's contacts to the
cloud, whether each plan is valid when replayed kinematically on the true shape (fingertips on the
object, opening in range, gripper free), the motions per plan (median, max), how many frames' clouds
have a push point for the straight slide from the initial grasp (the ray from the grasp centre along
the slide leaves the cloud there and passes (3)), how far the plans' push points lie from the true
surface (a pusher meets the real object that much before or after its planned contact), the
completion and planning times.

Levers (docs/BENCHMARKS.md, "Perception to plan"):
    --no-contacts   complete without the grasp's finger pads (perception_node's use_contacts:=false)
    --oracle hidden plan on Po's visible side with the true hidden side instead of Pr (a perfect prior)
    --oracle truth  plan on true surface samples alone, as many as Po has (f as if completed)
    --fuse N        complete the last N frames fused in the gripper frame (fusion.ViewFusion; perception_node's
                    fuse_frames), not each frame alone; the first N-1 frames fuse the frames so far
    --first N       only the bag's first N frames (for quick tuning; figures are on all frames)
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dmg_executor.bag import read_bag
from dmg_executor.exceptions import BagError
from dmg_perception.camera import Camera, depth_to_meters
from dmg_perception.cloud_msg import image_to_depth
from dmg_perception.completion import ShapeCompleter, settings_with
from dmg_perception.exceptions import WeightsError
from dmg_perception.free_space import SeenFree
from dmg_perception.fusion import ViewFusion
from dmg_perception.geometry import nn_distances, outward_normals
from dmg_perception.pipeline import RobotView, process_frame
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter
from dmg_perception.shapes import held_pose, ycb_shape
from dmg_perception.views import perfect_hidden_side
from dmg_planner.cloud import ObjectCloud
from dmg_planner.dmg import motion_cone_ok
from dmg_planner.exceptions import PlannerError
from dmg_planner.grasp import Grasp
from dmg_planner.gripper import GripperModel
from dmg_planner.params import DMGParams
from dmg_planner.planner import new_dmg, plan
from dmg_planner.replay import replay

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from demo import CRITERION, PARTIAL, demo_task  # noqa: E402  (the demo's task, defined once)


def frames(bag: Path):
    """(depth Image, nearest JointState, latest CameraInfo) for every depth image of the bag."""
    joints, infos, images = [], [], []
    for r in read_bag(bag):
        (
            joints if r.topic.endswith("joint_states") else infos if "camera_info" in r.topic else images
        ).append(r)
    for im in images:
        info = max((i for i in infos if i.t_ns <= im.t_ns), key=lambda i: i.t_ns, default=None)
        js = min(joints, key=lambda j: abs(j.t_ns - im.t_ns), default=None)
        if info is not None and js is not None:
            yield im.message(), js.message(), info.message()


def oracle_cloud(kind: str, c, truth: np.ndarray, gap: float) -> ObjectCloud:
    """What the planner would get from a perfect completion: Po's visible side with the true hidden
    side (kind 'hidden'), or true surface samples alone (kind 'truth'), f as completion gives it
    (f_visible within `gap` of the visible side, f_reconstructed elsewhere)."""
    rng = np.random.default_rng(0)
    if kind == "hidden":
        P = perfect_hidden_side(c.Pv, len(c.Pr), truth, gap, rng)
        f = np.r_[c.f[: c.n_visible], np.full(len(P) - c.n_visible, c.f[-1] if len(c.Pr) else 0.5)]
    else:
        P = truth[rng.choice(len(truth), min(len(truth), len(c.Po)), replace=False)]
        f = np.where(nn_distances(P, c.Pv) <= gap, c.f[0], c.f[-1] if len(c.Pr) else 0.5)
    return ObjectCloud(P, outward_normals(P), f)


class Perception:
    """What perception_node does with one frame: self-filter, segmentation into the gripper frame,
    (fusion,) completion with its free space; calling it gives (Completion, None) or (None, why)."""

    def __init__(self, completer, object_class: str, no_contacts=False, no_free_space=False, fuse=1):
        self.completer, self.object_class = completer, object_class
        self.no_contacts, self.no_free_space = no_contacts, no_free_space
        self.robot, self.segmenter, self.self_filter = RobotView(skip_links=("table",)), Segmenter(), None
        self.fusion = ViewFusion(fuse) if fuse > 1 else None

    def opening(self, js) -> float:
        """The holding gripper's opening in a joint state (its pads' tips apart)."""
        pads = self.robot.finger_pads(self.robot.configuration(js.name, js.position))
        return float(np.linalg.norm(pads[1].tip - pads[0].tip))

    def __call__(self, image, js, info):
        got, why = self.inputs(image, js, info)
        if got is None:
            return None, why
        Pv, pads, seen = got
        return self.completer.complete(Pv, self.object_class, pads=pads, free=seen), None

    def inputs(self, image, js, info):
        """((Pv, pads, free space) completion gets from one frame, None) or (None, why there is no Pv)."""
        robot = self.robot
        camera = Camera.from_k(info.width, info.height, list(info.k))
        if self.self_filter is None or self.self_filter.camera != camera:
            self.self_filter = SelfFilter(camera)  # its defaults are perception_node's
        raw, encoding = image_to_depth(image)
        q = robot.configuration(js.name, js.position)
        world_T_camera, world_T_gripper, shapes = robot.poses(q)
        r = process_frame(
            raw, encoding, camera, world_T_camera, world_T_gripper, shapes, self.self_filter, self.segmenter
        )
        if r.Pv is None:
            return None, r.message
        Pv = r.Pv
        if self.fusion is not None:
            self.fusion.add(Pv, np.linalg.inv(world_T_gripper) @ world_T_camera, camera)
            Pv = self.fusion.fused()
        seen = None
        if not self.no_free_space:  # the raw view (robot included) in the object (gripper) frame
            seen = SeenFree(
                depth_to_meters(raw, encoding), camera, np.linalg.inv(world_T_gripper) @ world_T_camera
            )
        pads = None if self.no_contacts else robot.finger_pads(q)
        return (Pv, pads, seen), None


@dataclasses.dataclass
class Planned:
    """One frame completed and planned as in the demo (result None: nothing to plan on, see message)."""

    cloud: ObjectCloud | None
    dmg: object
    result: object
    Gi: Grasp
    Gd: Grasp
    message: str = ""


def demo_plan(cloud: ObjectCloud, Gi: Grasp, Gd: Grasp, params: DMGParams | None = None):
    """(dmg, result) as planner_node plans the demo's request on a new cloud: the gripper fitted with the
    node's parameters, the request's (params, default the demo's PARTIAL) for the rest."""
    base = DMGParams()
    dmg = new_dmg(cloud, base)
    p = params or base.replace(**PARTIAL)
    dmg.params = dataclasses.replace(p, contact_tol=base.contact_tol, palm_margin=base.palm_margin)
    return dmg, plan(dmg, Gi, Gd, CRITERION)


def completed_frames(
    bag: Path, first: int | None = None, threads: int = 2, object_class: str = "hammer", only=None
):
    """Planned for every frame of a bag (or the frame indices in `only`) with perception_node's and
    the demo's settings; a frame left out is None."""
    torch.set_num_threads(threads)
    recorded = list(frames(bag))[:first]
    if not recorded:
        raise BagError(f"{bag} has no depth image with a joint state and a camera_info before it")
    completer = ShapeCompleter()
    completer.warm_up()
    see = Perception(completer, object_class)
    Gi, Gd = demo_task(see.opening(recorded[0][1]))
    for k, (image, js, info) in enumerate(recorded):
        if only is not None and k not in only:
            yield None
            continue
        c, why = see(image, js, info)
        if c is None:
            yield Planned(None, None, None, Gi, Gd, f"no Pv: {why}")
            continue
        cloud = ObjectCloud(c.Po, c.normals, c.f)
        try:
            dmg, res = demo_plan(cloud, Gi, Gd)
        except PlannerError as e:
            yield Planned(cloud, None, None, Gi, Gd, f"refused: {e}")
            continue
        yield Planned(cloud, dmg, res, Gi, Gd, res.message)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bag", default=str(ROOT / "bags" / "hammer_right_grasp"))
    p.add_argument("--object-class", default="hammer")
    p.add_argument(
        "--truth",
        default="hammer",
        help="YCB stand-in the bag shows, to replay the plans against its true surface ('' for none)",
    )
    p.add_argument("--grasp-x", type=float, default=-0.05, help="as given to dmg-record-sim")
    p.add_argument("--slide", type=float, default=-0.03, help="the task's slide along x [m] (the demo's)")
    p.add_argument("--turn", type=float, default=20.0, help="the task's turn [deg] (the demo's)")
    p.add_argument("--roll", type=float, default=0.0, help="as given to dmg-record-sim [deg]")
    p.add_argument("--tcp-z", type=float, default=0.0, help="as given to dmg-record-sim [m]")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a completion setting")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a planner parameter over the demo's",
    )
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--weights", help="shape prior weights (default: the shipped ones)")
    p.add_argument("--no-contacts", action="store_true", help="complete without the finger pads")
    p.add_argument("--oracle", choices=("hidden", "truth"), help="replace the completion (a diagnostic)")
    p.add_argument(
        "--no-free-space",
        action="store_true",
        help="keep completed points the view saw through (perception_node's use_free_space:=false)",
    )
    p.add_argument("--first", type=int, help="only the first N frames of the bag")
    p.add_argument("--fuse", type=int, default=1, help="frames fused before completing (1: each alone)")
    a = p.parse_args()
    if a.oracle and not a.truth:
        p.error("--oracle needs --truth")
    torch.set_num_threads(a.threads)
    base = DMGParams()
    try:
        settings = settings_with(a.set)
        overrides = {k: float(v) for k, _, v in (item.partition("=") for item in a.param)}
        params = base.replace(**{**PARTIAL, **overrides})
        recorded = list(frames(Path(a.bag)))[: a.first]
        completer = ShapeCompleter(weights=a.weights, settings=settings)
    except (ValueError, PlannerError, BagError, WeightsError) as e:
        p.error(str(e))
    completer.warm_up()
    see = Perception(completer, a.object_class, a.no_contacts, a.no_free_space, a.fuse)
    if not recorded:
        p.error(f"{a.bag} has no depth image with a joint state and a camera_info before it")
    Gi, Gd = demo_task(see.opening(recorded[0][1]), a.slide, a.turn)  # the recorded opening
    contacts = np.array([Gi.g1, Gi.g2])
    true_cloud, valid, problems = None, 0, Counter()
    if a.truth:  # the true surface in the gripper frame, where Po is
        T = held_pose(a.grasp_x, a.roll, a.tcp_z)
        P, N = ycb_shape(a.truth).sample_surface(20000, rng=0)
        true_cloud = ObjectCloud(P @ T[:3, :3].T + T[:3, 3], N @ T[:3, :3].T)
        at = true_cloud.nearest(contacts)[1]  # the true surface under the fingertips
    outcomes, gaps, noise, graphs, t_complete, t_plan = Counter(), [], [], [], [], []
    offsets = []  # per frame, g1 and g2: the completed cloud under the fingertip, along the true normal
    push_gaps = []  # per push of a plan: its push point's distance to the true surface
    motions, straight = [], 0  # motions per plan; frames with a push point for the straight slide
    slide = (Gd.g1 - Gi.g1)[None]
    for image, js, info in tqdm(recorded, desc="frames", mininterval=2):
        c, why = see(image, js, info)
        if c is None:
            outcomes[f"no Pv: {why}"] += 1
            continue
        t_complete.append(c.seconds)
        cloud = ObjectCloud(c.Po, c.normals, c.f)
        if a.oracle:
            cloud = oracle_cloud(a.oracle, c, true_cloud.points, completer.settings.visible_gap)
        d, near = cloud.nearest(contacts)
        gaps.append(float(d.max()))
        if true_cloud is not None:  # > 0: the cloud lies outside the true surface there, < 0: inside
            gap = cloud.points[near] - true_cloud.points[at]
            offsets.append(np.einsum("ij,ij->i", gap, true_cloud.normals[at]))
        noise.append(cloud.noise)
        pp = cloud.push_point(Gi.g1[None], Gi.g2[None], slide)
        straight += bool(motion_cone_ok(cloud, params, pp, slide)[0])
        t0 = time.perf_counter()
        try:  # as planner_node does: the gripper fitted with the node's parameters, the request's for the rest
            dmg, res = demo_plan(cloud, Gi, Gd, params)
            t_plan.append(time.perf_counter() - t0)  # (the replay on the true shape below is not planning)
            graphs.append((res.success, res.stats["nodes"], res.stats["components"]))
            outcomes["planned" if res.success else f"no plan: {res.message}"] += 1
            if res.success:
                motions.append(len(res.motions))
            if res.success and true_cloud is not None:
                for m in res.motions:
                    if m.push_point is not None:
                        push_gaps.append(float(true_cloud.nearest(np.asarray(m.push_point)[None])[0][0]))
                rr = replay(true_cloud, GripperModel.from_config(), Gi, Gd, res.motions)
                valid += rr.valid
                problems.update(q.split(": ", 1)[1].split(" is ")[0] for q in rr.problems[:1])
        except PlannerError as e:
            outcomes[f"refused: {e}"] += 1
            t_plan.append(time.perf_counter() - t0)
    n = sum(outcomes.values())
    print(f"bag {a.bag}, {n} frames, completion {completer.settings}, planner {params}")
    print(f"\nplanned on {outcomes['planned']} of {n} frames")
    if true_cloud is not None:
        print(f"plans valid when replayed on the true {a.truth}: {valid} of {outcomes['planned']}")
        for why, k in problems.most_common():
            print(f"  {k} x first problem: {why}")
    for why, k in outcomes.most_common():
        if why != "planned":
            print(f"  {k} x {why}")
    if motions:
        print(f"motions per plan: median {np.median(motions):g}, max {max(motions)}")
    if push_gaps:
        g = 1000 * np.asarray(push_gaps)
        print(
            f"push points to the true surface: median {np.median(g):.1f} mm, 90th percentile "
            f"{np.percentile(g, 90):.1f} mm, max {g.max():.1f} mm ({len(g)} pushes)"
        )
    print(
        f"clouds with a push point for the straight slide from the initial grasp: {straight} of {len(gaps)}"
    )
    if gaps:
        print(
            f"initial grasp contacts to the cloud: median {1000 * np.median(gaps):.1f} mm, max {1000 * max(gaps):.1f} mm"
        )
        print(
            f"surface noise of the completed cloud (ObjectCloud.noise): median {1000 * np.median(noise):.2f} mm"
        )
        if offsets:
            o = 1000 * np.asarray(offsets)
            print(
                "completed cloud under the initial fingertips, along the true outward normal (- inside): "
                + ", ".join(f"g{k + 1} median {np.median(o[:, k]):+.1f} mm" for k in range(2))
            )
        print(
            f"completion {np.median(t_complete):.2f} s median, planning {1000 * np.median(t_plan):.1f} ms median "
            f"(p95 {1000 * np.percentile(t_plan, 95):.0f} ms)"
        )
    for label, ok in (("planned", True), ("no plan", False)):
        g = np.array([(n_, c_) for s_, n_, c_ in graphs if s_ == ok], float).reshape(-1, 2)
        if len(g):
            print(
                f"graphs where {label}: nodes median {np.median(g[:, 0]):.0f}, "
                f"components per node median {np.median(g[:, 1] / g[:, 0]):.2f}"
            )


if __name__ == "__main__":
    main()

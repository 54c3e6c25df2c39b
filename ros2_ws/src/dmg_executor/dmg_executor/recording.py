"""A recorded execution: the simulated YuMi pushing the gelatin box through a plan in the closed loop,
as the topics a real session has (`dmg-record-sim --execute`).

The box (tests' tag_scene pose: held across its 30 mm, its top face and AprilTag to the colour
camera) is planned on by the online DMG (a slide of the grasp along the box), executed by the
executor in the closed loop (feedback.run_closed_loop: the tag measures the grasp after each
motion) on PushSim with slip, and recorded in sim time:

- /joint_states at `joint_rate`; /kinect/depth/image_raw + camera_info every `depth_period` s
  (and at the start and the end);
- /kinect/rgb/image_raw + camera_info at the start (the anchor) and after every motion (the
  measurements): cropped to a region of interest around the tag (camera_info.roi says where, and
  its K is the full image's, as ROS's CameraInfo has it), so the bag stays small;
- /dmg_executor/tag_pose (PoseStamped, the tag in the colour camera's frame, each detection);
- /dmg_executor/feedback (std_msgs/String, one JSON object per ExecutePlan feedback: motion index,
  phase, the grasp as known, its errors; "measure" carries the measured grasp);
- /sim/truth/object_pose (the box's mesh frame in the holding tcp; tests only).
"""

from __future__ import annotations

import json

import numpy as np
from sensor_msgs.msg import RegionOfInterest
from std_msgs.msg import String

from dmg_executor.arms import DualArm
from dmg_executor.conversions import pose_to_msg
from dmg_executor.executor import Executor
from dmg_executor.feedback import LoopSettings, TagGrasp, grasp_errors, run_closed_loop
from dmg_executor.sim import (
    HOLD_ARMS,
    RGB_FRAME,
    HeldObjectSim,
    PushSim,
    TagView,
    camera_info,
    rgb_image,
    stamp,
)
from dmg_executor.world import SlipModel
from dmg_perception.shapes import make_box, pose
from dmg_planner.cloud import ObjectCloud
from dmg_planner.exceptions import PlannerError
from dmg_planner.grasp import Grasp
from dmg_planner.planner import new_dmg, plan

BOX = (0.0892, 0.0731, 0.0300)  # the gelatin box stand-in, held across its 30 mm
# the box in the holding tcp: its 89 mm along z, 73 mm along x, 30 mm along y (the grasp line), its
# centre 30 mm beyond the fingertips; its top face looks at the colour camera (tests' tag_scene)
H_T_BOX = pose((0.0, 0.0, 0.030), np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))
GI = Grasp([0, -0.015, 0], [0, 0.015, 0], [1, 0, 0, 0])
TRUTH_POSE = "/sim/truth/object_pose"
T0_NS = 1_700_000_000_000_000_000


def grasp_json(G: Grasp) -> dict:
    return {"g1": G.g1.tolist(), "g2": G.g2.tolist(), "q_wxyz": G.q_wxyz.tolist()}


class _Recorder:
    """PushSim as the executor's Robot, writing the session's messages in sim time as it runs."""

    def __init__(self, sim: PushSim, view: TagView, roi, seed: int, joint_rate: float, depth_period: float):
        self.sim, self.view, self.roi = sim, view, roi
        self.depth = HeldObjectSim(shape=sim.shape, tcp_T_object=sim.obj.H_T_mesh)
        self.rng = np.random.default_rng(seed)
        self.joint_every = max(1, int(round(sim.rate / joint_rate)))
        self.depth_every = max(1, int(round(sim.rate * depth_period)))
        self.ticks = 0
        self.out: list[tuple[str, int, object]] = []

    def t_ns(self) -> int:
        return T0_NS + int(round(self.ticks * 1e9 / self.sim.rate))

    def _record(self) -> None:
        t = self.t_ns()
        if self.ticks % self.joint_every == 0:
            self.depth.q = self.sim.q
            self.out.append(("/joint_states", t, self.depth.joint_state(t)))
            self.out.append((TRUTH_POSE, t, pose_to_msg(self.sim.obj.H_T_mesh, "gripper_r_tcp", stamp(t))))
        if self.ticks % self.depth_every == 0:
            self.depth_frame()

    def depth_frame(self) -> None:
        r, t = self.depth, self.t_ns()
        r.follow(self.sim)
        self.out.append(("/kinect/depth/camera_info", t, r.camera_info(t)))
        self.out.append(("/kinect/depth/image_raw", t, r.depth_image(t, self.rng)))

    def rgb_frame(self) -> np.ndarray:
        """Render the colour image now; record its region of interest; return the whole image."""
        image, t = self.view.image(self.rng), self.t_ns()
        x, y, w, h = self.roi
        info = camera_info(self.view.camera, RGB_FRAME, t)
        info.roi = RegionOfInterest(x_offset=x, y_offset=y, width=w, height=h)
        self.out.append(("/kinect/rgb/camera_info", t, info))
        self.out.append(("/kinect/rgb/image_raw", t, rgb_image(image[y : y + h, x : x + w], RGB_FRAME, t)))
        return image

    # executor.Robot
    def joint_positions(self) -> np.ndarray:
        return self.sim.joint_positions()

    def run(self, trajectory, should_stop=lambda: False) -> bool:
        n = int(np.ceil(trajectory.duration * self.sim.rate))
        for k in range(1, n + 1):
            q, _, _ = trajectory.sample(min(k / self.sim.rate, trajectory.duration))
            self.sim.tick(np.asarray(q, float))
            self.ticks += 1
            self._record()
        return True

    def set_opening(self, side: str, opening: float) -> float:
        return self.sim.set_opening(side, opening)

    def hold(self) -> None:
        self.sim.hold()


def tag_roi(view: TagView, half: int = 96) -> tuple[int, int, int, int]:
    """(x, y, width, height) of a window around the tag's image at the start (the tag moves a few
    millimetres in a session: a few pixels)."""
    c = view.camera
    camera_T_tag = np.linalg.inv(view.world_T_camera()) @ view.sim.world_T_mesh() @ view.tag.mesh_T_tag
    p = camera_T_tag[:3, 3]
    u, v = c.fx * p[0] / p[2] + c.cx, c.fy * p[1] / p[2] + c.cy
    x, y = int(np.clip(u - half, 0, c.width - 2 * half)), int(np.clip(v - half, 0, c.height - 2 * half))
    return x, y, 2 * half, 2 * half


def executed_session(
    slide: float = 0.015,
    seed: int = 0,
    exact: bool = False,
    joint_rate: float = 25.0,
    depth_period: float = 5.0,
) -> tuple[list[tuple[str, int, object]], dict]:
    """The messages of one recorded closed-loop execution and a summary (the loop's result, the truth).

    Args:
        slide: the desired grasp, the initial one slid this far along +x of the holding tcp [m].
        seed: slip, depth and image noise seed.
        exact: no slip (zero-noise sim).
    """
    arms = DualArm.from_config()
    ex = Executor(arms)
    shape = make_box(*BOX)
    P, N = shape.sample_surface(8000, rng=seed)
    cloud = ObjectCloud(P @ H_T_BOX[:3, :3].T + H_T_BOX[:3, 3], N @ H_T_BOX[:3, :3].T)
    Gd = Grasp(GI.g1 + [slide, 0, 0], GI.g2 + [slide, 0, 0], GI.q_wxyz)
    q0 = arms.configuration(right=HOLD_ARMS["right"], left=HOLD_ARMS["left"])
    sim = PushSim(arms, shape, q0, H_T_BOX, slip=SlipModel.exact(seed) if exact else SlipModel(seed=seed))
    view = TagView(sim)
    rec = _Recorder(sim, view, tag_roi(view), seed, joint_rate, depth_period)
    dmg = new_dmg(cloud)
    first = plan(dmg, GI, Gd, "shortest")
    if not first.success:
        raise PlannerError(f"no plan for the recorded session: {first.message}")
    eye = TagGrasp(ex, view.camera, lambda q: view.world_T_camera(), view.tag.id, view.tag.size)

    def detected(G: Grasp | None) -> None:
        t = rec.t_ns()
        rec.out.append(("/dmg_executor/tag_pose", t, pose_to_msg(eye.last.camera_T_tag, RGB_FRAME, stamp(t))))

    def feedback(index: int, phase: str, G: Grasp, total: int) -> None:
        e_p, e_o = grasp_errors(G, Gd)
        data = {
            "motion_index": index,
            "motions_total": total,
            "phase": phase,
            **grasp_json(G),
            "err_p": e_p,
            "err_o_percent": e_o,
        }
        rec.out.append(("/dmg_executor/feedback", rec.t_ns(), String(data=json.dumps(data))))

    rec._record()
    eye.anchor(rec.rgb_frame(), sim.q)
    detected(None)
    known = {"G": GI}

    def sense() -> Grasp:
        G = eye.measure(rec.rgb_frame(), sim.q)
        detected(G)
        return G

    def replan(G, D):
        r = plan(dmg, G, D, "shortest")
        if not r.success:
            raise PlannerError(r.message)
        return r.motions

    def on_phase(index, total, ph):
        feedback(index, ph.phase.value, known["G"], total)

    def on_motion(r):
        known["G"] = r.measured or r.planned
        feedback(r.index, "measure", known["G"], r.index + 1)

    loop = run_closed_loop(
        ex, rec, first.motions, GI, Gd, cloud, sense, replan, LoopSettings(), on_phase, on_motion
    )
    rec.depth_frame()
    truth = sim.grasp()
    summary = {
        "message": loop.message, "motions": loop.motions_done, "replans": loop.replans,
        "corrections": loop.corrections, "held": bool(sim.held),
        "err_p_cm": 100 * grasp_errors(truth, Gd)[0], "err_o_pct": grasp_errors(truth, Gd)[1],
        "desired_grasp": grasp_json(Gd), "tag": {"id": view.tag.id, "size": view.tag.size},
        "roi": list(rec.roi),
    }  # fmt: skip
    return sorted(rec.out, key=lambda m: m[1]), summary

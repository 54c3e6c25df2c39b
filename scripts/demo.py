"""The main job of `make demo`: the mission end to end, every node a process on a private loopback domain.

1. start sim_node (the simulated YuMi holding the YCB hammer stand-in by its handle, an AprilTag on
   the end of its head; Kinect depth and colour, slip seeded with --seed), perception_node
   (filters the robot out of the depth, segments the hammer, completes it with the shape prior),
   planner_node and executor_node (closed loop on the tag);
2. wait for perception's completed cloud Po and ask the planner for the demo's task on it: slide the
   grasp 3 cm along the handle and turn it by 20 degrees (the partial-shape parameters of Sec. V-B,
   most certain path); a cloud on which no plan is found is followed by the next one;
3. execute the plan with ExecutePlan: each phase and each measured grasp is printed as it comes;
4. measure the end against the sim's truth (/sim/truth/object_pose, read by the demo only);
5. write out/demo/: result.json, before.png / after.png (the colour camera), paths.png (planned
   and executed fingertip paths on the completed hammer), errors.png (the error after each motion),
   graph.png (the grown graph), session/ (an MCAP bag of the session: depth, colour, camera_info,
   joint_states, the tag's poses, the action's feedback; Foxglove and dmg-play-bag open it) and
   the nodes' logs (--out puts all of it elsewhere).

Ctrl-C or SIGTERM stops the nodes and still writes result.json (success false); should the demo
itself be killed, each node gets SIGINT from the kernel (PR_SET_PDEATHSIG), so none outlives it.

    .venv/bin/python scripts/demo.py [--seed S] [--no-bag] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "demo"
BIN = Path(sys.executable).parent
BAG = ROOT / "bags" / "hammer_right_grasp"
# Perception: complete every frame, with the node's completion defaults (bench/bench_bag_plans.py
# measures how often the demo's task plans on them: docs/BENCHMARKS.md).
PERCEPTION = ["-p", "object_class:=hammer", "-p", "completion_period:=0.0001"]
# The planner parameters of the paper's partial-shape experiments (Sec. V-B).
PARTIAL = {"le": 0.010, "be": 8.0, "zeta": 0.003, "xi_uncertain": 0.5, "max_it": 300.0}
CRITERION = "certainty"  # the demo's planning criterion (PlanInHand CRITERION_CERTAINTY)
TAG_SIZE = 0.020  # [m] the tag on the end of the hammer's head (30 x 34 mm; the camera sees it 22 deg off its normal)
SUCCESS_P_CM, SUCCESS_O_PCT = 0.3, 3.0  # the desired grasp reached within these (the sim's truth)
CLOUD_TRIES = 8

os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402  (after the domain is chosen)
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from dmg_executor.launcher import die_with_parent  # noqa: E402
from dmg_executor.tag import DEFAULT_REFINE, REFINEMENTS  # noqa: E402
from dmg_msgs.action import ExecutePlan  # noqa: E402
from dmg_msgs.srv import ManageGraphs, PlanInHand  # noqa: E402
from dmg_planner.grasp import Grasp  # noqa: E402
from dmg_planner.planner_node import grasp_to_msg  # noqa: E402
from dmg_planner.tasks import rotate_about_line  # noqa: E402


def demo_task(width: float = 0.029, slide: float = -0.03, turn_deg: float = 20.0) -> tuple[Grasp, Grasp]:
    """The demo's Gi and Gd: slide the grasp 3 cm along the handle and turn it by 20 degrees.

    The object frame is the gripper frame at the initial grasp: fingers on its y axis, Q the identity.
    width: the opening at Gi (the demo's hammer handle: 29 mm; another held object: its width there);
    slide [m, along x] and turn_deg: the same kind of task elsewhere (bench_bag_plans.py's --slide, --turn).
    """
    Gi = Grasp([0.0, -width / 2, 0.0], [0.0, width / 2, 0.0], [1.0, 0.0, 0.0, 0.0])
    slid = Grasp(Gi.g1 + [slide, 0, 0], Gi.g2 + [slide, 0, 0], Gi.q_wxyz)
    return Gi, rotate_about_line(slid, np.radians(turn_deg))


def start(name: str, *args: str) -> subprocess.Popen:
    """Start a node or tool from its console script, logging to out/demo/<name>.log; it gets SIGINT
    should the demo die without stopping it."""
    log = open(OUT / f"{name}.log", "wb")  # noqa: SIM115 (the child process owns it)
    print(f"[demo] starting {name} (log: {log.name})")
    return subprocess.Popen(
        [str(BIN / name), *args], stdout=log, stderr=subprocess.STDOUT, preexec_fn=die_with_parent()
    )


def interrupted(signum, _frame) -> None:
    """SIGTERM as Ctrl-C: main's finally stops the nodes and writes the result."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


class Demo(Node):
    """The demo's own node: the service and action clients, the truth, the pictures' images, the bag."""

    def __init__(self, record: bool):
        super().__init__("dmg_demo")
        self.lock = threading.Lock()
        self.clouds: list[PointCloud2] = []
        self.truth: np.ndarray | None = None
        self.image: Image | None = None
        self.opening = None
        self.create_subscription(PointCloud2, "/perception/completed_cloud", self._on_cloud, 2)
        self.create_subscription(PoseStamped, "/sim/truth/object_pose", self._on_truth, 10)
        self.create_subscription(Image, "/kinect/rgb/image_raw", self._on_image, 1)
        self.create_subscription(JointState, "/joint_states", self._on_joints, 10)
        self.plan_client = self.create_client(PlanInHand, "/dmg_planner/plan")
        self.graphs_client = self.create_client(ManageGraphs, "/dmg_planner/manage_graphs")
        self.perception_params = self.create_client(SetParameters, "/perception/set_parameters")
        self.action = ActionClient(self, ExecutePlan, "/dmg_executor/execute")
        # the action's feedback, one JSON object per message, for the bag (rosbags cannot write the
        # action's own feedback type, an action type nested in another)
        self.pub_feedback = self.create_publisher(String, "/dmg_demo/feedback", 10)
        self.recorder = None
        if record:
            from dmg_executor.bag import Recorder

            topics = {
                "/kinect/depth/image_raw": Image, "/kinect/depth/camera_info": CameraInfo,
                "/kinect/rgb/image_raw": Image, "/kinect/rgb/camera_info": CameraInfo,
                "/joint_states": JointState, "/dmg_executor/tag_pose": PoseStamped,
                "/sim/truth/object_pose": PoseStamped, "/perception/completed_cloud": PointCloud2,
                "/dmg_demo/feedback": String,
            }  # fmt: skip
            # the colour images are 6 MB each: one every 5 s keeps the bag to tens of MB
            self.recorder = Recorder(self, topics, {"/kinect/rgb/image_raw": 5.0, "/joint_states": 0.1})

    def _on_cloud(self, msg):
        with self.lock:
            self.clouds.append(msg)

    def _on_truth(self, msg):
        from dmg_executor.conversions import pose_from_msg

        with self.lock:
            self.truth = pose_from_msg(msg)

    def _on_image(self, msg):
        with self.lock:
            self.image = msg

    def _on_joints(self, msg):
        if "gripper_r_joint" in msg.name:
            with self.lock:
                self.opening = 2 * msg.position[list(msg.name).index("gripper_r_joint")]

    def get(self, name: str):
        with self.lock:
            return getattr(self, name)


def wait(what: str, ready, timeout: float, procs: list) -> None:
    """Wait until ready() with a progress line, failing if a node died or time ran out."""
    t0 = time.monotonic()
    while not ready():
        dead = [p.args[0] for p in procs if p.poll() is not None]
        if dead:
            raise SystemExit(f"[demo] {', '.join(Path(d).name for d in dead)} stopped; see {OUT}/*.log")
        if time.monotonic() - t0 > timeout:
            raise SystemExit(f"[demo] no {what} within {timeout:.0f} s; see {OUT}/*.log")
        print(f"\r[demo] waiting for {what} ... {time.monotonic() - t0:4.0f} s", end="", flush=True)
        time.sleep(0.5)
    print(f"\r[demo] {what}: after {time.monotonic() - t0:.1f} s" + " " * 20)


def call(client, request, timeout: float = 120.0):
    """A service call from the main thread (the node spins in its own thread)."""
    if not client.wait_for_service(timeout_sec=60):
        raise SystemExit(f"[demo] service {client.srv_name} did not come up within 60 s")
    done = threading.Event()
    future = client.call_async(request)
    future.add_done_callback(lambda f: done.set())
    if not done.wait(timeout):
        raise SystemExit(f"[demo] {client.srv_name} did not answer within {timeout} s")
    return future.result()


def stop_completing(demo: Demo) -> None:
    """Set perception_node's completion_period to 0 (no completions): the executor sends no views,
    and a completion takes a core for a second or more of the two this machine has."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.0)
    request = SetParameters.Request(parameters=[Parameter(name="completion_period", value=value)])
    (answer,) = call(demo.perception_params, request, timeout=10.0).results
    if not answer.successful:
        print(f"[demo] perception kept completing: {answer.reason}")


def describe(response) -> None:
    s = response.stats
    print(
        f"[demo]   success={response.success} (planner {s.planning_time * 1000:.0f} ms, {s.nodes} nodes, "
        f"{s.edges} edges, reused={s.reused}): {response.message}"
    )
    for i, m in enumerate(response.motions):
        if m.type == m.ROTATION:
            print(f"[demo]   {i}: rotate {np.degrees(m.angle):+.0f} deg about the grasp line")
        else:
            f1, d = m.finger1, m.push_direction
            print(
                f"[demo]   {i}: slide finger 1 to ({f1.x:+.3f}, {f1.y:+.3f}, {f1.z:+.3f}) m, "
                f"push along ({d.x:+.2f}, {d.y:+.2f}, {d.z:+.2f})"
            )


def save_image(msg: Image | None, path: Path) -> None:
    if msg is None:
        return
    import cv2

    image = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
    cv2.imwrite(str(path), image[..., ::-1])


def truth_grasp(demo: Demo, H_T_mesh0: np.ndarray) -> Grasp:
    from dmg_executor.world import grasp_in_object_frame

    return grasp_in_object_frame(H_T_mesh0, demo.get("truth"), demo.get("opening"))


def execute(demo: Demo, goal, log: list) -> ExecutePlan.Result:
    """Send the goal, print its feedback as it comes, return the result."""
    from dmg_executor.conversions import grasp_from_msg

    if not demo.action.wait_for_server(timeout_sec=60):
        raise SystemExit("[demo] executor_node's action did not come up within 60 s")

    def on_feedback(msg):
        fb = msg.feedback
        G = grasp_from_msg(fb.measured_grasp)
        log.append((fb.motion_index, fb.phase, G, fb.err_p, fb.err_o_percent))
        demo.pub_feedback.publish(String(data=json.dumps({
            "motion_index": fb.motion_index, "motions_total": fb.motions_total, "phase": fb.phase,
            "g1": G.g1.tolist(), "g2": G.g2.tolist(), "q_wxyz": G.q_wxyz.tolist(),
            "err_p": fb.err_p, "err_o_percent": fb.err_o_percent,
        })))  # fmt: skip
        tag = "measured by the tag" if fb.phase == "measure" else "known"
        print(
            f"[demo]   motion {fb.motion_index + 1}/{fb.motions_total} {fb.phase:8s} grasp {tag}: "
            f"g1 ({', '.join(f'{1000 * v:+.1f}' for v in G.g1)}) mm, err_p {100 * fb.err_p:.2f} cm, "
            f"err_o {fb.err_o_percent:.2f} %"
        )

    done = threading.Event()
    sent = demo.action.send_goal_async(goal, feedback_callback=on_feedback)
    sent.add_done_callback(lambda f: done.set())
    if not done.wait(60) or not sent.result().accepted:
        raise SystemExit("[demo] executor_node did not accept the goal")
    finished = threading.Event()
    result = sent.result().get_result_async()
    result.add_done_callback(lambda f: finished.set())
    if not finished.wait(900):
        raise SystemExit("[demo] the execution did not finish within 15 min")
    return result.result().result


def pictures(Po: PointCloud2, motions, Gi: Grasp, Gd: Grasp, log: list, final: Grasp) -> None:
    """paths.png (planned and executed fingertip paths on the completed hammer) and errors.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dmg_planner.pointcloud2 import msg_to_cloud

    cloud = msg_to_cloud(Po)
    P = cloud.points[:: max(1, len(cloud.points) // 4000)]
    planned = [Gi.g1] + [
        np.array([m.finger1.x, m.finger1.y, m.finger1.z]) for m in motions if m.type != m.ROTATION
    ]
    measured = [Gi.g1] + [G.g1 for _, phase, G, _, _ in log if phase == "measure"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, (i, j, name) in zip(axes, ((0, 2, "x-z (side)"), (0, 1, "x-y (top)")), strict=True):
        ax.scatter(P[:, i], P[:, j], s=1, c="0.75", label="completed hammer (Po)")
        for path, style, label in ((planned, "o-", "planned g1"), (measured, "s--", "executed g1 (tag)")):
            A = np.array(path)
            ax.plot(A[:, i], A[:, j], style, label=label)
        ax.plot(*Gd.g1[[i, j]], "r*", ms=14, label="desired g1")
        ax.plot(*final.g1[[i, j]], "kx", ms=10, label="reached g1 (truth)")
        ax.set_aspect("equal")
        ax.set_xlim(min(Gd.g1[i], Gi.g1[i]) - 0.03, max(Gd.g1[i], Gi.g1[i]) + 0.03)
        ax.set_title(f"fingertip paths, {name} [m, object frame]")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "paths.png", dpi=110)
    plt.close(fig)
    steps = [(i, p, o) for i, phase, _, p, o in log if phase == "measure"]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    if steps:
        k = np.arange(1, len(steps) + 1)
        ax.plot(k, [100 * p for _, p, _ in steps], "o-", label="err_p [cm]")
        ax.plot(k, [o for _, _, o in steps], "s-", label="err_o [%]")
    ax.axhline(SUCCESS_P_CM, color="C0", ls=":")
    ax.axhline(SUCCESS_O_PCT, color="C1", ls=":")
    ax.set_xlabel("motion executed")
    ax.set_title("error against the desired grasp after each motion (tag)")
    if steps:
        ax.legend()
    fig.tight_layout()
    fig.savefig(OUT / "errors.png", dpi=110)
    plt.close(fig)


def main() -> int:
    global OUT
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0, help="the sim's slip and image-noise seed")
    ap.add_argument("--no-bag", action="store_true", help="do not record the session")
    ap.add_argument(
        "--update-from-views", action="store_true",
        help="send perception's newest completed cloud (moved into the object frame with the measured grasp) "
        "with every replan: the planner updates its graph from the new view (executor_node's update_from_views)",
    )  # fmt: skip
    ap.add_argument(
        "--tag-refine", default=DEFAULT_REFINE, choices=list(REFINEMENTS),
        help="executor_node's tag_refine: edge fits, or (photometric) the tag's bitmap fitted to the image",
    )  # fmt: skip
    ap.add_argument("--out", type=Path, default=OUT, help="where the result, pictures, logs and bag go")
    args = ap.parse_args()
    OUT = args.out.resolve()
    try:  # before any node starts
        OUT.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        ap.error(f"--out {OUT}: {e.strerror or e}")
    signal.signal(signal.SIGTERM, interrupted)
    t_start = time.perf_counter()
    graph_dir = OUT / "graphs"
    shutil.rmtree(graph_dir, ignore_errors=True)
    shutil.rmtree(OUT / "session", ignore_errors=True)
    procs = [
        start("sim_node", "--ros-args", "-p", "object:=hammer", "-p", f"tag_size:={TAG_SIZE}",
              "-p", f"seed:={args.seed}", "-p", "depth_rate:=1.0", "-p", "rgb_rate:=1.0"),
        start("perception_node", "--ros-args", *PERCEPTION),
        start("planner_node", "--ros-args", "-p", f"graph_dir:={graph_dir}"),
        start("executor_node", "--ros-args", "-p", "use_sim_time:=true", "-p", f"tag_size:={TAG_SIZE}",
              "-p", f"update_from_views:={'true' if args.update_from_views else 'false'}",
              "-p", f"tag_refine:={args.tag_refine}"),
    ]  # fmt: skip
    rclpy.init()
    demo = Demo(record=not args.no_bag)
    spinner = MultiThreadedExecutor(num_threads=4)
    spinner.add_node(demo)
    threading.Thread(target=spinner.spin, daemon=True).start()
    result_json: dict = {"success": False, "seed": args.seed}
    try:
        wait(
            "the sim's truth and a colour image",
            lambda: demo.get("truth") is not None and demo.get("image") is not None,
            120,
            procs,
        )
        H_T_mesh0 = demo.get("truth").copy()
        save_image(demo.get("image"), OUT / "before.png")
        Gi, Gd = demo_task()
        first, res, log = None, None, []
        for k in range(CLOUD_TRIES):  # a cloud without a plan the arms can carry out: the next one
            wait(f"completed cloud {k + 1}", lambda k=k: len(demo.get("clouds")) > k, 240, procs)
            Po = demo.get("clouds")[k]
            request = PlanInHand.Request(
                object_id="hammer", cloud=Po, criterion=PlanInHand.Request.CRITERION_CERTAINTY
            )
            request.initial_grasp, request.desired_grasp = grasp_to_msg(Gi), grasp_to_msg(Gd)
            request.parameter_names, request.parameter_values = list(PARTIAL), list(PARTIAL.values())
            print(
                f"[demo] PlanInHand on Po ({Po.width * Po.height} points): slide 3 cm along the handle, turn 20 deg"
            )
            first = call(demo.plan_client, request)
            describe(first)
            if not first.success:
                continue
            goal = ExecutePlan.Goal(object_id="hammer", motions=first.motions, cloud=Po)
            goal.initial_grasp, goal.desired_grasp = grasp_to_msg(Gi), grasp_to_msg(Gd)
            goal.criterion = request.criterion  # replans and corrections: as this plan was made
            goal.parameter_names, goal.parameter_values = request.parameter_names, request.parameter_values
            if not args.update_from_views:  # the plan is made: no more clouds needed (two cores)
                stop_completing(demo)
            print(f"[demo] ExecutePlan: {len(first.motions)} motions, closed loop on the AprilTag")
            log = []
            res = execute(demo, goal, log)
            if res.motions_done > 0 or "phase" not in res.message:
                break
            print(f"[demo]   refused before anything moved: {res.message[:200]}")
        result_json["clouds_tried"] = k + 1
        if res is None or (res.motions_done == 0 and "phase" in res.message):
            print("[demo] no plan the arms can carry out on any completed cloud")
            return 1
        listed = call(demo.graphs_client, ManageGraphs.Request())
        print(f"[demo] stored graphs: {list(listed.object_ids)}")
        from dmg_executor.conversions import motions_from_msgs
        from dmg_planner.draw import draw_graph
        from dmg_planner.graph_file import read_graph

        draw_graph(
            read_graph(graph_dir / "hammer.dmg.npz"),
            OUT / "graph.png",
            title="online DMG on the completed hammer (the plan's push points and the two grasps)",
            motions=motions_from_msgs(first.motions),
            grasps=(Gi, Gd),
        )
        time.sleep(0.5)  # the last truth message
        final = truth_grasp(demo, H_T_mesh0)
        from dmg_executor.feedback import grasp_errors

        p, o = grasp_errors(final, Gd)
        ok = 100 * p <= SUCCESS_P_CM and o <= SUCCESS_O_PCT
        print(f"[demo] executor: {res.message}")
        tagged = res.measured  # else the executor's grasp is the planned one
        by_tag = (
            f"by the tag: err_p {100 * res.err_p:.2f} cm, err_o {res.err_o_percent:.2f} %"
            if tagged
            else "no tag measurement"
        )
        print(
            f"[demo] end, {by_tag}; "
            f"by the sim's truth: err_p {100 * p:.2f} cm, err_o {o:.2f} % -> {'SUCCESS' if ok else 'not within'} "
            f"{SUCCESS_P_CM} cm / {SUCCESS_O_PCT} %"
        )
        save_image(demo.get("image"), OUT / "after.png")
        pictures(Po, first.motions, Gi, Gd, log, final)
        measures = [e for e in log if e[1] == "measure"]
        result_json.update(
            success=bool(ok and res.motions_done > 0), err_p_cm=100 * p, err_o_pct=o,
            err_p_cm_tag=100 * res.err_p if tagged else None, err_o_pct_tag=res.err_o_percent if tagged else None,
            motions=int(res.motions_done),
            planned_motions=len(first.motions), executor_message=res.message, measured_after_motions=len(measures),
            replans=int(res.replans), corrections=int(res.corrections),
        )  # fmt: skip
        print(f"[demo] pictures: {OUT}/before.png, after.png, paths.png, errors.png, graph.png")
        return 0 if result_json["success"] else 1
    except KeyboardInterrupt as e:
        print(f"\n[demo] interrupted ({e or 'SIGINT'}): stopping the nodes")
        result_json["interrupted"] = True
        return 130
    finally:
        result_json["wall_s"] = time.perf_counter() - t_start
        for p in procs:  # the nodes first: nothing below may leave them running
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        print("[demo] nodes stopped")
        spinner.shutdown()
        try:
            if demo.recorder is not None and demo.recorder.records:
                from dmg_executor.bag import write_records

                write_records(OUT / "session", demo.recorder.records)
                print(
                    f"[demo] session recorded: {OUT / 'session'} ({len(demo.recorder.records)} messages; "
                    "dmg-play-bag or Foxglove opens it)"
                )
        except Exception as e:  # noqa: BLE001 (the result below is written whatever happened)
            print(f"[demo] the session could not be recorded: {e}")
        (OUT / "result.json").write_text(json.dumps(result_json, indent=2))
        print(
            f"[demo] {OUT / 'result.json'}: success={result_json['success']}, wall {result_json['wall_s']:.0f} s"
        )
        demo.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())

"""perception_node: Kinect depth + camera_info + joint_states -> filtered depth, mask, Pv, Po; ~/complete_shape.

A thin rclpy adapter over dmg_perception.pipeline and dmg_perception.completion. Each depth image
is matched to the joint state nearest its stamp (within max_stamp_skew); the robot is filtered
out, the held object segmented into the gripper frame (Pv), and at most every completion_period
seconds completed with the shape prior (Po). Completion runs in a worker thread on the newest Pv,
so depth frames keep flowing while it works; the ~/complete_shape service has its own callback
group. Bad input is logged and skipped, never fatal: a joint state that lacks a joint of the robot
model (a finger mimic joint takes its driver's value), a camera_info whose intrinsics are not finite
and positive, an image or camera of more than max_pixels pixels or of another size than the
camera's. Stamps going backwards (a bag played again) restart the completion timer and drop the
joint states and the queued view of the old timeline.

With use_contacts, the holding gripper's finger pads at the frame's joint state go with Pv into
completion (contacts.py: the grasp's contacts observe the hidden side), and with use_free_space
the frame's raw depth view (free_space.SeenFree: no completed point where the camera saw through).
With fuse_frames > 1 the
node fuses that many views of the object standing still in the gripper (fusion.ViewFusion; a robot
motion or a moved object restarts it) and decides when it has seen enough: once the window is
full it completes the fused cloud every completion_period, and publishes Po only when two
completions in a row differ by less than stable_tol (symmetric Chamfer; 0: the first one), once
per still period, with a log line saying so. fuse_frames 1: every period's newest view, as before.
"""

from __future__ import annotations

import bisect
import collections
import threading

import numpy as np
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2

import yumi_description as yd
from dmg_msgs.srv import CompleteShape
from dmg_perception.camera import Camera, depth_to_meters
from dmg_perception.cloud_msg import cloud_to_msg, fill_image, image_to_depth, msg_to_xyz, xyz_columns
from dmg_perception.completion import CompletionSettings, ShapeCompleter
from dmg_perception.exceptions import CameraError, CompletionCancelledError, PerceptionError
from dmg_perception.free_space import SeenFree
from dmg_perception.fusion import ViewFusion
from dmg_perception.geometry import chamfer
from dmg_perception.pipeline import RobotView, process_frame
from dmg_perception.segmentation import Segmenter
from dmg_perception.self_filter import SelfFilter

MAX_ITERATIONS = 1000  # a request asking for more would hold the completer for minutes
MAX_PIXELS = 1920 * 1080  # default cap on image size: the Kinect v2's colour size, 9.5x its 512 x 424 depth
NEEDED_JOINTS = tuple(yd.JOINT_STATE_NAMES)  # every joint moves a link the self-filter renders
MIMIC_JOINTS = {mimic: driver for side in yd.SIDES for driver, mimic in [yd.GRIPPER_JOINTS[side]]}


def stamp_seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def check_size(what: str, width: int, height: int, max_pixels: int) -> None:
    """CameraError if an image or camera of width x height pixels is empty or above max_pixels."""
    if width <= 0 or height <= 0:
        raise CameraError(f"{what} is {width}x{height} pixels: empty")
    if width * height > max_pixels:
        raise CameraError(
            f"{what} is {width}x{height} = {width * height:,} pixels, above max_pixels={max_pixels:,} "
            "(the self-filter takes seconds and gigabytes on such frames; raise max_pixels to accept it)"
        )


def camera_from_info(msg: CameraInfo, max_pixels: int) -> Camera:
    """The camera of a CameraInfo; CameraError if its size or its intrinsics K cannot be a camera's."""
    check_size("camera_info", msg.width, msg.height, max_pixels)
    K = np.asarray(msg.k, dtype=float)
    fx, fy, cx, cy = K[0], K[4], K[2], K[5]
    if not (np.all(np.isfinite(K)) and fx > 0 and fy > 0):
        raise CameraError(
            f"camera_info intrinsics fx={fx:g} fy={fy:g} cx={cx:g} cy={cy:g} px: K must be finite "
            "with fx and fy positive"
        )
    return Camera.from_k(msg.width, msg.height, K)


def joint_names_and_positions(msg: JointState) -> tuple[list[str], list[float]]:
    """The joint state's names and positions with every NEEDED_JOINTS joint; PerceptionError if one is missing.

    A missing finger mimic joint takes the value of the joint that drives it; any other missing joint
    refuses the frame (it used to be 0 and put the robot, Pv and Po in the wrong place).
    """
    names, positions = list(msg.name), list(msg.position)
    if len(names) != len(positions):
        raise PerceptionError(f"joint state has {len(names)} names but {len(positions)} positions")
    for mimic, driver in MIMIC_JOINTS.items():
        if mimic not in names and driver in names:
            names.append(mimic)
            positions.append(positions[names.index(driver)])
    missing = [n for n in NEEDED_JOINTS if n not in names]
    if missing:
        raise PerceptionError(
            f"joint state lacks {len(missing)} of the {len(NEEDED_JOINTS)} joints of the robot model "
            f"({', '.join(missing)}); the frame is refused rather than filtered with them at 0"
        )
    return names, positions


class PerceptionNode(Node):
    """Self-filter, segmentation and shape completion of the object held by one gripper."""

    def __init__(self):
        super().__init__("perception")
        d = CompletionSettings()
        p = {
            "depth_topic": "/kinect/depth/image_raw",
            "camera_info_topic": "/kinect/depth/camera_info",
            "joint_states_topic": "/joint_states",
            "camera_frame": "kinect_depth_optical_frame",
            "gripper_frame": "gripper_r_tcp",
            "object_frame": "",  # frame_id of Pv and Po; empty: the gripper frame they are expressed in
            "object_class": "hammer",
            "beta": d.beta,
            "iterations": d.iterations,
            "pose_search": d.pose_search,
            "pose_top": d.pose_top,
            "lr_z": d.lr_z,
            "refine_pose": d.refine_pose,
            "mls_k": d.mls_k,
            "mls_upsample": d.mls_upsample,
            "mirror_tol": d.mirror_tol,
            "close_depth": d.close_depth,
            "seal_reach": d.seal_reach,
            "extend_reach": d.extend_reach,
            "weights": "",
            "margin": SelfFilter.margin,
            "gripper_margin": SelfFilter.gripper_margin,
            "padding": SelfFilter.padding,
            "max_stamp_skew": 0.05,
            "completion_period": 2.0,
            "max_pixels": MAX_PIXELS,  # larger depth images and camera_info are refused
            "use_contacts": True,  # the finger pads at the grasp as observations of the hidden side
            "use_free_space": True,  # no completed point where the depth view saw through
            "fuse_frames": 1,  # views fused before completing (1: each view alone)
            "stable_tol": 0.0015,  # [m] fused: Po is published once two completions differ less
            "skip_links": ["table"],
        }
        for k, v in p.items():
            self.declare_parameter(k, v)
        g = lambda k: self.get_parameter(k).value  # noqa: E731
        self.robot = RobotView(g("camera_frame"), g("gripper_frame"), tuple(g("skip_links")))
        self.completer = ShapeCompleter(weights=g("weights") or None)
        warm = self.completer.warm_up()  # before the service exists: ready means fast
        self.segmenter = Segmenter()
        self.camera: Camera | None = None
        self.self_filter: SelfFilter | None = None
        self.joint_stamps: collections.deque = collections.deque(maxlen=200)
        self.last_joint_stamp: float | None = None
        self.joint_msgs: collections.deque = collections.deque(maxlen=200)
        self.last_completion = -np.inf
        self.last_depth_stamp = -np.inf
        # the newest depth frame that came before the camera_info or the joint state of its time (topics
        # arrive in no set order: a bag's first frame can come first); taken up when they arrive
        self.waiting: Image | None = None
        self.completion_lock = threading.Lock()  # one completion at a time (worker or service)
        self.job_ready = threading.Condition()
        self.job = None  # the newest (Pv, stamp, frame, pads, generation) waiting for the worker
        self.fusion = ViewFusion(max(1, g("fuse_frames")))
        self.generation = 0  # counts the fusion's restarts: a completion of an older one is dropped
        self.settled = False  # this still period's Po is out
        self.previous = None  # the last completion of this still period (fused)
        self.stopping = False
        self.stop = threading.Event()  # set on destroy: a completion in progress ends at its next step
        self.pub_depth = self.create_publisher(Image, "~/filtered_depth", 5)
        self.pub_mask = self.create_publisher(Image, "~/mask", 5)
        self.pub_pv = self.create_publisher(PointCloud2, "~/visible_cloud", 5)
        self.pub_po = self.create_publisher(PointCloud2, "~/completed_cloud", 5)
        self.create_subscription(CameraInfo, g("camera_info_topic"), self.on_camera_info, 5)
        self.create_subscription(
            JointState, g("joint_states_topic"), self.on_joint_state, 200
        )  # (a sim catching up sends bursts)
        self.create_subscription(Image, g("depth_topic"), self.on_depth, qos_profile_sensor_data)
        self.create_service(
            CompleteShape,
            "~/complete_shape",
            self.on_complete_shape,
            callback_group=MutuallyExclusiveCallbackGroup(),
        )
        self.worker = threading.Thread(target=self.completion_worker, name="completion", daemon=True)
        self.worker.start()
        self.get_logger().info(
            f"perception ready: classes {', '.join(self.completer.classes)} (warm-up {warm:.1f} s)"
        )

    def param(self, name: str):
        return self.get_parameter(name).value

    def cloud_frame(self) -> str:
        """frame_id of Pv and Po: object_frame, or else the gripper frame they are expressed in."""
        return self.param("object_frame") or self.param("gripper_frame")

    def on_camera_info(self, msg: CameraInfo) -> None:
        try:
            camera = camera_from_info(msg, self.param("max_pixels"))
        except (PerceptionError, ValueError) as e:
            self.get_logger().warn(f"camera_info ignored: {e}", throttle_duration_sec=2.0)
            return
        if camera != self.camera:
            self.camera = camera
            self.self_filter = SelfFilter(
                camera, self.param("margin"), self.param("gripper_margin"), self.param("padding")
            )
        self.take_up_waiting()

    def on_joint_state(self, msg: JointState) -> None:
        t = stamp_seconds(msg.header.stamp)
        # against the last joint state received, not the buffer: a depth frame of the new timeline
        # may have emptied the buffer first (restart_timeline)
        if self.last_joint_stamp is not None and t < self.last_joint_stamp:
            self.get_logger().warn(
                f"joint_states stamps went back {self.last_joint_stamp - t:.3f} s (a bag played again?): "
                f"the {len(self.joint_stamps)} buffered joint states are dropped"
            )
            self.joint_stamps.clear()
            self.joint_msgs.clear()
        self.last_joint_stamp = t
        self.joint_stamps.append(t)
        self.joint_msgs.append(msg)
        self.take_up_waiting()

    def joint_state_at(self, t: float) -> JointState | None:
        """The buffered joint state nearest to time t, if within max_stamp_skew."""
        stamps = list(self.joint_stamps)
        if not stamps:
            return None
        i = bisect.bisect_left(stamps, t)
        best = min((j for j in (i - 1, i) if 0 <= j < len(stamps)), key=lambda j: abs(stamps[j] - t))
        return self.joint_msgs[best] if abs(stamps[best] - t) <= self.param("max_stamp_skew") else None

    def on_depth(self, msg: Image) -> None:
        t = stamp_seconds(msg.header.stamp)
        behind = self.last_joint_stamp is None or self.last_joint_stamp < t + self.param("max_stamp_skew")
        if self.camera is None or (self.joint_state_at(t) is None and behind):
            self.get_logger().info(
                "a depth frame waits for its camera_info and joint state", throttle_duration_sec=2.0
            )
            self.waiting = msg
            return
        self.waiting = None
        try:
            self.process(msg)
        except (PerceptionError, ValueError, KeyError) as e:
            self.get_logger().warn(f"depth frame skipped: {e}", throttle_duration_sec=2.0)
        except Exception as e:  # never die of a frame
            self.get_logger().error(f"depth frame failed: {e!r}", throttle_duration_sec=2.0)

    def take_up_waiting(self) -> None:
        """The waiting depth frame, once its camera_info and joint state are here (or can no longer come:
        then it is processed, and skipped with the reason)."""
        if self.waiting is not None:
            self.on_depth(self.waiting)

    def restart_timeline(self, t: float) -> None:
        """Depth stamps went back to t: forget the completion timer, the queued view and later joint states."""
        skew = self.param("max_stamp_skew")
        keep = [(s, m) for s, m in zip(self.joint_stamps, self.joint_msgs, strict=True) if s <= t + skew]
        self.get_logger().warn(
            f"depth stamps went back {self.last_depth_stamp - t:.3f} s, to {t:.3f} s (a bag played again?): "
            f"completion restarts; {len(self.joint_stamps) - len(keep)} joint states of the old timeline dropped"
        )
        self.joint_stamps.clear()
        self.joint_msgs.clear()
        for s, m in keep:
            self.joint_stamps.append(s)
            self.joint_msgs.append(m)
        self.last_completion = -np.inf
        with self.job_ready:
            self.job = None
            self.restart_fusion()

    def restart_fusion(self, clear: bool = True) -> None:
        """A new still period: no completion of it yet, and no views (clear) (call with job_ready held)."""
        if clear:
            self.fusion.clear()
        self.generation += 1
        self.settled, self.previous = False, None

    def check_image(self, msg: Image) -> None:
        """CameraError before any work on an image above max_pixels or of another size than the camera."""
        check_size("depth image", msg.width, msg.height, self.param("max_pixels"))
        c = self.camera
        if (msg.width, msg.height) != (c.width, c.height):
            raise CameraError(
                f"depth image is {msg.width}x{msg.height} but camera_info says {c.width}x{c.height}"
            )

    def process(self, msg: Image) -> None:
        if self.camera is None:
            raise PerceptionError("no camera_info yet")
        self.check_image(msg)
        t = stamp_seconds(msg.header.stamp)
        if t < self.last_depth_stamp:
            self.restart_timeline(t)
        self.last_depth_stamp = t
        js = self.joint_state_at(t)
        if js is None:
            raise PerceptionError("no joint state within max_stamp_skew of the depth image")
        raw, encoding = image_to_depth(msg)
        q = self.robot.configuration(*joint_names_and_positions(js))
        world_T_camera, world_T_gripper, shapes = self.robot.poses(q)
        r = process_frame(
            raw,
            encoding,
            self.camera,
            world_T_camera,
            world_T_gripper,
            shapes,
            self.self_filter,
            self.segmenter,
        )
        stamp, cam_frame = msg.header.stamp, msg.header.frame_id or self.param("camera_frame")
        self.pub_depth.publish(fill_image(Image(), r.depth, "32FC1", cam_frame, stamp))
        self.pub_mask.publish(fill_image(Image(), r.mask.astype(np.uint8) * 255, "mono8", cam_frame, stamp))
        if r.Pv is None:
            raise PerceptionError(r.message)
        frame = self.cloud_frame()
        self.pub_pv.publish(cloud_to_msg(PointCloud2(), xyz_columns(r.Pv), frame, stamp))
        pads = self.robot.finger_pads(q) if self.param("use_contacts") else None
        gripper_T_camera = np.linalg.inv(world_T_gripper) @ world_T_camera
        Pv, fused = r.Pv, self.fusion.window > 1
        if fused:
            with self.job_ready:
                if self.fusion.add(Pv, gripper_T_camera, self.camera, q):
                    self.restart_fusion(clear=False)  # the fusion kept this view alone
                    self.get_logger().info("the robot or the object moved: fusing the views anew")
                if not self.fusion.full or self.settled:
                    return
                Pv = self.fusion.fused()
        now = stamp_seconds(stamp)
        period = self.param("completion_period")
        if period > 0 and now - self.last_completion >= period:
            self.last_completion = now
            seen = None  # (made only for a frame that is completed, not for every frame)
            if self.param("use_free_space"):  # the raw view, robot included, in the gripper frame
                seen = SeenFree(depth_to_meters(raw, encoding), self.camera, gripper_T_camera)
            with self.job_ready:  # replaces a job the worker has not started: the newest view wins
                self.job = (Pv, stamp, frame, pads, seen, self.generation if fused else None)
                self.job_ready.notify()

    def completion_worker(self) -> None:
        """Complete the newest queued Pv and publish Po, until the node is destroyed."""
        while True:
            with self.job_ready:
                self.job_ready.wait_for(lambda: self.job is not None or self.stopping)
                if self.stopping:
                    return
                (Pv, stamp, frame, pads, seen, generation), self.job = self.job, None
            try:
                c = self.complete(Pv, self.param("object_class"), 0.0, 0, pads, seen)
            except CompletionCancelledError:
                return
            except (PerceptionError, ValueError, KeyError) as e:
                self.get_logger().warn(f"completion failed: {e}")
                continue
            except Exception as e:  # the worker carries on with the next view
                self.get_logger().error(f"completion failed: {e!r}")
                continue
            if generation is not None and not self.seen_enough(c, generation, len(Pv)):
                continue
            if not self.stopping:
                self.pub_po.publish(
                    cloud_to_msg(PointCloud2(), xyz_columns(c.Po, c.normals, c.f), frame, stamp)
                )

    def seen_enough(self, c, generation: int, n_fused: int) -> bool:
        """Whether this completion of the fused views is the still period's Po: its fusion is the
        current one, and it is within stable_tol of the previous completion (or stable_tol is 0)."""
        with self.job_ready:
            if generation != self.generation or self.settled:
                return False
            tol, previous = self.param("stable_tol"), self.previous
            change = chamfer(previous.Po, c.Po) if previous is not None else np.inf
            self.previous = c
            if tol > 0 and not change < tol:
                return False
            self.settled = True
        self.get_logger().info(
            f"seen enough: {self.fusion.window} views fused ({n_fused} points), completion changed "
            f"{1000 * change:.2f} mm since the last one; publishing Po"
        )
        return True

    def complete(self, Pv: np.ndarray, object_class: str, beta: float, iterations: int, pads=None, seen=None):
        if not 0 <= iterations <= MAX_ITERATIONS:
            raise ValueError(
                f"iterations must be 0 (the node's default) to {MAX_ITERATIONS}, not {iterations}"
            )
        if not np.isfinite(beta) or beta < 0:
            raise ValueError(f"beta must be a finite number >= 0 (0: the node's default), not {beta}")
        with self.completion_lock:
            return self.completer.complete(
                Pv,
                object_class or self.param("object_class"),
                pads=pads,
                free=seen,
                stop=self.stop,
                beta=beta if beta > 0 else self.param("beta"),
                iterations=iterations if iterations > 0 else self.param("iterations"),
                pose_search=self.param("pose_search"),
                pose_top=self.param("pose_top"),
                lr_z=self.param("lr_z"),
                refine_pose=self.param("refine_pose"),
                mls_k=self.param("mls_k"),
                mls_upsample=self.param("mls_upsample"),
                mirror_tol=self.param("mirror_tol"),
                close_depth=self.param("close_depth"),
                seal_reach=self.param("seal_reach"),
                extend_reach=self.param("extend_reach"),
            )

    def destroy_node(self) -> None:
        self.stop.set()  # a completion in progress is cancelled: the node stops in a fraction of a second
        with self.job_ready:
            self.stopping = True
            self.job_ready.notify()
        self.worker.join(timeout=10.0)
        super().destroy_node()

    def on_complete_shape(self, request: CompleteShape.Request, response: CompleteShape.Response):
        try:
            Pv = msg_to_xyz(request.partial)
            c = self.complete(Pv, request.object_class, request.beta, request.iterations)
        except (PerceptionError, ValueError, KeyError) as e:
            response.success, response.message = False, str(e)
            return response
        except Exception as e:  # never die of a request
            self.get_logger().error(f"complete_shape failed: {e!r}")
            response.success, response.message = False, f"internal error: {e!r}"
            return response
        frame = request.partial.header.frame_id or self.cloud_frame()
        cloud_to_msg(
            response.completed, xyz_columns(c.Po, c.normals, c.f), frame, request.partial.header.stamp
        )
        response.success = True
        response.message = f"completed in {c.seconds:.2f} s"
        response.visible_points = c.n_visible
        response.reconstructed_points = len(c.Pr)
        return response


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = PerceptionNode()
        rclpy.spin(node, executor=MultiThreadedExecutor(num_threads=2))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()

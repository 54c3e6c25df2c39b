"""dmg-play-bag: publish a recorded rosbag2 session on its topics, with its original timing."""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from tqdm import tqdm

from dmg_executor.bag import bag_summary, message_class, read_bag
from dmg_executor.exceptions import BagError


class BagPlayer(Node):
    """Publishes the serialized messages of a bag as they were recorded (rate scales time)."""

    def __init__(self, path: str, rate: float = 1.0, topics: list[str] | None = None):
        super().__init__("dmg_bag_player")
        if rate <= 0:
            raise BagError(f"rate must be positive, got {rate}")
        self.path, self.rate = path, rate
        summary = bag_summary(path)
        self.topics = {t: ty for t, (ty, _) in summary.items() if not topics or t in topics}
        if not self.topics:
            raise BagError(f"{path} has none of the topics {topics}; it has {sorted(summary)}")
        self.count = sum(summary[t][1] for t in self.topics)
        self.pubs = {t: self.create_publisher(message_class(ty), t, 10) for t, ty in self.topics.items()}

    def wait_for_subscribers(self, timeout: float, settle: float = 1.0) -> bool:
        """Wait until every topic has a subscriber (or timeout), then settle seconds more; True if they all have one.

        Discovery is two-sided: a publisher may count a subscription before that subscription has matched the
        publisher, and what is published in between is lost to it (a node's first camera_info, say). The settle
        time lets the subscribers' side catch up, as `ros2 bag play --delay` does.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.pubs.values()):
                time.sleep(settle)
                return True
            time.sleep(0.05)
        return False

    def play(self, progress: bool = True) -> int:
        """Publish every message once, in time order; the number published.

        On a damaged bag the messages before the damage are published, then BagError says how many.
        """
        start_wall, start_bag, n = None, None, 0
        with tqdm(total=self.count, desc=f"playing {self.path}", unit="msg", disable=not progress) as bar:
            try:
                for rec in read_bag(self.path, self.topics):
                    if start_bag is None:
                        start_wall, start_bag = time.monotonic(), rec.t_ns
                    delay = (rec.t_ns - start_bag) / 1e9 / self.rate - (time.monotonic() - start_wall)
                    if delay > 0:
                        time.sleep(delay)
                    self.pubs[rec.topic].publish(rec.data)  # the recorded CDR bytes, as rosbag2 plays them
                    n += 1
                    bar.update()
            except BagError as e:
                raise BagError(f"{e}; {n} of its {self.count} messages were published before") from e
        return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dmg-play-bag", description=__doc__)
    ap.add_argument("bag", help="rosbag2 folder (MCAP or sqlite3 storage)")
    ap.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    ap.add_argument("--topics", nargs="*", help="only these topics")
    ap.add_argument("--loop", action="store_true", help="play again and again until interrupted")
    ap.add_argument(
        "--wait-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="first wait up to S seconds until every topic has a subscriber (then --settle seconds more)",
    )
    ap.add_argument(
        "--settle",
        type=float,
        default=1.0,
        metavar="S",
        help="with --wait-subscribers: seconds to wait once every topic has a subscriber, for the subscribers "
        "to match the player too (default 1)",
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args, ros_args = ap.parse_known_args(argv)
    if not args.settle >= 0 or args.settle == float("inf"):  # (NaN too)
        ap.error(f"--settle must be a finite number of seconds >= 0, got {args.settle}")
    rclpy.init(args=ros_args)
    player = None
    try:
        player = BagPlayer(args.bag, args.rate, args.topics)
        if args.wait_subscribers > 0 and not player.wait_for_subscribers(args.wait_subscribers, args.settle):
            print(
                f"dmg-play-bag: not every topic had a subscriber after {args.wait_subscribers} s; playing anyway",
                file=sys.stderr,
            )
        while True:
            player.play(progress=not args.quiet)
            if not args.loop:
                break
        time.sleep(0.5)  # let the last messages leave before the publishers go
        return 0
    except BagError as e:
        print(f"dmg-play-bag: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C: rclpy's signal handler shuts the context down before Python raises KeyboardInterrupt,
        # so a publish in between fails with "publisher's context is invalid"; that is the interrupt too
        return 0
    finally:
        if player is not None:
            player.destroy_node()
        rclpy.try_shutdown()


def record_sim_main(argv: list[str] | None = None) -> int:
    """dmg-record-sim: record a session of the simulated YuMi holding a YCB stand-in into a bag."""
    from dmg_executor.bag import write_bag
    from dmg_executor.sim import HeldObjectSim
    from dmg_perception.shapes import held_pose, ycb_shape

    ap = argparse.ArgumentParser(prog="dmg-record-sim", description=record_sim_main.__doc__)
    ap.add_argument("--out", required=True, help="new rosbag2 folder to write")
    ap.add_argument("--object", default="hammer", help="YCB stand-in held by the right gripper")
    ap.add_argument("--frames", type=int, default=5, help="Kinect frames to record (30 Hz)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the depth noise")
    ap.add_argument(
        "--grasp-x",
        type=float,
        default=-0.05,
        help="where along its x axis the object is held [m, object frame] (default: the hammer's handle)",
    )
    ap.add_argument(
        "--roll",
        type=float,
        default=0.0,
        help="the object turned about its x axis first [deg] (90: a box held across its third side)",
    )
    ap.add_argument(
        "--tcp-z",
        type=float,
        default=0.0,
        help="the object's origin this far beyond the tcp along the approach axis [m] (away from the palm)",
    )
    ap.add_argument(
        "--execute",
        action="store_true",
        help="record a whole executed session instead: the gelatin box slid by --slide in the closed "
        "loop (depth, colour around the AprilTag, joint states, the tag's poses, the feedback; recording.py)",
    )
    ap.add_argument("--slide", type=float, default=0.015, help="with --execute: the slide [m]")
    args = ap.parse_args(argv)
    if args.execute:
        return _record_execution(args)
    try:
        if args.frames <= 0:
            raise BagError(f"--frames must be positive, got {args.frames}")
        sim = HeldObjectSim(
            shape=ycb_shape(args.object), tcp_T_object=held_pose(args.grasp_x, args.roll, args.tcp_z)
        )
        frames = tqdm(
            sim.session(args.frames, seed=args.seed), total=5 * args.frames, desc="recording", unit="msg"
        )
        print(write_bag(args.out, frames))
        return 0
    except (BagError, ValueError) as e:  # ShapeError and the simulator's grasp errors are ValueErrors
        print(f"dmg-record-sim: {e}", file=sys.stderr)
        return 2


def _record_execution(args) -> int:
    import json

    from dmg_executor.bag import write_bag
    from dmg_executor.exceptions import ExecutorError
    from dmg_executor.recording import executed_session
    from dmg_planner.exceptions import PlannerError

    try:
        print(
            "dmg-record-sim: executing the plan on the simulated YuMi (a minute or two) ...", file=sys.stderr
        )
        messages, summary = executed_session(slide=args.slide, seed=args.seed)
        path = write_bag(args.out, tqdm(messages, desc="writing", unit="msg"))
        (path / "session.json").write_text(json.dumps(summary, indent=2))
        print(path)
        print(summary["message"], file=sys.stderr)
        return 0
    except (BagError, ExecutorError, PlannerError, ValueError) as e:
        print(f"dmg-record-sim: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

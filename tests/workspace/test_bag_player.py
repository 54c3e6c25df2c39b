"""dmg-play-bag across processes: the recorded spacing of messages, --rate, --loop, and their content.

The bag spans 2 s with uneven gaps (0.4 s, then 1.6 s), so a player that ignores the stamps, spaces
messages evenly or ignores --rate shows it. Times are taken where the test receives the messages;
the bounds leave 0.3 s or more for a loaded machine (no speed is measured here, only the spacing a
player must keep).
"""

from __future__ import annotations

import time

import pytest
from sensor_msgs.msg import JointState

from dmg_executor.bag import write_bag
from dmg_executor.sim import stamp

T0 = 1_700_000_000_000_000_000
OFFSETS_S = (0.0, 0.4, 2.0)
TOPIC = "/test_player/joint_states"


def message(i: int) -> JointState:
    msg = JointState(name=["a", "b"], position=[float(i), -0.5 * i])
    msg.header.stamp = stamp(T0 + int(OFFSETS_S[i] * 1e9))
    return msg


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    messages = [(TOPIC, T0 + int(s * 1e9), message(i)) for i, s in enumerate(OFFSETS_S)]
    return write_bag(tmp_path_factory.mktemp("player") / "spaced", messages)


def play(launch_node, node, bag, *args: str, count: int, timeout: float = 60.0):
    """Start dmg-play-bag with args; [(receive time, message)] until `count` arrived; and the player."""
    got: list[tuple[float, JointState]] = []
    node.create_subscription(JointState, TOPIC, lambda m: got.append((time.monotonic(), m)), 50)
    player = launch_node(["dmg-play-bag", str(bag), "--wait-subscribers", "20", "--quiet", *args])
    deadline = time.monotonic() + timeout
    while len(got) < count and time.monotonic() < deadline:
        node.test_executor.spin_once(timeout_sec=0.005)
    assert len(got) >= count, f"{len(got)} of {count} messages: {player.output()}"
    return got, player


def content(msg: JointState) -> tuple:
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, list(msg.name), list(msg.position))


def test_the_player_keeps_the_recorded_spacing_and_its_rate_scales_it(bag, launch_node, ros_client_node):
    """Planted bugs caught: no waiting (all at once), even spacing, --rate ignored or multiplied."""
    at1, player = play(launch_node, ros_client_node, bag, count=3)
    assert player.proc.wait(30) == 0, player.output()
    assert [content(m) for _, m in at1] == [content(message(i)) for i in range(3)]  # as recorded, in order
    t = [s for s, _ in at1]
    assert t[2] - t[0] > 2.0 - 0.3 and t[2] - t[1] > 2 * (
        t[1] - t[0]
    )  # 2 s in all, the second gap 4x the first

    at5, player = play(launch_node, ros_client_node, bag, "--rate", "5", count=3)
    assert player.proc.wait(30) == 0, player.output()
    t5 = [s for s, _ in at5]
    assert 0.4 - 0.1 < t5[2] - t5[0] < 0.4 + 0.8  # 2 s at 5x; 2 s (rate ignored) or 10 s (multiplied) fail
    assert [content(m) for _, m in at5] == [content(message(i)) for i in range(3)]


def test_loop_plays_the_bag_again_until_interrupted(bag, launch_node, ros_client_node):
    """Planted bugs caught: --loop ignored (one pass, the player exits), a second pass that skips or
    reorders messages, a loop that does not stop on SIGINT with exit code 0."""
    got, player = play(launch_node, ros_client_node, bag, "--loop", "--rate", "10", count=7)
    assert player.proc.poll() is None  # still playing
    assert [content(m) for _, m in got[:7]] == [content(message(i % 3)) for i in range(7)]
    assert player.stop() == 0


def test_an_interrupt_under_a_publish_ends_playing_with_exit_code_0(bag, monkeypatch):
    """Bug it catches: Ctrl-C answered with a traceback and exit code 1. rclpy's signal handler shuts
    the context down before Python raises KeyboardInterrupt, and a publish in between fails with
    "publisher's context is invalid" (a --loop player stopped so under a loaded CI machine). Here the
    context is shut down just before a publish, as the handler does."""
    import rclpy

    from dmg_executor import bag_player

    def interrupted_play(self, progress=True):
        rclpy.shutdown()
        next(iter(self.pubs.values())).publish(message(0))

    monkeypatch.setattr(bag_player.BagPlayer, "play", interrupted_play)
    assert bag_player.main([str(bag), "--quiet", "--loop"]) == 0

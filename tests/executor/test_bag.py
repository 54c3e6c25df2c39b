"""Bags: the simulated YuMi's session written with rosbags, read back, and played across processes."""

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import CameraInfo, Image, JointState

from dmg_executor.bag import bag_summary, read_bag, write_bag
from dmg_executor.exceptions import BagError
from dmg_executor.sim import HeldObjectSim


@pytest.fixture(scope="module")
def sim():
    return HeldObjectSim()


@pytest.fixture(scope="module")
def bag(sim, tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp("bags") / "session", sim.session(frames=2))


def test_session_round_trips_through_the_bag(sim, bag):
    assert bag_summary(bag) == {
        "/joint_states": ("sensor_msgs/msg/JointState", 6),
        "/kinect/depth/camera_info": ("sensor_msgs/msg/CameraInfo", 2),
        "/kinect/depth/image_raw": ("sensor_msgs/msg/Image", 2),
    }
    records = list(read_bag(bag))
    assert [r.t_ns for r in records] == sorted(r.t_ns for r in records)
    depth = next(r.message() for r in records if r.topic == "/kinect/depth/image_raw")
    assert isinstance(depth, Image) and depth.encoding == "16UC1"
    assert (depth.width, depth.height) == (512, 424)
    mm = np.frombuffer(bytes(depth.data), np.uint16).reshape(424, 512)
    seen = mm[mm > 0]
    assert 0.1 < seen.size / mm.size < 1.0  # the robot and the object, not an empty or a full image
    assert seen.min() >= 500 and seen.max() <= 4500  # within the Kinect's 0.5-4.5 m range
    joints = next(r.message() for r in records if r.topic == "/joint_states")
    assert isinstance(joints, JointState)
    assert joints.position[list(joints.name).index("yumi_joint_1_r")] == pytest.approx(sim.right_arm[0])
    info = next(r.message() for r in records if r.topic == "/kinect/depth/camera_info")
    assert isinstance(info, CameraInfo) and info.k[0] == sim.camera.fx


def test_only_the_topics_asked_for(bag):
    assert {r.topic for r in read_bag(bag, ["/joint_states"])} == {"/joint_states"}


def test_existing_bag_is_never_overwritten(bag):
    before = (bag / "metadata.yaml").read_bytes()
    with pytest.raises(BagError, match="exists"):
        write_bag(bag, [])
    assert (bag / "metadata.yaml").read_bytes() == before


def test_truncated_and_missing_bags_are_clear_errors(bag, tmp_path):
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "metadata.yaml").write_bytes((bag / "metadata.yaml").read_bytes())
    data = (bag / "session.mcap").read_bytes()
    (cut / "cut.mcap").write_bytes(data[: len(data) // 3])
    (cut / "metadata.yaml").write_text(
        (cut / "metadata.yaml").read_text().replace("session.mcap", "cut.mcap")
    )
    with pytest.raises(BagError, match="cannot read"):
        list(read_bag(cut))
    with pytest.raises(BagError, match="not a rosbag2"):
        list(read_bag(tmp_path / "nothing"))


def test_player_publishes_the_bag_across_processes(bag, launch_node, ros_client_node):
    received = []
    ros_client_node.create_subscription(JointState, "/joint_states", received.append, 10)
    player = launch_node(["dmg-play-bag", str(bag), "--wait-subscribers", "10", "--rate", "2", "--quiet"])
    deadline = 200
    while player.proc.poll() is None and deadline > 0:
        ros_client_node.test_executor.spin_once(timeout_sec=0.1)
        deadline -= 1
    for _ in range(10):
        ros_client_node.test_executor.spin_once(timeout_sec=0.05)
    assert player.proc.returncode == 0, player.output()
    assert len(received) == 6
    assert received[0].name[0].startswith("yumi_joint")
    assert rclpy.ok(context=ros_client_node.context)


def test_player_refuses_a_broken_bag(tmp_path, launch_node):
    player = launch_node(["dmg-play-bag", str(tmp_path / "missing")])
    assert player.proc.wait(30) == 2
    assert "not a rosbag2" in player.output() or "cannot read" in player.output()


def test_record_sim_refuses_grasps_the_gripper_cannot_make(tmp_path, capsys):
    from dmg_executor.bag_player import record_sim_main

    assert (
        record_sim_main(["--out", str(tmp_path / "a"), "--object", "gelatin_box"]) == 2
    )  # grasp line misses it
    assert "does not pass through the object" in capsys.readouterr().err
    wide = ["--out", str(tmp_path / "b"), "--object", "gelatin_box", "--grasp-x", "0.0"]
    assert record_sim_main(wide) == 2  # 73 mm across: wider than the 50 mm stroke
    assert "the gripper opens 0 to 50 mm" in capsys.readouterr().err
    assert record_sim_main(["--out", str(tmp_path / "c"), "--object", "nope"]) == 2
    assert not any(tmp_path.iterdir())  # nothing half written


def test_player_refuses_a_settle_time_it_cannot_wait(bag, capsys):
    """--settle negative, NaN or infinite is the parser's error (exit 2), before ROS starts or anything is
    published; time.sleep would otherwise raise mid-run or wait forever."""
    from dmg_executor.bag_player import main as play_main

    for bad in ("-1", "nan", "inf"):
        with pytest.raises(SystemExit) as e:
            play_main([str(bag), "--wait-subscribers", "1", "--settle", bad])
        assert e.value.code == 2
        assert "--settle must be a finite number of seconds >= 0" in capsys.readouterr().err

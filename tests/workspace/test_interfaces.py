"""dmg_msgs is built into the venv and imports with no ROS environment set."""

import subprocess
import sys


def test_dmg_msgs_import_without_environment():
    env = {"PATH": "/usr/bin:/bin", "HOME": "/tmp"}
    code = (
        "from dmg_msgs.srv import PlanInHand, ManageGraphs, CompleteShape\n"
        "from dmg_msgs.action import ExecutePlan\n"
        "from dmg_msgs.msg import Grasp, InHandMotion\n"
        "r = PlanInHand.Request(object_id='box')\n"
        "assert r.criterion == PlanInHand.Request.CRITERION_SHORTEST\n"
        "assert InHandMotion.TRANSLATION == 1\n"
        "print(ExecutePlan.Feedback().phase == '')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


def test_messages_round_trip_through_cdr():
    from rclpy.serialization import deserialize_message, serialize_message

    from dmg_msgs.msg import Grasp, InHandMotion

    m = InHandMotion(type=InHandMotion.TRANSLATION, certainty=0.7)
    m.finger1.x, m.push_direction.z = 0.01, -1.0
    back = deserialize_message(serialize_message(m), InHandMotion)
    assert back.type == InHandMotion.TRANSLATION
    assert back.finger1.x == 0.01 and back.push_direction.z == -1.0 and back.certainty == 0.7
    g = Grasp()
    assert g.orientation.w == 1.0  # geometry_msgs default is the identity rotation

"""Start the dmg suite on a ROS 2 Jazzy install: planner, perception, the simulated YuMi and the executor.

    colcon build && source install/setup.bash
    ros2 launch dmg_executor dmg.launch.py                      # all four, config/dmg.yaml
    ros2 launch dmg_executor dmg.launch.py sim:=false           # a real YuMi: no sim_node
    ros2 launch dmg_executor dmg.launch.py params_file:=my.yaml

Every node reads its own section of the YAML (`dmg_planner`, `perception`, `yumi_sim`,
`dmg_executor`: the names the nodes give themselves). Without ros2 launch (this workspace),
`dmg-launch` (dmg_executor/launcher.py) starts the same nodes with the same YAML.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# (package, executable, node name); dmg_executor/launcher.py starts the same list
NODES = [
    ("dmg_planner", "planner_node", "dmg_planner"),
    ("dmg_perception", "perception_node", "perception"),
    ("dmg_executor", "sim_node", "yumi_sim"),
    ("dmg_executor", "executor_node", "dmg_executor"),
]


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory("dmg_executor"), "config", "dmg.yaml")
    params_file = LaunchConfiguration("params_file")
    sim = LaunchConfiguration("sim")
    actions = [
        DeclareLaunchArgument(
            "params_file", default_value=default_params, description="YAML of the nodes' parameters"
        ),
        DeclareLaunchArgument(
            "sim", default_value="true", description="start sim_node, the simulated YuMi (false: a real one)"
        ),
    ]
    for package, executable, name in NODES:
        actions.append(
            Node(
                package=package,
                executable=executable,
                name=name,
                # with the sim, the executor keeps its time (/clock): use_sim_time is `sim`
                parameters=[params_file] + ([{"use_sim_time": sim}] if executable == "executor_node" else []),
                output="screen",
                emulate_tty=True,
                condition=IfCondition(sim) if executable == "sim_node" else None,
            )
        )
    return LaunchDescription(actions)

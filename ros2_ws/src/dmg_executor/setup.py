"""ament_python package dmg_executor: Dual-arm push execution with Pinocchio IK and AprilTag feedback."""

from setuptools import find_packages, setup

package_name = "dmg_executor"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", ["launch/dmg.launch.py"]),
        ("share/" + package_name + "/config", ["config/dmg.yaml", "config/baxter.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dmg developers",
    maintainer_email="dev@dmg.invalid",
    description="Dual-arm push execution with Pinocchio IK and AprilTag feedback.",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "dmg-play-bag = dmg_executor.bag_player:main",
            "dmg-record-sim = dmg_executor.bag_player:record_sim_main",
            "sim_node = dmg_executor.sim_node:main",
            "executor_node = dmg_executor.executor_node:main",
            "dmg-launch = dmg_executor.launcher:main",
        ],
    },
)

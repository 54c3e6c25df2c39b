"""ament_python package dmg_perception: Kinect depth to a completed object cloud: robot self-filter, segmentation, learned shape prior."""

from setuptools import find_packages, setup

package_name = "dmg_perception"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    package_data={package_name: ["weights/*.pt"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dmg developers",
    maintainer_email="dev@dmg.invalid",
    description="Kinect depth to a completed object cloud: robot self-filter, segmentation, learned shape prior.",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "perception_node = dmg_perception.perception_node:main",
            "dmg-complete = dmg_perception.complete_cli:main",
            "dmg-train-shape-prior = dmg_perception.train_shape_prior:main",
        ],
    },
)

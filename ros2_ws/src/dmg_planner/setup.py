"""ament_python package dmg_planner: The online Dexterous Manipulation Graph and the in-hand planner service."""

from setuptools import find_packages, setup

package_name = "dmg_planner"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dmg developers",
    maintainer_email="dev@dmg.invalid",
    description="The online Dexterous Manipulation Graph and the in-hand planner service.",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "planner_node = dmg_planner.planner_node:main",
            "dmg-plan = dmg_planner.cli:main",
        ],
    },
)

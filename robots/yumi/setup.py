"""yumi_description: the ABB YuMi IRB 14000 as dmg models it (URDF, Kinect mount, gripper config)."""

from pathlib import Path

from setuptools import find_packages, setup

package_name = "yumi_description"
here = Path(__file__).parent


def tree(folder: str) -> list[tuple[str, list[str]]]:
    """data_files entries installing folder under share/yumi_description."""
    return (
        [
            (
                f"share/{package_name}/{d.relative_to(here)}",
                [str(f.relative_to(here)) for f in d.iterdir() if f.is_file()],
            )
            for d in [here / folder, *sorted((here / folder).rglob("*"))]
            if d.is_dir()
        ]
        if (here / folder).is_dir()
        else []
    )


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(),
    package_data={package_name: ["urdf/*", "config/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        *tree("urdf"),
        *tree("config"),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dmg developers",
    maintainer_email="dev@dmg.invalid",
    description="ABB YuMi description for dmg",
    license="BSD-3-Clause",
)

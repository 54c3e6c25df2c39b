#!/usr/bin/env python3
"""Write robots/yumi/urdf/yumi.urdf from the tables of numbers below (sources: shared/FACTS.md).

Run: .venv/bin/python robots/yumi/scripts/generate_urdf.py            (writes the file)
     .venv/bin/python robots/yumi/scripts/generate_urdf.py --stdout   (prints it)
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

PI = math.pi
D2R = PI / 180.0

# ---------------------------------------------------------------------------------------------
# Arm kinematics: ABB YuMi IRB 14000 (public description kth-ros-pkg/yumi, via FACTS.md).
# Chain order from the body: 1, 2, 7, 3, 4, 5, 6. All joints revolute about local z.
# joint -> (origin xyz, origin rpy, lower deg, upper deg, max velocity deg/s)
# ---------------------------------------------------------------------------------------------
CHAIN = ["1", "2", "7", "3", "4", "5", "6"]
JOINT_1 = {
    "r": ((0.05355, -0.0725, 0.41492), (-0.9795, -0.5682, -2.3155)),
    "l": ((0.05355, 0.0725, 0.41492), (0.9781, -0.5716, 2.3180)),
}
JOINTS = {  # shared by both arms (joint 1 origin from JOINT_1)
    "1": (None, None, -168.5, 168.5, 180.0),
    "2": ((0.03, 0.0, 0.1), (PI / 2, 0.0, 0.0), -143.5, 43.5, 180.0),
    "7": ((-0.03, 0.17283, 0.0), (-PI / 2, 0.0, 0.0), -168.5, 168.5, 180.0),
    "3": ((-0.04188, 0.0, 0.07873), (PI / 2, -PI / 2, 0.0), -123.5, 80.0, 180.0),
    "4": ((0.0405, 0.16461, 0.0), (-PI / 2, 0.0, 0.0), -290.0, 290.0, 400.0),
    "5": ((-0.027, 0.0, 0.10039), (PI / 2, 0.0, 0.0), -88.0, 138.0, 400.0),
    "6": ((0.027, 0.029, 0.0), (-PI / 2, 0.0, 0.0), -229.0, 229.0, 400.0),
}
ARM_EFFORT = 36.0  # N m, nominal; not used by dmg

# Link i (yumi_link_i) carries a cylinder from its frame origin towards the origin of the next joint
# (that share of the way), radius below (approx. from the real arm, ~90 mm thick near the shoulder,
# ~60 mm at the wrist), plus, where marked, a sphere of the same radius at its distal end (a capsule
# without capsules: urdfdom has none). Link 5 stops short: the forearm narrows into the wrist fork,
# and a full cylinder would touch the gripper at wrist bends the real robot makes.
# link -> (radius, share of the way to the next joint, end sphere, mass kg)
LINKS = {
    "1": (0.045, 1.0, True, 1.2),
    "2": (0.042, 1.0, True, 1.0),
    "3": (0.040, 1.0, True, 0.8),
    "4": (0.038, 1.0, True, 0.8),
    "5": (0.030, 0.55, False, 0.6),
    "6": (0.032, 1.0, True, 0.4),
    "7": (0.030, 1.0, False, 0.1),
}
LINK_7_LENGTH = 0.007  # flange disc: link_7 origin to the gripper base

# ---------------------------------------------------------------------------------------------
# SmartGripper. Base at link_7 + (0, 0, 0.007), rpy (0, 0, pi). Finger joints at (0, -+0.0065,
# 0.0837) from the base, prismatic 0 to 0.025 m along -+y (outwards), the second a mimic of the
# first. Finger 1 = gripper_<s>_finger_r (the driven joint gripper_<s>_joint, on -y of the base),
# finger 2 = gripper_<s>_finger_l (gripper_<s>_joint_m, on +y). So the grasp line finger 1 ->
# finger 2 is +y of the base and the approach (palm -> fingertips) is +z of the base.
# ---------------------------------------------------------------------------------------------
GRIPPER_BASE_XYZ = (0.0, 0.0, LINK_7_LENGTH)
GRIPPER_BASE_RPY = (0.0, 0.0, PI)
PALM = (0.069, 0.083, 0.0837)  # box x, y, z of the gripper body (z: base to the finger slides)
PALM_MASS = 0.23
FINGER_JOINT_Y = 0.0065
FINGER_JOINT_Z = 0.0837
FINGER_STROKE = 0.025  # m per finger
FINGER_VELOCITY = 0.025  # m/s
FINGER_EFFORT = 20.0  # N
FINGER_BOX = (0.022, 0.008, 0.054)  # x (width), y (pad thickness), z (length) of a finger
FINGER_MASS = 0.01
# Fingertip contact: on the inner face of the pad, ~143 mm from the flange (FACTS.md). The pad's
# inner face is FINGER_JOINT_Y inwards of the finger joint, so closed fingers touch (0 to 50 mm).
FINGERTIP_Z = 0.143 - LINK_7_LENGTH - FINGER_JOINT_Z  # along z, from the finger frame
FINGERTIP_INWARD = FINGER_JOINT_Y  # along the grasp line, towards the other finger

# ---------------------------------------------------------------------------------------------
# Scene: world on the floor, table top at TABLE_HEIGHT, the YuMi standing on it at the origin.
# ---------------------------------------------------------------------------------------------
TABLE_HEIGHT = 0.75
TABLE_SIZE = (1.0, 1.4, 0.04)  # x, y, thickness
TABLE_CENTER_X = 0.25  # reaches 0.75 m in front of the body origin, 0.25 m behind it
# YuMi body as primitives in yumi_body (approx. from the IRB 14000 outline: 399 x 497 mm footprint,
# a torso rising to the shoulders at z ~ 0.41 and a head with the arm mounts).
# name -> (box size xyz, centre xyz)
BODY_BOXES = {
    "base": ((0.36, 0.46, 0.10), (-0.05, 0.0, 0.05)),
    "torso": ((0.20, 0.20, 0.30), (-0.07, 0.0, 0.25)),
    "head": ((0.14, 0.12, 0.17), (-0.03, 0.0, 0.44)),
}
BODY_MASS = 15.0

# Kinect v2 on a post rising from the back of the torso, looking down at the hands. Placed so that
# both grippers at NEUTRAL (beside the body, ~0.5 m out) and the work space in front of the body
# (x 0.2 to 0.65 m) lie in the 70 x 60 deg depth image, all farther than the 0.5 m minimum range.
KINECT_MOUNT_XY = (-0.14, 0.0)
KINECT_POST_BOTTOM_Z = 0.40  # torso top
KINECT_XYZ = (-0.12, 0.0, 1.45)  # kinect_link in yumi_body
KINECT_PITCH = 1.35  # rad, tilt down about y (x forward, z up in kinect_link)
KINECT_BOX = (0.066, 0.249, 0.067)  # depth, width, height of the sensor housing
KINECT_MASS = 1.4
KINECT_POST_RADIUS = 0.02
KINECT_DEPTH_OFFSET = (0.0, 0.0, 0.0)  # depth sensor at the housing centre (the real one sits ~4 cm off)
OPTICAL_RPY = (-PI / 2, 0.0, -PI / 2)  # REP 103: z forward, x right, y down

# ---------------------------------------------------------------------------------------------


def f(values) -> str:
    """Numbers as a URDF attribute string."""
    return " ".join(f"{v:.10g}" for v in values)


def box_inertia(mass: float, size) -> str:
    """Inertial of a solid box."""
    x, y, z = size
    i = [mass / 12.0 * (y * y + z * z), mass / 12.0 * (x * x + z * z), mass / 12.0 * (x * x + y * y)]
    return (
        f'<mass value="{mass:.6g}"/>'
        f'<inertia ixx="{i[0]:.6g}" ixy="0" ixz="0" iyy="{i[1]:.6g}" iyz="0" izz="{i[2]:.6g}"/>'
    )


def geometry(kind: str, size) -> str:
    """A URDF <geometry> of a primitive."""
    if kind == "box":
        return f'<geometry><box size="{f(size)}"/></geometry>'
    if kind == "cylinder":
        return f'<geometry><cylinder radius="{size[0]:.6g}" length="{size[1]:.6g}"/></geometry>'
    return f'<geometry><sphere radius="{size[0]:.6g}"/></geometry>'


def shapes_xml(shapes, rgba: str) -> list[str]:
    """Visual and collision elements for each (kind, size, xyz, rpy)."""
    out = []
    for kind, size, xyz, rpy in shapes:
        origin = f'<origin xyz="{f(xyz)}" rpy="{f(rpy)}"/>'
        out.append(f'    <visual>{origin}{geometry(kind, size)}<material name="{rgba}"/></visual>')
        out.append(f"    <collision>{origin}{geometry(kind, size)}</collision>")
    return out


def link(
    name: str,
    mass: float = 0.0,
    com=(0.0, 0.0, 0.0),
    extent=(0.05, 0.05, 0.05),
    shapes=(),
    rgba: str = "grey",
) -> str:
    """A <link> with optional inertial (box-shaped) and primitive shapes."""
    lines = [f'  <link name="{name}">']
    if mass > 0:
        lines.append(
            f'    <inertial><origin xyz="{f(com)}" rpy="0 0 0"/>{box_inertia(mass, extent)}</inertial>'
        )
    lines += shapes_xml(shapes, rgba)
    lines.append("  </link>")
    return "\n".join(lines)


def joint(name: str, kind: str, parent: str, child: str, xyz, rpy, axis=None, limit=None, mimic=None) -> str:
    """A <joint>."""
    lines = [
        f'  <joint name="{name}" type="{kind}">',
        f'    <parent link="{parent}"/><child link="{child}"/>',
        f'    <origin xyz="{f(xyz)}" rpy="{f(rpy)}"/>',
    ]
    if axis is not None:
        lines.append(f'    <axis xyz="{f(axis)}"/>')
    if limit is not None:
        lo, hi, vel, effort = limit
        lines.append(
            f'    <limit lower="{lo:.8g}" upper="{hi:.8g}" velocity="{vel:.8g}" effort="{effort:.6g}"/>'
        )
    if mimic is not None:
        lines.append(f'    <mimic joint="{mimic}" multiplier="1" offset="0"/>')
    lines.append("  </joint>")
    return "\n".join(lines)


def segment_shapes(d, radius: float, share: float = 1.0, end_sphere: bool = True):
    """A cylinder from the origin to share * d (axis along d), and a sphere at d if end_sphere."""
    length = share * math.sqrt(sum(c * c for c in d))
    pitch = math.atan2(math.hypot(d[0], d[1]), d[2])  # rotate z onto d: yaw then pitch
    yaw = math.atan2(d[1], d[0])
    # rpy = (0, pitch, yaw) maps z to (cos(yaw) sin(pitch), sin(yaw) sin(pitch), cos(pitch)) = d / |d|
    mid = tuple(share * c / 2 for c in d)
    shapes = [("cylinder", (radius, length), mid, (0.0, pitch, yaw))]
    if end_sphere:
        shapes.append(("sphere", (radius,), tuple(d), (0, 0, 0)))
    return shapes


def arm(side: str) -> list[str]:
    """Links and joints of one arm (side 'r' or 'l') with its gripper."""
    out = []
    parent = "yumi_body"
    for k, (i, nxt) in enumerate(zip(CHAIN, [*CHAIN[1:], None], strict=True)):
        xyz, rpy = JOINT_1[side] if i == "1" else JOINTS[i][:2]
        lo, hi, vel = JOINTS[i][2:]
        child = f"yumi_link_{k + 1}_{side}"
        out.append(
            joint(
                f"yumi_joint_{i}_{side}",
                "revolute",
                parent,
                child,
                xyz,
                rpy,
                (0, 0, 1),
                (lo * D2R, hi * D2R, vel * D2R, ARM_EFFORT),
            )
        )
        radius, share, end_sphere, mass = LINKS[str(k + 1)]
        d = JOINTS[nxt][0] if nxt is not None else (0.0, 0.0, LINK_7_LENGTH)
        shapes = (
            segment_shapes(d, radius, share, end_sphere)
            if nxt is not None
            else [("cylinder", (radius, LINK_7_LENGTH), (0, 0, LINK_7_LENGTH / 2), (0, 0, 0))]
        )
        com = tuple(c / 2 for c in d)
        out.append(
            link(child, mass, com, (2 * radius, 2 * radius, max(2 * radius, 0.05)), shapes, "yumi_grey")
        )
        parent = child
    g = f"gripper_{side}"
    out.append(joint(f"{g}_base_joint", "fixed", parent, f"{g}_base", GRIPPER_BASE_XYZ, GRIPPER_BASE_RPY))
    palm = [("box", PALM, (0, 0, PALM[2] / 2), (0, 0, 0))]
    out.append(link(f"{g}_base", PALM_MASS, (0, 0, PALM[2] / 2), PALM, palm, "gripper_grey"))
    # finger 1 = finger_r (-y, driven), finger 2 = finger_l (+y, mimic); pads face each other.
    for finger, sign, jname, mimic in [
        ("finger_r", -1, f"{g}_joint", None),
        ("finger_l", +1, f"{g}_joint_m", f"{g}_joint"),
    ]:
        fl = f"{g}_{finger}"
        out.append(
            joint(
                jname,
                "prismatic",
                f"{g}_base",
                fl,
                (0, sign * FINGER_JOINT_Y, FINGER_JOINT_Z),
                (0, 0, 0),
                (0, sign, 0),
                (0.0, FINGER_STROKE, FINGER_VELOCITY, FINGER_EFFORT),
                mimic,
            )
        )
        # pad: inner face at -sign * FINGERTIP_INWARD from the finger frame, the box outwards of it
        pad_y = -sign * FINGERTIP_INWARD + sign * FINGER_BOX[1] / 2
        pad = [("box", FINGER_BOX, (0, pad_y, FINGER_BOX[2] / 2), (0, 0, 0))]
        out.append(link(fl, FINGER_MASS, (0, pad_y, FINGER_BOX[2] / 2), FINGER_BOX, pad, "finger_black"))
        out.append(
            joint(
                f"{fl}_tip_joint",
                "fixed",
                fl,
                f"{fl}_tip",
                (0, -sign * FINGERTIP_INWARD, FINGERTIP_Z),
                (0, 0, 0),
            )
        )
        out.append(link(f"{fl}_tip"))
    # TCP between the fingertips (they stay symmetric about the base's z axis: mimic fingers).
    out.append(
        joint(
            f"{g}_tcp_joint",
            "fixed",
            f"{g}_base",
            f"{g}_tcp",
            (0, 0, FINGER_JOINT_Z + FINGERTIP_Z),
            (0, 0, 0),
        )
    )
    out.append(link(f"{g}_tcp"))
    return out


def scene() -> list[str]:
    """World, table, body and the Kinect mount."""
    out = [link("world")]
    tx, ty, tz = TABLE_SIZE
    out.append(joint("table_joint", "fixed", "world", "table", (TABLE_CENTER_X, 0, TABLE_HEIGHT), (0, 0, 0)))
    out.append(
        link(
            "table",
            20.0,
            (0, 0, -tz / 2),
            TABLE_SIZE,
            [("box", TABLE_SIZE, (0, 0, -tz / 2), (0, 0, 0))],
            "table_wood",
        )
    )
    out.append(
        joint("yumi_base_link_joint", "fixed", "world", "yumi_base_link", (0, 0, TABLE_HEIGHT), (0, 0, 0))
    )
    out.append(link("yumi_base_link"))
    out.append(joint("yumi_base_link_to_body", "fixed", "yumi_base_link", "yumi_body", (0, 0, 0), (0, 0, 0)))
    body = [("box", size, centre, (0, 0, 0)) for size, centre in BODY_BOXES.values()]
    out.append(link("yumi_body", BODY_MASS, (-0.05, 0, 0.2), (0.36, 0.46, 0.5), body, "yumi_grey"))
    # Kinect post from the top of the head to the sensor, then the sensor.
    post_len = KINECT_XYZ[2] - KINECT_POST_BOTTOM_Z - KINECT_BOX[2] / 2
    post_mid = (KINECT_MOUNT_XY[0], KINECT_MOUNT_XY[1], KINECT_POST_BOTTOM_Z + post_len / 2)
    post = [("cylinder", (KINECT_POST_RADIUS, post_len), post_mid, (0, 0, 0))]
    out.append(joint("kinect_mount_joint", "fixed", "yumi_body", "kinect_mount", (0, 0, 0), (0, 0, 0)))
    out.append(link("kinect_mount", 0.5, post_mid, (0.04, 0.04, post_len), post, "mount_black"))
    out.append(
        joint("kinect_joint", "fixed", "kinect_mount", "kinect_link", KINECT_XYZ, (0, KINECT_PITCH, 0))
    )
    out.append(
        link(
            "kinect_link",
            KINECT_MASS,
            (0, 0, 0),
            KINECT_BOX,
            [("box", KINECT_BOX, (0, 0, 0), (0, 0, 0))],
            "mount_black",
        )
    )
    out.append(
        joint(
            "kinect_depth_joint", "fixed", "kinect_link", "kinect_depth_frame", KINECT_DEPTH_OFFSET, (0, 0, 0)
        )
    )
    out.append(link("kinect_depth_frame"))
    out.append(
        joint(
            "kinect_depth_optical_joint",
            "fixed",
            "kinect_depth_frame",
            "kinect_depth_optical_frame",
            (0, 0, 0),
            OPTICAL_RPY,
        )
    )
    out.append(link("kinect_depth_optical_frame"))
    return out


MATERIALS = {
    "yumi_grey": "0.85 0.85 0.85 1",
    "gripper_grey": "0.6 0.6 0.6 1",
    "finger_black": "0.15 0.15 0.15 1",
    "table_wood": "0.75 0.6 0.4 1",
    "mount_black": "0.1 0.1 0.1 1",
}


def generate() -> str:
    """The whole URDF as text."""
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by robots/yumi/scripts/generate_urdf.py; do not edit by hand. -->",
        '<robot name="yumi">',
    ]
    lines += [f'  <material name="{n}"><color rgba="{c}"/></material>' for n, c in MATERIALS.items()]
    lines += scene()
    lines += arm("r")
    lines += arm("l")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def main() -> None:
    """Write (or print) the URDF."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stdout", action="store_true", help="print instead of writing the file")
    args = parser.parse_args()
    text = generate()
    if args.stdout:
        print(text, end="")
        return
    path = Path(__file__).resolve().parent.parent / "urdf" / "yumi.urdf"
    path.write_text(text)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()

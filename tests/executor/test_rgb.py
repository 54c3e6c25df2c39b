"""The Kinect colour image (dmg_executor.rgb): camera numbers, tag placement and the rendered tag's pose.

The scene: the YuMi at sim.HOLD_ARMS holding the gelatin box stand-in (89 x 73 x 30 mm) across its
30 mm in the right gripper at sim.hold_pose(); the box's 89 mm side runs along the approach (z of
H) with its centre 30 mm beyond the fingertips, so its top face (73 x 89 mm, normal +y of H = world
up) is free of the pads beside them and faces the colour camera 1.3 m away. The camera is the
Kinect's colour camera at full resolution (1920 x 1080, fx = fy = 1060 px).
"""

import numpy as np
import open3d as o3d
import pytest
from tag_scene import H_T_MESH, SIZE, make_scene

from dmg_executor.rgb import (
    color_camera,
    depth_T_color,
    place_tag,
    render_rgb,
    robot_occluders,
    scaled,
)
from dmg_executor.tag import Tag, TagError, detect_tags, tag_corners
from dmg_perception.camera import Camera
from dmg_perception.shapes import pose, ycb_shape


@pytest.fixture(scope="module")
def scene():
    return make_scene()


def render(scene, tag, H_T_mesh=H_T_MESH, seed=0, **kw):
    objects = [(scene["mesh"], scene["world_T_H"] @ H_T_mesh, tag)]
    rng = np.random.default_rng(seed)
    return render_rgb(
        scene["camera"], np.linalg.inv(scene["world_T_cam"]), scene["shapes"], objects, rng=rng, **kw
    )


def angle_deg(R1, R2):
    return float(np.degrees(np.arccos(np.clip((np.trace(R1.T @ R2) - 1) / 2, -1, 1))))


def test_color_camera_is_the_kinect_v2_colour_camera_and_depth_keys_still_load():
    cam = color_camera()
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (
        1920,
        1080,
        1060.0,
        1060.0,
        959.5,
        539.5,
    )
    depth = Camera.from_yaml()  # the depth camera's keys are untouched by the colour section
    assert (depth.width, depth.height, depth.fx, depth.cx) == (512, 424, 365.0, 256.0)
    half = color_camera(scale=0.5)
    assert (half.width, half.height, half.fx, half.cx, half.cy) == (960, 540, 530.0, 479.5, 269.5)
    # 5.2 cm along the housing: +x of the depth optical frame, same orientation
    assert depth_T_color() == pytest.approx(pose((0.052, 0.0, 0.0)))
    with pytest.raises(TagError, match="scale"):
        scaled(cam, 0.0)


def test_place_tag_puts_the_tag_on_the_top_face_facing_the_camera(scene):
    T = scene["mesh_T_tag"]
    assert T[:3, 2] == pytest.approx([0.0, 0.0, 1.0])  # the box's +z face (world up here)
    assert T[:3, 3] == pytest.approx([0.0, 0.0, 0.015])  # at its centre
    half = Tag(0, SIZE).outer_size / 2  # 18.75 mm with the white border
    assert np.all(np.abs(T[:2, 3]) + half <= [0.0892 / 2, 0.0731 / 2])
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_place_tag_avoids_an_occluder_and_refuses_when_nothing_fits(scene):
    mesh = scene["mesh"]
    # a pad lying on the top face at x < -3 mm; the tag (41.5 mm with border and margin) fits only
    # in the 47.6 mm beside it
    pad = o3d.geometry.TriangleMesh.create_box(0.043, 0.08, 0.005).translate((-0.046, -0.04, 0.015))
    T = place_tag(mesh, (0, 0, 1), SIZE, occluders=[pad])
    assert T[:3, 2] == pytest.approx([0.0, 0.0, 1.0])
    assert T[0, 3] >= -0.003 + (Tag(0, SIZE).outer_size / 2 + 0.002) - 1e-6
    with pytest.raises(TagError, match="room for a 80.0 mm tag"):
        place_tag(mesh, (0, 0, 1), 0.08)


def test_place_tag_sees_the_robot_in_the_way(scene):
    """The hammer held by its handle, head 0.2 m beyond the fingertips: right under the waiting pusher."""
    R = H_T_MESH[:3, :3]
    H_T_hammer = pose(-R @ np.array([-0.05, 0.0, 0.0]), R)  # handle at x = -5 cm in the tcp
    world_T_mesh = scene["world_T_H"] @ H_T_hammer
    mesh = ycb_shape("hammer").mesh()
    camera_in_mesh = np.linalg.solve(world_T_mesh, np.r_[scene["world_T_cam"][:3, 3], 1.0])[:3]
    T = place_tag(mesh, camera_in_mesh, 0.02, margin=0.001)  # the head's top face (30 x 129 mm)
    assert T[:3, 2] == pytest.approx([0.0, 0.0, 1.0]) and T[0, 3] > 0.13
    occluders = robot_occluders(scene["shapes"], world_T_mesh)
    with pytest.raises(TagError, match="no flat face"):
        place_tag(
            mesh, camera_in_mesh, 0.02, margin=0.001, occluders=occluders, camera_in_mesh=camera_in_mesh
        )
    # the box, held as in the other tests, is in plain view: the same spot with the robot as occluder
    box_in_world = scene["world_T_H"] @ H_T_MESH
    cam = np.linalg.solve(box_in_world, np.r_[scene["world_T_cam"][:3, 3], 1.0])[:3]
    T = place_tag(
        scene["mesh"], cam, SIZE, occluders=robot_occluders(scene["shapes"], box_in_world), camera_in_mesh=cam
    )
    np.testing.assert_allclose(T, scene["mesh_T_tag"], atol=1e-12)


def test_rendered_image_is_rgb_uint8_and_seeded(scene):
    tag = Tag(0, SIZE, scene["mesh_T_tag"])
    a, b = render(scene, tag, seed=3), render(scene, tag, seed=3)
    assert a.shape == (1080, 1920, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, render(scene, tag, seed=4))
    # the object is red (RGB order): at the tag's centre's neighbourhood on the box, red dominates
    uv = scene["camera"].project(
        (np.linalg.inv(scene["world_T_cam"]) @ scene["world_T_H"] @ H_T_MESH @ pose((0.0, -0.03, 0.015)))[
            None, :3, 3
        ]
    )[0]
    r, g, bl = a[int(round(uv[1])), int(round(uv[0]))].astype(int)
    assert r > g + 60 and r > bl + 60


def test_rendered_tag_is_detected_with_its_id(scene):
    image = render(scene, Tag(17, SIZE, scene["mesh_T_tag"]))
    assert [d.id for d in detect_tags(image, scene["camera"], size=SIZE)] == [17]


def test_tag_pose_from_the_image_matches_the_true_pose(scene):
    """At 1.3 m, within 2 mm and 1 deg (the detector's corners within 0.1 px of the truth).

    Measured over 20 random poses in the grip (+-5 mm, +-5 deg, noise 2 grey levels): p50 0.18 mm /
    0.08 deg, max 0.68 mm / 0.37 deg.
    """
    tag = Tag(0, SIZE, scene["mesh_T_tag"])
    cam = scene["camera"]
    camera_T_tag = np.linalg.inv(scene["world_T_cam"]) @ scene["world_T_H"] @ H_T_MESH @ tag.mesh_T_tag
    assert 1.2 < np.linalg.norm(camera_T_tag[:3, 3]) < 1.4
    (det,) = detect_tags(render(scene, tag), cam, size=SIZE)
    truth = cam.project(tag_corners(SIZE) @ camera_T_tag[:3, :3].T + camera_T_tag[:3, 3])
    assert np.abs(det.corners - truth).max() < 0.1
    assert np.linalg.norm(det.camera_T_tag[:3, 3] - camera_T_tag[:3, 3]) < 0.002
    assert angle_deg(det.camera_T_tag[:3, :3], camera_T_tag[:3, :3]) < 1.0
    assert det.reprojection_error < 0.1

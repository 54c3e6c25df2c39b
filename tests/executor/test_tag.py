"""The tag in the loop (dmg_executor.tag): corner order, ids, a tag out of view, and the measured grasp.

Rendered scenes: the YuMi at sim.HOLD_ARMS holds the gelatin box stand-in across its 30 mm in the
right gripper (the scene of test_rgb.py: the tag, 30 mm, on the box's top face, 1.3 m from the
Kinect's colour camera at 1920 x 1080). The motions in the grip are the holding fingers' freedoms
(world.planar_motion: a turn about H's y axis, a move in H's x-z plane).
"""

import cv2
import numpy as np
import pytest
from tag_scene import H_T_MESH, OPENING, SIZE, make_scene

from dmg_executor.exceptions import ExecutorError, TagNotVisible
from dmg_executor.rgb import place_tag, render_rgb
from dmg_executor.tag import (
    Tag,
    TagError,
    anchor,
    detect_tags,
    find_tag,
    grasp_from_corners,
    grasp_from_tag,
    refine_edges,
    refine_photometric,
    tag_corners,
    tag_pose,
)
from dmg_executor.world import grasp_in_object_frame, planar_motion
from dmg_perception.shapes import pose
from dmg_planner.geometry import axis_angle_matrix


@pytest.fixture(scope="module")
def scene():
    return make_scene()


def render(scene, tag_id=0, H_T_mesh=H_T_MESH, seed=0, blur=0.0):
    tag = Tag(tag_id, SIZE, scene["mesh_T_tag"])
    objects = [(scene["mesh"], scene["world_T_H"] @ H_T_mesh, tag)]
    rng = np.random.default_rng(seed)
    return render_rgb(
        scene["camera"], np.linalg.inv(scene["world_T_cam"]), scene["shapes"], objects, rng=rng, blur=blur
    )


def true_camera_T_tag(scene, H_T_mesh=H_T_MESH):
    """The rendered tag's pose in the camera (the scene's truth)."""
    return np.linalg.inv(scene["world_T_cam"]) @ scene["world_T_H"] @ H_T_mesh @ scene["mesh_T_tag"]


def angle_deg(q1, q2):
    return float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(q1, q2)))))))


class Pinhole:  # the intrinsics detect_tags needs, without a Camera
    fx, fy, cx, cy = 1000.0, 1000.0, 640.0, 360.0


def test_corner_order_is_opencvs_square_convention():
    """Corners 0..3 are the tag's (-+), (++), (+-), (--) corners: clockwise in the image from its top-left."""
    c = tag_corners(0.04)
    assert c.tolist() == [[-0.02, 0.02, 0.0], [0.02, 0.02, 0.0], [0.02, -0.02, 0.0], [-0.02, -0.02, 0.0]]
    # a tag 0.5 m in front, facing the camera (z towards it: turned by pi about x), upright in the image
    camera_T_tag = pose((0.01, -0.02, 0.5), axis_angle_matrix(np.array([1.0, 0.0, 0.0]), np.pi))
    P = c @ camera_T_tag[:3, :3].T + camera_T_tag[:3, 3]
    uv = np.c_[1000 * P[:, 0] / P[:, 2] + 640, 1000 * P[:, 1] / P[:, 2] + 360]
    assert uv[0, 0] < uv[1, 0] and uv[0, 1] < uv[3, 1]  # 0 top-left, 1 to its right, 3 below it
    T, err = tag_pose(uv, Pinhole(), 0.04)
    np.testing.assert_allclose(T, camera_T_tag, atol=1e-9)
    assert err < 1e-6


def test_detected_corners_follow_the_printed_tag(scene):
    """The detector's corner 0 is the printed top-left corner (the tag frame's -x, +y)."""
    cam = scene["camera"]
    camera_T_tag = np.linalg.inv(scene["world_T_cam"]) @ scene["world_T_H"] @ H_T_MESH @ scene["mesh_T_tag"]
    truth = cam.project(tag_corners(SIZE) @ camera_T_tag[:3, :3].T + camera_T_tag[:3, 3])
    image = render(scene)
    det = find_tag(image, cam, 0, size=SIZE)
    assert np.abs(det.corners - truth).max() < 0.1  # [px]
    rough = detect_tags(image, cam, size=SIZE, refine="none")[0].corners  # OpenCV's quad: ~0.5 px off
    refined = refine_edges(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), rough, 8)
    assert np.abs(refined - truth).max() < np.abs(rough - truth).max() / 3


@pytest.mark.parametrize("motion", [(0.0, 0.0, 0.0), (0.004, -0.003, 4.0), (-0.002, 0.004, -3.0)])
def test_a_blurred_tag_is_posed_within_a_millimetre_and_half_a_degree(scene, motion):
    """With 1 px of Gaussian blur and noise the pose from the photometric corners (refine_photometric:
    the tag's bitmap fitted to the grey levels) is within 1 mm and 0.5 degrees of the truth, and the
    fitted blur is the one rendered. Planted bug caught: the edge profiles alone (refine="edges",
    3 to 4 mm off in depth here, and one of these poses flipped by IPPE's ambiguity)."""
    cam, vx, vz, deg = scene["camera"], *motion
    H_T_mesh = planar_motion(vx, vz, np.radians(deg)) @ H_T_MESH
    image = render(scene, H_T_mesh=H_T_mesh, seed=3, blur=1.0)
    truth = true_camera_T_tag(scene, H_T_mesh)
    T = find_tag(image, cam, 0, size=SIZE, refine="photometric").camera_T_tag
    assert 1000 * np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 1.0  # [mm]
    dR = T[:3, :3].T @ truth[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.5
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    start = detect_tags(image, cam, size=SIZE, refine="edges")[0].corners
    _, blur = refine_photometric(gray, start, Tag(0, SIZE).bitmap())
    assert abs(blur - 1.0) < 0.1  # [px]


def test_a_tag_blurred_by_one_and_a_half_pixels_is_found_in_a_sharpened_look(scene):
    """Under 1.5 px of blur OpenCV's decoder misses the bits of the 25 px tag; detect_tags looks
    again in an unsharp-masked image and poses it within a millimetre (corners fitted on the image
    as it came). Planted bug caught: no second look (no tag found)."""
    H_T_mesh = planar_motion(0.002, 0.002, 0.04) @ H_T_MESH
    image = render(scene, H_T_mesh=H_T_mesh, seed=2, blur=1.5)
    truth = true_camera_T_tag(scene, H_T_mesh)
    T = find_tag(image, scene["camera"], 0, size=SIZE, refine="photometric").camera_T_tag
    assert 1000 * np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 1.0  # [mm]


def test_the_photometric_fit_gives_up_rather_than_wander():
    """A patch with no tag in it (uniform grey), or four corners at one point, leave the starting
    corners as they were, blur NaN. Planted bug caught: the singular homography's LinAlgError."""
    gray = np.full((120, 120), 128, np.uint8)
    start = np.array([[40.0, 40.0], [80.0, 40.0], [80.0, 80.0], [40.0, 80.0]])
    corners, blur = refine_photometric(gray, start, Tag(0, SIZE).bitmap())
    np.testing.assert_array_equal(corners, start)
    assert np.isnan(blur)
    point = np.full((4, 2), 50.0)  # no homography maps the tag's square onto it
    corners, blur = refine_photometric(gray, point, Tag(0, SIZE).bitmap())
    np.testing.assert_array_equal(corners, point)
    assert np.isnan(blur)


def test_a_small_tag_far_away_is_found(scene):
    """A 16 mm tag at 1.3 m, 13 px a side in the 1920 x 1080 image, is detected where it is printed
    (the demo's 20 mm tag on the hammer's head turned away from the camera is that small). Planted bug
    caught: OpenCV's default minimum (a perimeter of 3 % of the image's width, 14.4 px a side)."""
    size, cam = 0.016, scene["camera"]
    toward = np.linalg.solve(scene["world_T_H"] @ H_T_MESH, np.r_[scene["world_T_cam"][:3, 3], 1.0])[:3]
    tag = Tag(0, size, place_tag(scene["mesh"], toward, size))
    objects = [(scene["mesh"], scene["world_T_H"] @ H_T_MESH, tag)]
    image = render_rgb(
        cam, np.linalg.inv(scene["world_T_cam"]), scene["shapes"], objects, rng=np.random.default_rng(0)
    )
    camera_T_tag = np.linalg.inv(scene["world_T_cam"]) @ scene["world_T_H"] @ H_T_MESH @ tag.mesh_T_tag
    truth = cam.project(tag_corners(size) @ camera_T_tag[:3, :3].T + camera_T_tag[:3, 3])
    det = find_tag(image, cam, 0, size=size)
    assert np.linalg.norm(det.corners[0] - det.corners[1]) < 14.4  # [px] below OpenCV's default
    assert np.abs(det.corners - truth).max() < 0.5  # [px]


def test_a_wrong_id_is_ignored(scene):
    image = render(scene, tag_id=5)
    cam = scene["camera"]
    assert detect_tags(image, cam, size=SIZE, ids=[0]) == []
    assert [d.id for d in detect_tags(image, cam, size=SIZE, ids=[0, 5])] == [5]
    with pytest.raises(TagNotVisible, match="tag 36h11:0 not visible.*saw only 5") as e:
        find_tag(image, cam, 0, size=SIZE)
    assert e.value.seen == (5,) and isinstance(e.value, ExecutorError)


def test_a_tag_turned_away_raises_tag_not_visible(scene):
    # the box turned by pi about H's z axis (the approach): its tag faces the floor
    turned = pose(R=axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.pi)) @ H_T_MESH
    image = render(scene, H_T_mesh=turned)
    assert detect_tags(image, scene["camera"], size=SIZE) == []
    with pytest.raises(TagNotVisible, match="no tag of that family seen"):
        find_tag(image, scene["camera"], 0, size=SIZE)


def test_grasp_from_tag_at_the_anchor_is_the_initial_grasp():
    camera_T_tag = pose(
        (0.02, -0.2, 1.3), axis_angle_matrix(np.array([1.0, 0.2, 0.0]) / np.hypot(1, 0.2), 3.0)
    )
    world_T_cam = pose((-0.1, 0.05, 2.2), axis_angle_matrix(np.array([0.0, 1.0, 0.0]), 2.0))
    world_T_H0 = pose((0.4, -0.1, 1.0), axis_angle_matrix(np.array([0.0, 0.0, 1.0]), 0.7))
    H0_T_tag = anchor(camera_T_tag, world_T_cam, world_T_H0)
    assert world_T_H0 @ H0_T_tag == pytest.approx(world_T_cam @ camera_T_tag)
    G = grasp_from_tag(camera_T_tag, world_T_cam, world_T_H0, H0_T_tag, 0.04)
    assert G.g1 == pytest.approx([0.0, -0.02, 0.0], abs=1e-12) and G.g2 == pytest.approx(
        [0.0, 0.02, 0.0], abs=1e-12
    )
    assert abs(G.q_wxyz[0]) == pytest.approx(1.0)
    # the holding arm moved (world_T_H changed) and the object with it: still the initial grasp
    world_T_H = pose((0.3, 0.0, 1.1)) @ world_T_H0
    G = grasp_from_tag(
        np.linalg.solve(world_T_cam, world_T_H @ H0_T_tag), world_T_cam, world_T_H, H0_T_tag, 0.04
    )
    assert G.g1 == pytest.approx([0.0, -0.02, 0.0], abs=1e-9)
    with pytest.raises(ExecutorError, match="H0_T_tag"):
        grasp_from_tag(camera_T_tag, world_T_cam, world_T_H0, np.zeros((4, 4)), 0.04)


@pytest.fixture(scope="module")
def H0_T_tag(scene):
    """The anchor, from the image at the initial grasp."""
    det = find_tag(render(scene), scene["camera"], 0, size=SIZE)
    return anchor(det.camera_T_tag, scene["world_T_cam"], scene["world_T_H"])


MOTIONS = [(0.005, 0.0, 0.0), (0.0, -0.005, 0.0), (0.0, 0.0, 5.0), (-0.004, 0.003, -5.0)]  # [m, m, deg]


@pytest.mark.parametrize("motion", MOTIONS)
def test_grasp_from_tag_measures_a_small_change_in_the_grip(scene, H0_T_tag, motion):
    """A 5 mm / 5 deg change of the box in the holding gripper, measured within 1.5 mm / 1.5 deg."""
    H_T_mesh = planar_motion(motion[0], motion[1], np.radians(motion[2])) @ H_T_MESH
    truth = grasp_in_object_frame(H_T_MESH, H_T_mesh, OPENING)
    initial = grasp_in_object_frame(H_T_MESH, H_T_MESH, OPENING)
    assert np.linalg.norm(truth.g1 - initial.g1) > 0.004 or angle_deg(truth.q_wxyz, initial.q_wxyz) > 4.9
    det = find_tag(render(scene, H_T_mesh=H_T_mesh, seed=1), scene["camera"], 0, size=SIZE)
    for planar in (False, True):
        G = grasp_from_tag(
            det.camera_T_tag, scene["world_T_cam"], scene["world_T_H"], H0_T_tag, OPENING, planar
        )
        assert np.linalg.norm(G.g1 - truth.g1) < 0.0015 and np.linalg.norm(G.g2 - truth.g2) < 0.0015, planar
        assert angle_deg(G.q_wxyz, truth.q_wxyz) < 1.5, planar
    G, rms = grasp_from_corners(
        det, scene["camera"], scene["world_T_cam"], scene["world_T_H"], H0_T_tag, OPENING
    )
    assert np.linalg.norm(G.g1 - truth.g1) < 0.001 and np.linalg.norm(G.g2 - truth.g2) < 0.001
    assert angle_deg(G.q_wxyz, truth.q_wxyz) < 1.0 and rms < 0.5


def test_the_corner_fit_ignores_a_flipped_tag_pose(scene, H0_T_tag):
    """A small tag's 6-DoF pose can flip its tilt (IPPE's two-fold ambiguity) while its corners are
    right: the grasp fitted to the corners in the grip's freedoms is unmoved, the pose's own planar
    part is centimetres off. (Catches a fit that starts only from the pose, or returns it.)"""
    motion = (0.004, 0.0, 3.0)
    H_T_mesh = planar_motion(motion[0], motion[1], np.radians(motion[2])) @ H_T_MESH
    truth = grasp_in_object_frame(H_T_MESH, H_T_mesh, OPENING)
    det = find_tag(render(scene, H_T_mesh=H_T_mesh, seed=2), scene["camera"], 0, size=SIZE)
    flipped = det.camera_T_tag.copy()  # tilted 40 degrees about the tag's own x axis
    flipped[:3, :3] = flipped[:3, :3] @ axis_angle_matrix(np.array([1.0, 0.0, 0.0]), np.radians(40.0))
    det.camera_T_tag = flipped
    args = (scene["world_T_cam"], scene["world_T_H"], H0_T_tag, OPENING)
    posed = grasp_from_tag(flipped, *args, planar=True)
    assert np.linalg.norm(posed.g1 - truth.g1) > 0.005  # the pose alone is far off
    G, rms = grasp_from_corners(det, scene["camera"], *args)
    assert np.linalg.norm(G.g1 - truth.g1) < 0.001 and angle_deg(G.q_wxyz, truth.q_wxyz) < 1.0
    assert rms < 0.5


def test_the_corner_fit_says_how_badly_corners_fit_the_grip():
    """Corners no planar motion of the anchored tag explains (the tag moved out of the grip's plane)
    leave a large RMS residual, for the loop to see; corners of a known motion fit to zero."""
    from dmg_executor.tag import TagDetection

    camera = Pinhole()
    world_T_cam = pose((0.0, 0.0, 0.0))
    world_T_H = pose((0.0, 0.0, 1.0))
    H0_T_tag = pose((0.05, 0.0, 0.0))  # the tag 5 cm along H's x, facing the camera (-z)
    H0_T_tag[:3, :3] = axis_angle_matrix(np.array([1.0, 0.0, 0.0]), np.pi)
    K = np.array([[1000.0, 0, 640.0], [0, 1000.0, 360.0], [0, 0, 1]])

    def corners(camera_T_tag):
        C = camera_T_tag[:3, :3] @ tag_corners(SIZE).T + camera_T_tag[:3, 3:4]
        return (K[:2, :2] @ (C[:2] / C[2])).T + K[:2, 2]

    moved = planar_motion(0.003, 0.002, np.radians(4.0))  # O_T_H
    camera_T_tag = np.linalg.solve(world_T_cam, world_T_H @ np.linalg.solve(moved, H0_T_tag))
    det = TagDetection(0, corners(camera_T_tag), camera_T_tag, 0.0, size=SIZE)
    G, rms = grasp_from_corners(det, camera, world_T_cam, world_T_H, H0_T_tag, 0.03)
    truth = grasp_in_object_frame(moved, np.eye(4), 0.03)
    assert np.linalg.norm(G.g1 - truth.g1) < 1e-6 and rms < 1e-3
    tilted = camera_T_tag @ pose(
        (0.0, 0.0, 0.0), axis_angle_matrix(np.array([1.0, 0.0, 0.0]), 0.6)
    )  # about H x
    det = TagDetection(0, corners(tilted), tilted, 0.0, size=SIZE)
    assert grasp_from_corners(det, camera, world_T_cam, world_T_H, H0_T_tag, 0.03)[1] > 1.0
    bad = corners(camera_T_tag)
    bad[2, 0] = np.nan  # a corrupt detection (a bag's, a caller's): a clear error, not scipy's
    with pytest.raises(ExecutorError, match="finite"):
        grasp_from_corners(
            TagDetection(0, bad, camera_T_tag, 0.0, size=SIZE), camera, world_T_cam, world_T_H, H0_T_tag, 0.03
        )


def test_bad_input_is_refused_with_a_reason():
    image = np.zeros((20, 30, 3), np.uint8)
    with pytest.raises(TagError, match="uint8"):
        detect_tags(image.astype(float), Pinhole())
    with pytest.raises(TagError, match="encoding"):
        detect_tags(image, Pinhole(), encoding="yuv422")
    with pytest.raises(TagError, match="tag size must be positive"):
        detect_tags(image, Pinhole(), size=-0.03)
    with pytest.raises(TagError, match="unknown tag family"):
        detect_tags(image, Pinhole(), family="36h12")
    with pytest.raises(TagError, match="corner refinement"):
        detect_tags(image, Pinhole(), refine="magic")
    with pytest.raises(TagError, match="fx, fy, cx, cy"):
        detect_tags(image, object())
    with pytest.raises(TagError, match="tag id"):
        Tag(587, 0.03)  # 36h11 has 587 tags, 0..586
    assert detect_tags(image, Pinhole()) == []


def test_no_image_says_what_is_missing_not_that_the_tag_is_hidden():
    """executor_node's loop without a colour image (or camera_info) raises TagNotVisible (it runs
    open loop) whose message names what is missing, not a tag turned away. Catches the message
    claiming the tag was looked for."""
    e = TagNotVisible(0, "36h11", no_image="no colour image received on /kinect/rgb/image_raw")
    assert str(e) == "tag 36h11:0 not looked for: no colour image received on /kinect/rgb/image_raw"
    assert "not visible in the image" not in str(e) and e.seen == ()

"""Partial views of a shape as a Kinect sees it: ray cast from a random viewpoint, with sensor noise."""

from __future__ import annotations

import numpy as np

from dmg_perception.camera import Camera, depth_to_points
from dmg_perception.exceptions import CloudError
from dmg_perception.geometry import nn_distances
from dmg_perception.render import kinect_noise, make_scene, render_depth
from dmg_perception.shapes import Shape, random_shape


def look_at(eye: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """world_T_camera of an optical frame (z forward, y down) at `eye` looking at `target`."""
    z = target - eye
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.95 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, :3] = np.c_[x, y, z]
    T[:3, 3] = eye
    return T


def random_direction(rng: np.random.Generator) -> np.ndarray:
    """A unit vector uniform on the sphere."""
    u = rng.normal(size=3)
    return u / np.linalg.norm(u)


def partial_view(
    shape: Shape,
    rng: np.random.Generator,
    camera: Camera | None = None,
    distance: tuple[float, float] = (0.6, 1.1),
    occlude: float = 0.5,
    min_points: int = 30,
    gripper_gap: float = 0.0,
) -> np.ndarray:
    """The noisy points (shape frame) a depth camera sees of `shape` from a random viewpoint.

    With probability `occlude` a finger-sized blob of the view is cut away, as the gripper hides it;
    with probability `gripper_gap` also a 4 to 8 cm slab across the view's main axis, as the fingers
    and the gripper body hide the middle of a held handle (no random numbers are drawn when 0).
    """
    camera = camera or Camera()
    mesh = shape.mesh()
    scene = make_scene([mesh])
    radius = 0.5 * float(np.linalg.norm(mesh.get_max_bound() - mesh.get_min_bound()))
    for _ in range(20):
        d = rng.uniform(*distance)
        world_T_camera = look_at(
            random_direction(rng) * d, rng.normal(scale=0.005, size=3), rng.uniform(0, 2 * np.pi)
        )
        half = int(np.ceil(camera.fx * radius / (d - radius))) + 2
        crop = Camera(
            2 * half, 2 * half, camera.fx, camera.fy, half, half, 0.05, 10.0, camera.noise_a, camera.noise_b
        )
        depth = kinect_noise(render_depth(scene, crop, world_T_camera), crop, rng)
        P, _ = depth_to_points(np.where(np.isfinite(depth), depth, np.nan), crop)
        P = P @ world_T_camera[:3, :3].T + world_T_camera[:3, 3]
        if occlude > 0 and rng.random() < occlude and len(P) > 0:
            centre = P[rng.integers(len(P))]
            P = P[np.linalg.norm(P - centre, axis=1) > rng.uniform(0.01, 0.025)]
        if gripper_gap > 0 and rng.random() < gripper_gap and len(P) > 0:
            centred = P - P.mean(axis=0)
            axis = np.linalg.eigh(centred.T @ centred)[1][:, -1]
            s = centred @ axis
            at, width = rng.uniform(np.percentile(s, 10), np.percentile(s, 90)), rng.uniform(0.04, 0.08)
            P = P[np.abs(s - at) > width / 2]
        if len(P) >= min_points:
            return P
    raise CloudError(f"no view of {shape.family} with {min_points} points in 20 tries")


def held_out_view(
    family: str, rng: np.random.Generator, truth_points: int = 200000
) -> tuple[Shape, np.ndarray, np.ndarray, np.ndarray]:
    """The benchmarks' test case: a random member of `family`, one noisy partial view of it turned
    into a random orientation, `truth_points` samples of its true surface in that orientation, and
    that rotation R (shape frame to Pv's frame): (shape, Pv, truth, R)."""
    from scipy.spatial.transform import Rotation

    shape = random_shape(family, rng)
    truth, _ = shape.sample_surface(truth_points, rng)
    R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    Pv = partial_view(shape, rng) @ R.T
    return shape, Pv, truth @ R.T, R


# The accuracy target: half the paper's 0.78 / 2 / 7.8 %, of the three dimensions largest first
HALF_PAPER = np.array([0.0039, 0.01, 0.039])


def half_paper_target(dims: np.ndarray) -> float:
    """The largest Chamfer distance (m) that meets HALF_PAPER for dimensions `dims` (largest first)."""
    return float(np.min(HALF_PAPER * np.asarray(dims)))


def perfect_hidden_side(
    visible: np.ndarray, n_hidden: int, truth: np.ndarray, gap: float, rng: np.random.Generator
) -> np.ndarray:
    """What a completion with a perfect prior would give, as a diagnostic: the visible side as it is,
    and `n_hidden` samples of the true surface (`truth`) farther than `gap` from it."""
    hidden = truth[nn_distances(truth, visible) > gap]
    pick = rng.choice(len(hidden), min(n_hidden, len(hidden)), replace=False)
    return np.concatenate([visible, hidden[pick]])

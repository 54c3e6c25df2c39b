"""Small geometry helpers: quaternions (w, x, y, z), rotations about an axis, angle frames, errors."""

from __future__ import annotations

import math

import numpy as np

from dmg_planner.exceptions import GraspError

UNIT_TOL = 1e-3


def check_unit_quaternion(q_wxyz) -> np.ndarray:
    """q as a float array; GraspError unless it has 4 finite entries and unit norm (within 1e-3)."""
    q = np.asarray(q_wxyz, dtype=float).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise GraspError(f"quaternion {q_wxyz!r} must be 4 finite numbers (w, x, y, z)")
    if abs(np.linalg.norm(q) - 1.0) > UNIT_TOL:
        raise GraspError(f"quaternion {q.tolist()} is not unit (norm {np.linalg.norm(q):.6f})")
    return q / np.linalg.norm(q)


def quat_to_matrix(q_wxyz) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q_wxyz
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix."""
    m = R
    t = np.trace(m)
    if t > 0:
        s = 2 * np.sqrt(t + 1)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * np.sqrt(1 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def axis_angle_matrix(axis: np.ndarray, angle) -> np.ndarray:
    """Rotation by `angle` (rad, right-hand rule) about the unit `axis` (Rodrigues); an array of
    angles gives one matrix per angle, shape (*angle.shape, 3, 3)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    angle = np.asarray(angle, float)[..., None, None]
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def unit(v: np.ndarray) -> np.ndarray:
    """v scaled to unit length (rows, when 2-D)."""
    v = np.asarray(v, float)
    if v.shape == (3,):  # one vector: the same sum of squares, without numpy's per-call overhead
        x, y, z = v.tolist()
        return v / math.sqrt(x * x + y * y + z * z)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def norm3(v: np.ndarray) -> float:
    """|v| of one vector, as np.linalg.norm(v) computes it (sqrt of v . v), without its overhead."""
    return math.sqrt(v @ v)


def reference_direction(a: np.ndarray) -> np.ndarray:
    """The angle-zero direction r(a) perpendicular to axis a, with r(-a) = r(a).

    The projection of the object frame's z axis (the initial approach), or of its x axis when a is
    within 25 degrees of z. Vectorised over rows of a.
    """
    if np.shape(a) == (3,):  # one axis, as the rows below compute it
        a = np.asarray(a, float)
        r = np.array([1.0, 0.0, 0.0]) - a[0] * a if abs(a[2]) > 0.9 else np.array([0.0, 0.0, 1.0]) - a[2] * a
        return unit(r)[None]
    a = np.atleast_2d(np.asarray(a, float))
    w = np.where(np.abs(a[:, 2:3]) > 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]))
    r = w - np.sum(w * a, axis=1, keepdims=True) * a
    return unit(r)


def cross3(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (much faster than np.cross for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of the rows of two (m, 3) arrays: the same products and differences, without its overhead."""
    (a0, a1, a2), (b0, b1, b2) = np.asarray(a, float).T, np.asarray(b, float).T
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=1)


def angle_about(a: np.ndarray, r: np.ndarray, z: np.ndarray) -> float:
    """Angle [rad, in [0, 2 pi)] of direction z about axis a, measured from r (right-hand rule)."""
    return float(np.arctan2(z @ cross3(a, r), z @ r) % (2 * np.pi))


def wrap_pi(x):
    """Angle(s) wrapped into [-pi, pi)."""
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def err_o_percent(q1_wxyz, q2_wxyz) -> float:
    """Huynh's metric min(|q1-q2|, |q1+q2|) as a share of its maximum sqrt(2), in %."""
    q1, q2 = np.asarray(q1_wxyz, float), np.asarray(q2_wxyz, float)
    return float(min(np.linalg.norm(q1 - q2), np.linalg.norm(q1 + q2)) / np.sqrt(2) * 100)


def err_p(g1, g2, d1, d2) -> float:
    """Mean distance [m] between final (g1, g2) and desired (d1, d2) contact points."""
    return float((np.linalg.norm(np.subtract(g1, d1)) + np.linalg.norm(np.subtract(g2, d2))) / 2)

"""sensor_msgs/PointCloud2 <-> ObjectCloud, on dmg_perception's numpy PointCloud2 helpers.

Fields x y z, optionally normal_x normal_y normal_z and certainty (f); any layout, byte order and
padding the message declares is read; clouds are written with float32 fields.
"""

from __future__ import annotations

import numpy as np

from dmg_perception import cloud_msg
from dmg_perception.exceptions import CloudError as MessageError
from dmg_planner.cloud import ObjectCloud
from dmg_planner.exceptions import CloudError

NORMALS = ("normal_x", "normal_y", "normal_z")


def msg_to_arrays(msg) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(points, normals or None, certainty or None) of a PointCloud2."""
    try:
        cols = cloud_msg.msg_to_columns(msg)
    except MessageError as e:
        raise CloudError(str(e)) from e
    missing = [k for k in ("x", "y", "z") if k not in cols]
    if missing:
        raise CloudError(f"PointCloud2 lacks fields {missing}")
    P = np.stack([cols[k] for k in ("x", "y", "z")], axis=1)
    N = np.stack([cols[k] for k in NORMALS], axis=1) if set(NORMALS) <= set(cols) else None
    return P, N, cols.get("certainty")


def msg_to_cloud(msg) -> ObjectCloud:
    """An ObjectCloud from a PointCloud2 (normals estimated when absent, f = 1 when absent)."""
    return ObjectCloud(*msg_to_arrays(msg))


def arrays_to_msg(points, normals=None, f=None, frame_id: str = "object", stamp=None):
    """A PointCloud2 (float32 fields) from points (N, 3) and optional normals (N, 3) and f (N,)."""
    from sensor_msgs.msg import PointCloud2

    P = np.asarray(points, float)
    N = None if normals is None else np.asarray(normals, float)
    F = None if f is None else np.asarray(f, float)
    return cloud_msg.cloud_to_msg(PointCloud2(), cloud_msg.xyz_columns(P, N, F), frame_id, stamp)

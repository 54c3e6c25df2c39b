"""numpy <-> sensor_msgs/PointCloud2 with fields x y z [normal_x normal_y normal_z] [certainty].

Written with numpy structured dtypes (sensor_msgs_py is not available here). Reading accepts any
field layout, byte order and padding the message declares; writing uses float32 fields.
"""

from __future__ import annotations

import numpy as np

from dmg_planner.cloud import ObjectCloud
from dmg_planner.exceptions import CloudError

_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
FLOAT32 = 7


def msg_to_arrays(msg) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(points, normals or None, certainty or None) of a PointCloud2."""
    n = int(msg.width) * int(msg.height)
    fields = {f.name: f for f in msg.fields}
    missing = [k for k in ("x", "y", "z") if k not in fields]
    if missing:
        raise CloudError(f"PointCloud2 lacks fields {missing}")
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype not in _DTYPES:
            raise CloudError(f"PointCloud2 field {f.name} has unknown datatype {f.datatype}")
        if int(f.count) != 1:
            continue
        names.append(f.name)
        formats.append(order + _DTYPES[f.datatype])
        offsets.append(int(f.offset))
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)}
    )
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    row_step = int(msg.row_step) or int(msg.point_step) * int(msg.width)
    need = row_step * int(msg.height)
    if len(raw) < need or int(msg.point_step) * int(msg.width) > row_step:
        raise CloudError(f"PointCloud2 data holds {len(raw)} bytes, its header says {need}")
    rows = raw[:need].reshape(int(msg.height), row_step)[:, : int(msg.point_step) * int(msg.width)]
    rec = np.ascontiguousarray(rows).view(dtype).reshape(n)

    def stack(keys):
        return np.stack([rec[k].astype(float) for k in keys], axis=1)

    P = stack(("x", "y", "z"))
    N = (
        stack(("normal_x", "normal_y", "normal_z"))
        if {"normal_x", "normal_y", "normal_z"} <= set(names)
        else None
    )
    F = rec["certainty"].astype(float) if "certainty" in names else None
    return P, N, F


def msg_to_cloud(msg) -> ObjectCloud:
    """An ObjectCloud from a PointCloud2 (normals estimated when absent, f = 1 when absent)."""
    P, N, F = msg_to_arrays(msg)
    return ObjectCloud(P, N, F)


def arrays_to_msg(points, normals=None, f=None, frame_id: str = "object", stamp=None):
    """A PointCloud2 (float32 fields) from points (N, 3) and optional normals (N, 3) and f (N,)."""
    from sensor_msgs.msg import PointCloud2, PointField

    P = np.asarray(points, float)
    cols = [("x", P[:, 0]), ("y", P[:, 1]), ("z", P[:, 2])]
    if normals is not None:
        Nn = np.asarray(normals, float)
        cols += [("normal_x", Nn[:, 0]), ("normal_y", Nn[:, 1]), ("normal_z", Nn[:, 2])]
    if f is not None:
        cols.append(("certainty", np.asarray(f, float)))
    rec = np.zeros(len(P), dtype=[(name, "<f4") for name, _ in cols])
    for name, v in cols:
        rec[name] = v
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.height, msg.width = 1, len(P)
    msg.fields = [
        PointField(name=name, offset=4 * i, datatype=FLOAT32, count=1) for i, (name, _) in enumerate(cols)
    ]
    msg.is_bigendian = False
    msg.point_step = 4 * len(cols)
    msg.row_step = msg.point_step * len(P)
    msg.is_dense = bool(np.all(np.isfinite(P)))
    msg.data = rec.tobytes()
    return msg

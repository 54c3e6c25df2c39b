"""PointCloud2 and depth Image <-> numpy, with numpy structured dtypes (sensor_msgs_py is not available).

The message classes are only touched through their attributes, so this module imports no rclpy.
"""

from __future__ import annotations

import numpy as np

from dmg_perception.exceptions import CameraError, CloudError

# sensor_msgs/PointField datatypes
_PF_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
FLOAT32 = 7
PO_FIELDS = ("x", "y", "z", "normal_x", "normal_y", "normal_z", "certainty")


def cloud_to_msg(msg, columns: dict[str, np.ndarray], frame_id: str, stamp=None):
    """Fill a sensor_msgs/PointCloud2 `msg` (an instance) with float32 fields from named (N,) columns."""
    from sensor_msgs.msg import PointField

    names = list(columns)
    n = len(next(iter(columns.values()))) if columns else 0
    dtype = np.dtype([(k, "<f4") for k in names])
    arr = np.empty(n, dtype=dtype)
    for k in names:
        arr[k] = columns[k]
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.height, msg.width = 1, n
    msg.fields = [PointField(name=k, offset=4 * i, datatype=FLOAT32, count=1) for i, k in enumerate(names)]
    msg.is_bigendian = False
    msg.point_step = dtype.itemsize
    msg.row_step = dtype.itemsize * n
    msg.is_dense = bool(n == 0 or np.all([np.isfinite(columns[k]).all() for k in names]))
    msg.data = arr.tobytes()
    return msg


def xyz_columns(
    P: np.ndarray, normals: np.ndarray | None = None, f: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """The columns of a cloud with optional normals and certainty, named as PointCloud2 fields."""
    cols = {"x": P[:, 0], "y": P[:, 1], "z": P[:, 2]}
    if normals is not None:
        cols.update(normal_x=normals[:, 0], normal_y=normals[:, 1], normal_z=normals[:, 2])
    if f is not None:
        cols["certainty"] = f
    return cols


def msg_to_columns(msg) -> dict[str, np.ndarray]:
    """Every single-count field of a PointCloud2 as a float64 (N,) array, N = width * height."""
    n = int(msg.width) * int(msg.height)
    if n == 0:
        return {f.name: np.zeros(0) for f in msg.fields}
    end = ">" if msg.is_bigendian else "<"
    spec = {"names": [], "formats": [], "offsets": [], "itemsize": int(msg.point_step)}
    for f in msg.fields:
        if f.datatype not in _PF_DTYPES:
            raise CloudError(f"PointCloud2 field {f.name!r} has unknown datatype {f.datatype}")
        spec["names"].append(f.name)
        spec["formats"].append(end + _PF_DTYPES[f.datatype] + (f"({f.count},)" if f.count > 1 else ""))
        spec["offsets"].append(int(f.offset))
    try:
        dtype = np.dtype(spec)
    except (ValueError, TypeError) as e:
        raise CloudError(f"PointCloud2 fields do not fit its point_step: {e}") from e
    data = bytes(msg.data)
    row = int(msg.row_step) if msg.row_step else dtype.itemsize * int(msg.width)
    if len(data) < row * (int(msg.height) - 1) + dtype.itemsize * int(msg.width):
        raise CloudError(
            f"PointCloud2 data has {len(data)} bytes, too few for {msg.width} x {msg.height} points"
        )
    rows = [
        np.frombuffer(data, dtype=dtype, count=int(msg.width), offset=r * row) for r in range(int(msg.height))
    ]
    arr = np.concatenate(rows)
    return {k: arr[k].astype(float) for k in spec["names"] if arr[k].ndim == 1}


def msg_to_xyz(msg) -> np.ndarray:
    """The (N, 3) x, y, z of a PointCloud2 (all points, NaN rows included)."""
    cols = msg_to_columns(msg)
    missing = [k for k in "xyz" if k not in cols]
    if missing:
        raise CloudError(f"PointCloud2 has no field {', '.join(missing)}")
    return np.stack([cols["x"], cols["y"], cols["z"]], axis=1)


def image_to_depth(msg) -> tuple[np.ndarray, str]:
    """The raw depth array of a sensor_msgs/Image (16UC1 or 32FC1) and its encoding."""
    enc = msg.encoding
    dtypes = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
    if enc not in dtypes:
        raise CameraError(f"unsupported depth encoding {enc!r}; use 16UC1 (mm) or 32FC1 (m)")
    if msg.width == 0 or msg.height == 0:
        raise CameraError("empty depth image")
    dt = np.dtype((">" if msg.is_bigendian else "<") + dtypes[enc])
    step = int(msg.step) or dt.itemsize * int(msg.width)
    data = bytes(msg.data)
    if step < dt.itemsize * msg.width or len(data) < step * msg.height:
        raise CameraError(
            f"depth image data ({len(data)} bytes, step {step}) too small for {msg.width}x{msg.height}"
        )
    rows = np.frombuffer(data, dtype=np.uint8, count=step * msg.height).reshape(msg.height, step)
    img = rows[:, : dt.itemsize * msg.width].copy().view(dt).reshape(msg.height, msg.width)
    return img.astype(dt.newbyteorder("=")), enc


def fill_image(msg, img: np.ndarray, encoding: str, frame_id: str, stamp=None):
    """Fill a sensor_msgs/Image `msg` with a 2-D array (float32 -> 32FC1, uint16 -> 16UC1, uint8 -> mono8)."""
    img = np.ascontiguousarray(img)
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.height, msg.width = img.shape
    msg.encoding = encoding
    msg.is_bigendian = False
    msg.step = img.dtype.itemsize * img.shape[1]
    msg.data = img.astype(img.dtype.newbyteorder("<")).tobytes()
    return msg

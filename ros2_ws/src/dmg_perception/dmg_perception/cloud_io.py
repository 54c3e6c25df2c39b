"""Reading partial clouds (PLY, PCD, NPY) and writing completed clouds as PLY with normals and certainty."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d

from dmg_perception.exceptions import CloudError

PLY_FIELDS = ("x", "y", "z", "nx", "ny", "nz", "certainty")
_PLY_TYPES = {"float": "f4", "float32": "f4", "double": "f8", "float64": "f8", "uchar": "u1", "uint8": "u1",
              "char": "i1", "int8": "i1", "ushort": "u2", "uint16": "u2", "short": "i2", "int16": "i2",
              "uint": "u4", "uint32": "u4", "int": "i4", "int32": "i4"}  # fmt: skip


def read_cloud(path: str | Path) -> np.ndarray:
    """The (N, 3) points of a .ply, .pcd or .npy file (the first three columns of an .npy array)."""
    path = Path(path)
    if not path.exists():
        raise CloudError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        P = np.load(path, allow_pickle=False)
        if P.ndim != 2 or P.shape[1] < 3:
            raise CloudError(f"{path}: expected an (N, 3) array, got shape {P.shape}")
        return np.asarray(P[:, :3], dtype=float)
    if suffix == ".ply":
        return read_ply(path)[:, :3]
    if suffix == ".pcd":
        return np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=float)
    raise CloudError(f"{path}: unsupported cloud format {suffix!r}; use .ply, .pcd or .npy")


def read_ply(path: str | Path) -> np.ndarray:
    """All vertex properties of an ASCII or binary little-endian PLY file as an (N, K) float array."""
    return np.stack(list(read_ply_columns(path).values()), axis=1)


def read_ply_columns(path: str | Path) -> dict[str, np.ndarray]:
    """The vertex properties of an ASCII or binary little-endian PLY file by name (x, y, z first)."""
    data = Path(path).read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise CloudError(f"{path}: not a PLY file")
    header = data[:end].decode("ascii", "replace").splitlines()
    body = data[data.index(b"\n", end) + 1 :]
    fmt, count, props, in_vertex = None, 0, [], False
    for line in header:
        w = line.split()
        if not w:
            continue
        if w[0] == "format":
            fmt = w[1]
        elif w[0] == "element":
            in_vertex = w[1] == "vertex"
            if in_vertex:
                count = int(w[2])
            elif not props:
                raise CloudError(f"{path}: elements before the vertices are not supported")
        elif w[0] == "property" and in_vertex:
            if w[1] == "list" or w[1] not in _PLY_TYPES:
                raise CloudError(f"{path}: unsupported vertex property {' '.join(w[1:])}")
            props.append((w[2], "<" + _PLY_TYPES[w[1]]))
    names = [n for n, _ in props]
    if names[:3] != ["x", "y", "z"]:
        raise CloudError(f"{path}: the first vertex properties must be x, y, z, got {names[:3]}")
    if fmt == "ascii":
        rows = body.decode("ascii").split("\n")[:count]
        A = np.array([[float(v) for v in r.split()[: len(props)]] for r in rows], dtype=float).reshape(
            count, -1
        )
        return {n: A[:, i] for i, n in enumerate(names)}
    if fmt == "binary_little_endian":
        arr = np.frombuffer(body, dtype=np.dtype(props), count=count)
        return {n: arr[n].astype(float) for n in names}
    raise CloudError(f"{path}: unsupported PLY format {fmt}")


def write_completed_ply(path: str | Path, Po: np.ndarray, normals: np.ndarray, f: np.ndarray) -> None:
    """A binary PLY with x, y, z, nx, ny, nz, certainty (float32) per point."""
    arr = np.empty(len(Po), dtype=[(n, "<f4") for n in PLY_FIELDS])
    for i, n in enumerate("xyz"):
        arr[n] = Po[:, i]
        arr["n" + n] = normals[:, i]
    arr["certainty"] = f
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment dmg completed cloud Po = Pv + Pr (object frame, m)\n"
    )
    header += (
        f"element vertex {len(Po)}\n" + "".join(f"property float {n}\n" for n in PLY_FIELDS) + "end_header\n"
    )
    Path(path).write_bytes(header.encode("ascii") + arr.tobytes())

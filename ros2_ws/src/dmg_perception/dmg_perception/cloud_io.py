"""Reading partial clouds (PLY, PCD, NPY) and writing completed clouds as PLY with normals and certainty."""

from __future__ import annotations

from pathlib import Path

import numpy as np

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
        return _read_npy(path)
    if suffix == ".ply":
        return read_ply(path)[:, :3]
    if suffix == ".pcd":
        import open3d as o3d  # here only: its import takes about a second

        return np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=float)
    raise CloudError(f"{path}: unsupported cloud format {suffix!r}; use .ply, .pcd or .npy")


def _read_npy(path: Path) -> np.ndarray:
    """The first three columns of the (N, >= 3) numeric array of an .npy file."""
    try:
        P = np.load(path, allow_pickle=False)
        if not isinstance(P, np.ndarray) or P.ndim != 2 or P.shape[1] < 3:
            raise CloudError(f"{path}: expected an (N, 3) array, got {getattr(P, 'shape', type(P).__name__)}")
        return np.asarray(P[:, :3], dtype=float)
    except (ValueError, TypeError) as e:  # not an .npy file, pickled objects, strings
        if isinstance(e, CloudError):
            raise
        raise CloudError(f"{path}: not an .npy array of numbers: {e}") from None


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
    newline = data.find(b"\n", end)
    body = data[newline + 1 :] if newline >= 0 else b""
    try:
        fmt, count, props = _parse_header(path, header)
    except IndexError:
        raise CloudError(f"{path}: bad PLY header (a line lacks its values)") from None
    names = [n for n, _ in props]
    if names[:3] != ["x", "y", "z"]:
        raise CloudError(f"{path}: the first vertex properties must be x, y, z, got {names[:3]}")
    if count <= 0:
        raise CloudError(f"{path}: the PLY file has no vertices (element vertex {count})")
    if fmt == "ascii":
        return dict(zip(names, _ascii_columns(path, body, count, len(props)), strict=True))
    if fmt == "binary_little_endian":
        dtype = np.dtype(props)
        if len(body) < count * dtype.itemsize:
            raise CloudError(
                f"{path}: truncated PLY file: {count} vertices of {dtype.itemsize} bytes need "
                f"{count * dtype.itemsize} bytes, the file has {len(body)} after its header"
            )
        arr = np.frombuffer(body, dtype=dtype, count=count)
        return {n: arr[n].astype(float) for n in names}
    raise CloudError(f"{path}: unsupported PLY format {fmt}")


def _parse_header(path, header: list[str]) -> tuple[str | None, int, list[tuple[str, str]]]:
    """(format, vertex count, vertex properties as (name, numpy type)) of a PLY header's lines."""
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
                count = _vertex_count(path, w)
            elif not props:
                raise CloudError(f"{path}: elements before the vertices are not supported")
        elif w[0] == "property" and in_vertex:
            if w[1] == "list" or w[1] not in _PLY_TYPES:
                raise CloudError(f"{path}: unsupported vertex property {' '.join(w[1:])}")
            props.append((w[2], "<" + _PLY_TYPES[w[1]]))
    return fmt, count, props


def _vertex_count(path, words: list[str]) -> int:
    """The count of an `element vertex N` header line; CloudError if N is not a whole number."""
    try:
        return int(words[2])
    except (IndexError, ValueError):
        raise CloudError(f"{path}: bad PLY header line {' '.join(words)!r}") from None


def _ascii_columns(path, body: bytes, count: int, k: int) -> np.ndarray:
    """The k columns of the first `count` rows of an ASCII PLY body; CloudError on a short or bad row."""
    rows = body.decode("ascii", "replace").split("\n")[:count]
    try:
        values = [[float(v) for v in r.split()[:k]] for r in rows]
    except ValueError as e:
        raise CloudError(f"{path}: a vertex row is not {k} numbers: {e}") from None
    short = [i for i, v in enumerate(values) if len(v) < k]
    if len(values) < count or short:
        first = short[0] if short else len(values)
        raise CloudError(f"{path}: truncated PLY file: vertex {first} of {count} has fewer than {k} values")
    return np.array(values, dtype=float).T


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

"""Parametric object families (boxes, cans, hammers, spoons) and the YCB stand-ins built from them.

A Shape is a union of solid primitives, each placed by a transform `shape_T_prim`. Its surface is
sampled analytically (uniform by area, outward normals), points that fall inside another primitive
are dropped, so the samples lie on the outer surface of the union only. All sizes are metres, in the
shape's canonical frame: centred on its bounding box, longest extent along x, then y, then z.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d

from dmg_perception.exceptions import ShapeError

FAMILIES = ("box", "can", "hammer", "spoon")


def _transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def pose(xyz=(0.0, 0.0, 0.0), R: np.ndarray | None = None) -> np.ndarray:
    """A 4x4 homogeneous transform from a translation and an optional rotation matrix."""
    T = np.eye(4)
    T[:3, 3] = xyz
    if R is not None:
        T[:3, :3] = R
    return T


def held_pose(grasp_x: float, roll_deg: float = 0.0, z: float = 0.0) -> np.ndarray:
    """tcp_T_object of an object held at grasp_x along its x axis, turned by roll_deg about that
    axis first, its origin z beyond the tcp along the approach axis (away from the palm)
    (dmg-record-sim's --grasp-x, --roll and --tcp-z; roll 90: a box held across its third side)."""
    return pose((-grasp_x, 0.0, z), _rot_x(np.radians(roll_deg)))


@dataclass
class Box:
    """A solid box of full side lengths `size`, centred at its origin."""

    size: tuple[float, float, float]

    def area(self) -> float:
        x, y, z = self.size
        return 2 * (x * y + y * z + x * z)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        h = np.asarray(self.size) / 2
        face_areas = np.array(
            [self.size[1] * self.size[2], self.size[0] * self.size[2], self.size[0] * self.size[1]]
        )
        face_areas = np.repeat(face_areas, 2)
        faces = rng.choice(6, size=n, p=face_areas / face_areas.sum())
        p = rng.uniform(-h, h, size=(n, 3))
        axis, sign = faces // 2, np.where(faces % 2 == 0, 1.0, -1.0)
        p[np.arange(n), axis] = sign * h[axis]
        nrm = np.zeros((n, 3))
        nrm[np.arange(n), axis] = sign
        return p, nrm

    def contains(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        return np.all(np.abs(p) < np.asarray(self.size) / 2 - margin, axis=1)

    def mesh(self) -> o3d.geometry.TriangleMesh:
        m = o3d.geometry.TriangleMesh.create_box(*self.size)
        return m.translate(-np.asarray(self.size) / 2)


@dataclass
class Cylinder:
    """A solid cylinder of `radius` and `length` along its local z, centred at its origin."""

    radius: float
    length: float

    def area(self) -> float:
        return 2 * np.pi * self.radius * self.length + 2 * np.pi * self.radius**2

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        r, L = self.radius, self.length
        side = rng.random(n) < (2 * np.pi * r * L) / self.area()
        a = rng.uniform(0, 2 * np.pi, n)
        p, nrm = np.zeros((n, 3)), np.zeros((n, 3))
        p[side] = np.c_[r * np.cos(a[side]), r * np.sin(a[side]), rng.uniform(-L / 2, L / 2, side.sum())]
        nrm[side] = np.c_[np.cos(a[side]), np.sin(a[side]), np.zeros(side.sum())]
        cap = ~side
        rho = r * np.sqrt(rng.random(cap.sum()))
        sign = np.where(rng.random(cap.sum()) < 0.5, 1.0, -1.0)
        p[cap] = np.c_[rho * np.cos(a[cap]), rho * np.sin(a[cap]), sign * L / 2]
        nrm[cap] = np.c_[np.zeros(cap.sum()), np.zeros(cap.sum()), sign]
        return p, nrm

    def contains(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        return (np.hypot(p[:, 0], p[:, 1]) < self.radius - margin) & (
            np.abs(p[:, 2]) < self.length / 2 - margin
        )

    def mesh(self) -> o3d.geometry.TriangleMesh:
        return o3d.geometry.TriangleMesh.create_cylinder(self.radius, self.length, resolution=48, split=1)


@dataclass
class Ellipsoid:
    """A solid ellipsoid with semi-axes `radii`, centred at its origin."""

    radii: tuple[float, float, float]

    def area(self) -> float:
        a, b, c = self.radii
        k = 1.6075  # Knud Thomsen's approximation, within about 1 %
        return 4 * np.pi * (((a * b) ** k + (a * c) ** k + (b * c) ** k) / 3) ** (1 / k)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        r = np.asarray(self.radii)
        out_p, out_n, have = [], [], 0
        while have < n:  # map the unit sphere and reject by the local area stretch
            u = rng.normal(size=(2 * n, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            stretch = np.linalg.norm(u / r, axis=1) * np.prod(r)
            keep = rng.random(2 * n) < stretch / (np.prod(r) / r.min())
            p = u[keep] * r
            nrm = p / r**2
            out_p.append(p)
            out_n.append(nrm / np.linalg.norm(nrm, axis=1, keepdims=True))
            have += len(p)
        return np.concatenate(out_p)[:n], np.concatenate(out_n)[:n]

    def contains(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        r = np.asarray(self.radii) - margin
        return np.sum((p / r) ** 2, axis=1) < 1.0

    def mesh(self) -> o3d.geometry.TriangleMesh:
        m = o3d.geometry.TriangleMesh.create_sphere(1.0, resolution=32)
        v = np.asarray(m.vertices) * np.asarray(self.radii)
        m.vertices = o3d.utility.Vector3dVector(v)
        return m


Primitive = Box | Cylinder | Ellipsoid


@dataclass
class Shape:
    """An object: a union of placed primitives, with its family and the parameters that made it."""

    family: str
    params: dict
    parts: list[tuple[Primitive, np.ndarray]] = field(default_factory=list)

    def sample_surface(
        self, n: int, rng: np.random.Generator | int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """n points uniformly on the outer surface, with outward unit normals."""
        if n <= 0:
            raise ShapeError(f"cannot sample {n} points")
        rng = np.random.default_rng(rng)
        areas = np.array([prim.area() for prim, _ in self.parts])
        pts, nrms, have = [], [], 0
        while have < n:
            counts = rng.multinomial(int(1.3 * (n - have)) + 16, areas / areas.sum())
            for i, ((prim, T), k) in enumerate(zip(self.parts, counts, strict=True)):
                if k == 0:
                    continue
                p, nrm = prim.sample(int(k), rng)
                p, nrm = _transform(T, p), nrm @ T[:3, :3].T
                outside = np.ones(len(p), bool)
                for j, (other, To) in enumerate(self.parts):
                    if j != i:
                        local = _transform(np.linalg.inv(To), p)
                        outside &= ~other.contains(local, margin=1e-6)
                pts.append(p[outside])
                nrms.append(nrm[outside])
                have += int(outside.sum())
        p, nrm = np.concatenate(pts), np.concatenate(nrms)
        idx = rng.permutation(len(p))[:n]
        return p[idx], nrm[idx]

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Which of the points p (N, 3) lie inside the solid."""
        inside = np.zeros(len(p), bool)
        for prim, T in self.parts:
            inside |= prim.contains(_transform(np.linalg.inv(T), p))
        return inside

    def mesh(self) -> o3d.geometry.TriangleMesh:
        """A triangle mesh of the union (inner faces kept; fine for ray casting from outside)."""
        out = o3d.geometry.TriangleMesh()
        for prim, T in self.parts:
            out += prim.mesh().transform(T)
        out.compute_vertex_normals()
        return out

    def extent(self) -> np.ndarray:
        """Bounding-box side lengths (x, y, z) of the shape."""
        p, _ = self.sample_surface(4000, rng=0)
        return p.max(axis=0) - p.min(axis=0)


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def make_box(x: float, y: float, z: float) -> Shape:
    """A box with sides x >= y >= z (gelatin box: 0.0892 x 0.0731 x 0.0300)."""
    return Shape("box", dict(x=x, y=y, z=z), [(Box((x, y, z)), pose())])


def make_can(x: float, y: float, z: float, corner: float) -> Shape:
    """A can with a rounded-rectangle section x by z (corner radius `corner`) extruded along y."""
    r = min(corner, min(x, z) / 2 - 1e-4)
    parts: list[tuple[Primitive, np.ndarray]] = [
        (Box((x - 2 * r, y, z)), pose()),
        (Box((x, y, z - 2 * r)), pose()),
    ]
    for sx in (-1, 1):
        for sz in (-1, 1):
            parts.append((Cylinder(r, y), pose((sx * (x / 2 - r), 0, sz * (z / 2 - r)), _rot_x(np.pi / 2))))
    return Shape("can", dict(x=x, y=y, z=z, corner=r), parts)


def make_hammer(
    handle_length: float,
    handle_radius: float,
    head_length: float,
    head_width: float,
    head_height: float,
    round_head: bool = False,
) -> Shape:
    """A hammer: a cylindrical handle along x and a head along y at the +x end (YCB 048 is ~0.334 x 0.129 x 0.034)."""
    L = handle_length
    head: Primitive = (
        Cylinder(head_width / 2, head_length) if round_head else Box((head_width, head_length, head_height))
    )
    head_R = _rot_x(np.pi / 2) if round_head else None
    parts = [
        (Cylinder(handle_radius, L - head_width / 2), pose((-head_width / 4, 0, 0), _rot_y(np.pi / 2))),
        (head, pose((L / 2 - head_width / 2, 0, 0), head_R)),
    ]
    params = dict(
        handle_length=L,
        handle_radius=handle_radius,
        head_length=head_length,
        head_width=head_width,
        head_height=head_height,
        round_head=round_head,
    )
    return Shape("hammer", params, parts)


def make_spoon(
    handle_length: float,
    handle_width: float,
    handle_thickness: float,
    bowl_length: float,
    bowl_width: float,
    bowl_depth: float,
) -> Shape:
    """A spoon: a flat handle along x and an ellipsoidal bowl at the +x end (YCB 031 is ~0.21 long, ~0.04 bowl)."""
    total = handle_length + bowl_length
    bowl_x = total / 2 - bowl_length / 2
    parts: list[tuple[Primitive, np.ndarray]] = [
        (
            Box((handle_length + bowl_length / 4, handle_width, handle_thickness)),
            pose((-total / 2 + (handle_length + bowl_length / 4) / 2, 0, 0)),
        ),
        (Ellipsoid((bowl_length / 2, bowl_width / 2, bowl_depth / 2)), pose((bowl_x, 0, 0))),
    ]
    params = dict(
        handle_length=handle_length,
        handle_width=handle_width,
        handle_thickness=handle_thickness,
        bowl_length=bowl_length,
        bowl_width=bowl_width,
        bowl_depth=bowl_depth,
    )
    return Shape("spoon", params, parts)


_MAKERS = {"box": make_box, "can": make_can, "hammer": make_hammer, "spoon": make_spoon}

# The YCB objects the paper used, as members of the families above (sizes from ../shared/FACTS.md).
YCB = {
    "gelatin_box": ("box", dict(x=0.0892, y=0.0731, z=0.0300)),
    "potted_meat_can": ("can", dict(x=0.1016, y=0.0835, z=0.0576, corner=0.012)),
    "hammer": (
        "hammer",
        dict(
            handle_length=0.334, handle_radius=0.0145, head_length=0.129, head_width=0.030, head_height=0.034
        ),
    ),
    "spoon": (
        "spoon",
        dict(
            handle_length=0.15,
            handle_width=0.013,
            handle_thickness=0.004,
            bowl_length=0.06,
            bowl_width=0.04,
            bowl_depth=0.01,
        ),
    ),
}


def make_shape(family: str, **params) -> Shape:
    """A shape of `family` with the given parameters."""
    if family not in _MAKERS:
        raise ShapeError(f"unknown shape family {family!r}; known: {', '.join(FAMILIES)}")
    try:
        return _MAKERS[family](**params)
    except TypeError as e:
        raise ShapeError(f"bad parameters for {family}: {e}") from e


def ycb_shape(name: str) -> Shape:
    """The project's stand-in for a YCB object: gelatin_box, potted_meat_can, hammer, spoon."""
    if name not in YCB:
        raise ShapeError(f"unknown YCB stand-in {name!r}; known: {', '.join(YCB)}")
    family, params = YCB[name]
    return make_shape(family, **params)


def random_params(family: str, rng: np.random.Generator) -> dict:
    """Parameters of a random member of `family`, varied around the YCB object as real objects vary."""
    u = rng.uniform
    if family == "box":
        x, y, z = sorted([0.0892 * u(0.6, 1.5), 0.0731 * u(0.6, 1.4), 0.0300 * u(0.6, 1.8)], reverse=True)
        return dict(x=x, y=y, z=z)
    if family == "can":
        x, y, z = 0.1016 * u(0.7, 1.3), 0.0835 * u(0.7, 1.3), 0.0576 * u(0.7, 1.2)
        return dict(x=x, y=y, z=z, corner=u(0.15, 0.5) * min(x, z))
    if family == "hammer":
        head_width = u(0.022, 0.038)
        return dict(
            handle_length=u(0.24, 0.36),
            handle_radius=u(0.010, 0.017),
            head_length=u(0.09, 0.14),
            head_width=head_width,
            head_height=u(0.025, 0.038),
            round_head=bool(rng.random() < 0.3),
        )
    if family == "spoon":
        return dict(
            handle_length=u(0.11, 0.17),
            handle_width=u(0.009, 0.016),
            handle_thickness=u(0.003, 0.006),
            bowl_length=u(0.045, 0.075),
            bowl_width=u(0.03, 0.05),
            bowl_depth=u(0.006, 0.014),
        )
    raise ShapeError(f"unknown shape family {family!r}; known: {', '.join(FAMILIES)}")


def random_shape(family: str, rng: np.random.Generator | int | None = None) -> Shape:
    """A random member of `family`."""
    rng = np.random.default_rng(rng)
    return make_shape(family, **random_params(family, rng))


def load_mesh(path: str | Path, scale: float = 0.001) -> o3d.geometry.TriangleMesh:
    """A triangle mesh file (STL, PLY, OBJ), scaled to metres (default: the file is in millimetres)."""
    mesh = o3d.io.read_triangle_mesh(str(path))
    if len(mesh.triangles) == 0:
        raise ShapeError(f"{path}: no triangles read")
    mesh.scale(scale, center=np.zeros(3))
    mesh.compute_triangle_normals()
    return mesh


def sample_mesh(mesh: o3d.geometry.TriangleMesh, n: int, rng: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n points uniformly on a mesh's surface, with its (outward, for a watertight mesh) face normals."""
    o3d.utility.random.seed(int(rng))
    mesh.compute_triangle_normals()
    pcd = mesh.sample_points_uniformly(number_of_points=n, use_triangle_normal=True)
    return np.asarray(pcd.points), np.asarray(pcd.normals)

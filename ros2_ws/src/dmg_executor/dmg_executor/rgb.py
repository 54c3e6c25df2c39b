"""RGB images of the Kinect v2 colour camera, ray cast, with the held object's AprilTag textured on it.

The scene is what `dmg_perception.scene.render_frame` renders for depth: the robot's collision
primitives (`yumi_description.link_shapes`, the table among them) and the held objects' meshes, in
one open3d RaycastingScene in the camera's optical frame, one ray per pixel centre. Each surface
gets a plain colour (robot links grey shades, the table light brown, an object its colour) and
Lambert shading under a light at the camera (ambient + diffuse |n . ray|). An object may carry
AprilTags (`dmg_executor.tag.Tag`, flat squares at mesh_T_tag, z out of the face): every pixel whose
ray hits the object on a tag's plane near its square is re-sampled with `tag_samples` sub-rays (a
Fibonacci lattice over the pixel) intersected with that plane, each looking the tag's bitmap up
(`cv2.aruco`'s, with a one-cell white border around the black square; nearest cell), so the tag's
edges are averaged over the pixel as a camera's pixels average them. (A regular n x n grid would
quantise an edge along a pixel axis to 1/n px, and bias the corners by that much: at 1.3 m a
0.06 px bias is a few mm of tag depth.) Optional Gaussian blur [px] and noise [grey levels] (seeded).

Images are (H, W, 3) uint8 **RGB** (ROS's `rgb8`).

The colour camera (config `kinect.yaml`, section `color`): 1920 x 1080, fx = fy = 1060 px, principal
point at the centre, rectified; its optical frame is the depth optical frame moved 5.2 cm along the
housing (`depth_T_color`). `color_camera(scale=0.5)` gives the 960 x 540 "qHD" image that
iai_kinect2 also publishes (intrinsics halved), 4x cheaper to render; a 3 cm tag at the hold pose
(1.3 m away) is ~25 px wide at full resolution and ~12 px at half, too few for a good pose, so
full resolution is the default. Render time 0.2 to 0.3 s per full frame on 2 shared cores (0.1 s of it
ray casting), 0.05 to 0.07 s at half.
"""

from __future__ import annotations

import dataclasses
import zlib
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import yaml

import yumi_description as yd
from dmg_executor.tag import Tag, TagError
from dmg_executor.world import check_pose
from dmg_perception.camera import Camera
from dmg_perception.primitives import primitive_mesh

__all__ = [
    "color_camera",
    "depth_T_color",
    "place_tag",
    "render_rgb",
    "radiance",
    "with_noise",
    "robot_occluders",
    "scaled",
    "world_T_color",
]

BACKGROUND = (0.12, 0.12, 0.14)  # reflectance of what no ray hits (a dark room)
TABLE_COLOR = (0.72, 0.60, 0.45)
OBJECT_COLOR = (0.80, 0.22, 0.16)  # the paper's red hammer
TAG_BLACK, TAG_WHITE = 0.06, 0.92  # printed ink and paper
AMBIENT = 0.30
LIGHT = 255.0  # grey level of a white surface facing the camera


def _color_section(path=None) -> dict:
    path = Path(path) if path is not None else yd.config_path("kinect")
    data = yaml.safe_load(path.read_text())
    if not isinstance(data, dict) or not isinstance(data.get("color"), dict):
        raise TagError(f"{path} has no 'color' section (the colour camera)")
    return data["color"]


def scaled(camera: Camera, scale: float) -> Camera:
    """The camera with its image resized by `scale` (0.5: 1920 x 1080 -> 960 x 540); pixel centres kept.

    fx, fy scale by `scale`; the principal point maps as (c + 0.5) * scale - 0.5 (pixel centres at
    integer coordinates, OpenCV's convention).
    """
    if not (np.isfinite(scale) and 0 < scale <= 4):
        raise TagError(f"scale must be in (0, 4], got {scale}")
    w, h = round(camera.width * scale), round(camera.height * scale)
    sx, sy = w / camera.width, h / camera.height
    return dataclasses.replace(
        camera,
        width=w,
        height=h,
        fx=camera.fx * sx,
        fy=camera.fy * sy,
        cx=(camera.cx + 0.5) * sx - 0.5,
        cy=(camera.cy + 0.5) * sy - 0.5,
    )


def color_camera(path=None, scale: float = 1.0) -> Camera:
    """The Kinect v2 colour camera (kinect.yaml's `color` section), resized by `scale`.

    Args:
        path: the YAML file (None: yumi_description's kinect.yaml).
        scale: image scale (1: 1920 x 1080; 0.5: 960 x 540).
    """
    section = _color_section(path)
    keys = ("width", "height", "fx", "fy", "cx", "cy")
    missing = [k for k in keys if k not in section]
    if missing:
        raise TagError(f"the colour camera's section lacks {', '.join(missing)}")
    cam = Camera(int(section["width"]), int(section["height"]), *(float(section[k]) for k in keys[2:]))
    return cam if scale == 1.0 else scaled(cam, scale)


def depth_T_color(path=None) -> np.ndarray:
    """The colour camera's optical frame in the depth optical frame (yd.CAMERA_FRAME), 4x4 [m]."""
    xyz = np.asarray(_color_section(path).get("depth_T_color_xyz", (0.0, 0.0, 0.0)), float)
    if xyz.shape != (3,) or not np.isfinite(xyz).all():
        raise TagError(f"depth_T_color_xyz must be 3 finite numbers [m], got {xyz.tolist()}")
    T = np.eye(4)
    T[:3, 3] = xyz
    return T


def world_T_color(model, data, q: np.ndarray, path=None) -> np.ndarray:
    """The colour camera's optical frame in the world at configuration q (yumi_description model), 4x4 [m]."""
    return yd.frame_pose(model, data, q, yd.CAMERA_FRAME) @ depth_T_color(path)


def _link_color(link: str) -> tuple[float, float, float]:
    if link == "table":
        return TABLE_COLOR
    g = 0.35 + 0.45 * (zlib.crc32(link.encode()) % 1000) / 1000.0
    return (g, g, g)


def _add(scene, V: np.ndarray, F: np.ndarray, T: np.ndarray) -> int:
    V = (np.asarray(V) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    return scene.add_triangles(o3d.core.Tensor(V), o3d.core.Tensor(np.asarray(F).astype(np.uint32)))


def _object_entries(objects) -> list[tuple]:
    """(mesh, world_T_mesh, [tags], colour) of each object given as (mesh, pose, tag or tags or None[, rgb])."""
    out = []
    for i, entry in enumerate(objects):
        if len(entry) not in (3, 4):
            raise TagError(
                f"object {i}: give (mesh, world_T_mesh, tag or None[, rgb 0..1]), got {len(entry)} items"
            )
        mesh, T, tags = entry[:3]
        color = entry[3] if len(entry) == 4 else OBJECT_COLOR
        tags = [] if tags is None else [tags] if isinstance(tags, Tag) else list(tags)
        if not all(isinstance(t, Tag) for t in tags):
            raise TagError(f"object {i}: tags must be dmg_executor.tag.Tag, got {tags!r}")
        out.append((mesh, check_pose(T, f"world_T_mesh of object {i}"), tags, np.asarray(color, float)))
    return out


def _build(camera_T_world, robot_shapes, entries):
    """The scene in the camera frame, the albedo of each geometry id, and each object's id."""
    scene = o3d.t.geometry.RaycastingScene()
    albedo, object_ids = {}, []
    for s in robot_shapes:
        gid = _add(scene, *primitive_mesh(s.kind, tuple(s.size)), camera_T_world @ s.world_T_shape)
        albedo[gid] = _link_color(s.link)
    for mesh, world_T_mesh, _, color in entries:
        gid = _add(scene, mesh.vertices, mesh.triangles, camera_T_world @ world_T_mesh)
        albedo[gid] = color
        object_ids.append(gid)
    lut = np.tile(np.asarray(BACKGROUND, np.float32), (max(albedo, default=0) + 2, 1))
    for gid, c in albedo.items():
        lut[gid] = c
    return scene, lut, object_ids


@lru_cache(maxsize=8)
def _subpixel_offsets(n: int) -> tuple[np.ndarray, np.ndarray]:
    """n sub-pixel offsets in [-0.5, 0.5)^2 on a rank-1 lattice with the golden-ratio generator.

    For a Fibonacci n (55, 89, 144) it is the Fibonacci lattice: no two offsets share a row or a
    column, and their projections on any direction are spread evenly.
    """
    k = np.arange(n)
    g = max(1, round(n * 0.6180339887))
    return (k + 0.5) / n - 0.5, ((k * g) % n + 0.5) / n - 0.5


def _tag_albedo(camera: Camera, camera_T_tag: np.ndarray, tag: Tag, pixels: np.ndarray, base, samples: int):
    """Mean reflectance (N, 3) of flat pixel indices over `samples` sub-rays each on the tag's plane."""
    du, dv = _subpixel_offsets(samples)
    u = (pixels % camera.width)[:, None] + du
    v = (pixels // camera.width)[:, None] + dv
    d = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1)
    R, c = camera_T_tag[:3, :3], camera_T_tag[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (R[:, 2] @ c) / (d @ R[:, 2])
    q = (d * t[..., None] - c) @ R  # sub-ray hits in the tag frame
    n, E = tag.cells, tag.outer_size
    col = np.floor((q[..., 0] + E / 2) / E * n).astype(int)
    row = np.floor((E / 2 - q[..., 1]) / E * n).astype(int)
    inside = (col >= 0) & (col < n) & (row >= 0) & (row < n) & (t > 0)
    ink = TAG_BLACK + (TAG_WHITE - TAG_BLACK) * tag.bitmap()[row.clip(0, n - 1), col.clip(0, n - 1)]
    sub = np.where(inside[..., None], ink[..., None], base[:, None, :])
    return sub.mean(axis=1)


def _paint_tags(camera, albedo, d, t, gid, entries, object_ids, camera_T_world, samples):
    """Replace the albedo of pixels on each object's tags by their supersampled texture (in place)."""
    for (_, world_T_mesh, tags, _), oid in zip(entries, object_ids, strict=True):
        on_obj = np.flatnonzero(gid == oid)
        hit_P = d[on_obj].astype(float) * t[on_obj, None]
        for tag in tags:
            camera_T_tag = camera_T_world @ world_T_mesh @ tag.mesh_T_tag
            q = (hit_P - camera_T_tag[:3, 3]) @ camera_T_tag[:3, :3]
            reach = tag.outer_size / 2 + 2.0 * hit_P[:, 2] / camera.fx  # two pixels' footprint
            near = (np.abs(q[:, 2]) < 2e-3) & (np.abs(q[:, :2]) < reach[:, None]).all(axis=1)
            px = on_obj[near]
            for chunk in np.array_split(px, max(1, len(px) * samples // 2_000_000)):
                albedo[chunk] = _tag_albedo(camera, camera_T_tag, tag, chunk, albedo[chunk], samples)


def render_rgb(
    camera: Camera,
    camera_T_world: np.ndarray,
    robot_shapes,
    objects=(),
    rng: np.random.Generator | None = None,
    noise: float = 2.0,
    blur: float = 0.0,
    tag_samples: int = 89,
) -> np.ndarray:
    """An RGB image of the robot, the table and the objects (with their tags) seen by the camera.

    Args:
        camera: the colour camera's intrinsics (color_camera()) [px].
        camera_T_world: the world in the colour camera's optical frame, 4x4 [m].
        robot_shapes: yumi_description.LinkShape list (skip yd.CAMERA_LINKS; the table is one).
        objects: (mesh, world_T_mesh, tag | [tags] | None[, rgb 0..1]) per object; mesh is an
            open3d TriangleMesh in its own frame [m].
        rng: noise generator; None gives a noise-free image.
        noise: standard deviation of the image noise [grey levels] (with rng), one draw per
            pixel shared by its three channels (luminance noise).
        blur: standard deviation of a Gaussian blur [px] (0: none).
        tag_samples: sub-rays per pixel on tags (1: the pixel centre only); the default 89 on a
            Fibonacci lattice resolves an edge's position to ~1/89 px whatever its direction.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    img = radiance(camera, camera_T_world, robot_shapes, objects, blur, tag_samples)
    return with_noise(img, rng, noise)


def radiance(
    camera: Camera,
    camera_T_world: np.ndarray,
    robot_shapes,
    objects=(),
    blur: float = 0.0,
    tag_samples: int = 89,
) -> np.ndarray:
    """render_rgb's image before its noise and rounding: (H, W, 3) float32 grey levels."""
    camera_T_world = check_pose(camera_T_world, "camera_T_world")
    if isinstance(tag_samples, bool) or not isinstance(tag_samples, int) or not 1 <= tag_samples <= 1024:
        raise TagError(f"tag_samples must be an integer in 1..1024, got {tag_samples!r}")
    entries = _object_entries(objects)
    scene, lut, object_ids = _build(camera_T_world, robot_shapes, entries)
    rays, d, unit = _rays(camera)
    hit = scene.cast_rays(rays)
    t = hit["t_hit"].numpy()
    seen = np.isfinite(t)
    gid = np.where(seen, hit["geometry_ids"].numpy(), len(lut) - 1).astype(np.intp)
    albedo = np.take(lut, np.minimum(gid, len(lut) - 1), axis=0)
    _paint_tags(camera, albedo, d, t, gid, entries, object_ids, camera_T_world, tag_samples)
    cos = np.abs(np.einsum("ij,ij->i", hit["primitive_normals"].numpy(), unit))
    shade = np.where(seen, AMBIENT + (1 - AMBIENT) * cos, 1.0).astype(np.float32) * np.float32(LIGHT)
    img = (albedo * shade[:, None]).reshape(camera.height, camera.width, 3)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(blur))
    return img


def with_noise(img: np.ndarray, rng: np.random.Generator | None, noise: float = 2.0) -> np.ndarray:
    """radiance()'s image with render_rgb's luminance noise (none without rng), as uint8 RGB."""
    if rng is not None and noise > 0:
        img = img + np.float32(noise) * rng.standard_normal((*img.shape[:2], 1), dtype=np.float32)
        img += np.float32(0.5)
    else:
        img = img + np.float32(0.5)
    return np.clip(img, 0, 255, out=img).astype(np.uint8)  # (in place: faster on a 1080p image)


@lru_cache(maxsize=4)
def _rays(camera: Camera):
    """The camera's pixel-centre rays (open3d tensor), their directions (z = 1) and unit directions."""
    d = camera.directions.reshape(-1, 3).astype(np.float32)
    return o3d.core.Tensor(np.c_[np.zeros_like(d), d]), d, d / np.linalg.norm(d, axis=1, keepdims=True)


def _planes(V: np.ndarray, F: np.ndarray, toward: np.ndarray, min_cos: float):
    """Groups of coplanar triangles facing `toward` (cos > min_cos), best facing first: (normal, tri idx)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cr = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cr, axis=1)
    ok = area2 > 1e-12
    n = np.zeros_like(cr)
    n[ok] = cr[ok] / area2[ok, None]
    offset = np.einsum("ij,ij->i", n, a)
    score = n @ toward
    todo = [int(i) for i in np.argsort(-score) if ok[i] and score[i] > min_cos]
    groups = []
    while todo:
        i = todo[0]
        same = [j for j in todo if n[j] @ n[i] > 1 - 1e-6 and abs(offset[j] - offset[i]) < 1e-5]
        groups.append((n[i], np.array(same)))
        taken = set(same)
        todo = [j for j in todo if j not in taken]
    return groups


def _in_plane_axes(nrm: np.ndarray) -> np.ndarray:
    """A rotation whose z is nrm and whose x is the mesh axis closest to the plane."""
    ax = np.eye(3)[np.argmin(np.abs(nrm))]
    x = ax - (ax @ nrm) * nrm
    x /= np.linalg.norm(x)
    return np.c_[x, np.cross(nrm, x), nrm]


def _free_square(
    scene, R: np.ndarray, centres: np.ndarray, half: float, toward, camera_in_mesh
) -> np.ndarray:
    """Which candidate centres (N, 3) carry a square of half-edge `half` (axes R) on the outer surface, seen."""
    g = np.linspace(-half, half, 7)
    gx, gy = (a.reshape(-1) for a in np.meshgrid(g, g))
    P = centres[:, None, :] + gx[:, None] * R[:, 0] + gy[:, None] * R[:, 1]  # (N, 49, 3)
    P = P.reshape(-1, 3)
    h, nrm = 0.005, R[:, 2]
    if camera_in_mesh is None:
        view, far = np.broadcast_to(toward, P.shape), np.full(len(P), np.inf)
    else:
        view = camera_in_mesh - P
        far = np.linalg.norm(view, axis=1)
        view = view / far[:, None]
    down = np.c_[P + h * nrm, np.broadcast_to(-nrm, P.shape)]
    up = np.c_[P + 1e-4 * nrm, view]
    t = scene.cast_rays(o3d.core.Tensor(np.r_[down, up].astype(np.float32)))["t_hit"].numpy()
    on_surface = np.abs(t[: len(P)] - h) < 2e-4
    seen = ~(t[len(P) :] < far)
    return (on_surface & seen).reshape(len(centres), -1).all(axis=1)


def robot_occluders(robot_shapes, world_T_mesh: np.ndarray) -> list[o3d.geometry.TriangleMesh]:
    """The robot's primitives (yumi_description.LinkShape) as meshes in an object's mesh frame, for place_tag."""
    mesh_T_world = np.linalg.inv(check_pose(world_T_mesh, "world_T_mesh"))
    out = []
    for s in robot_shapes:
        V, F = primitive_mesh(s.kind, tuple(s.size))
        T = mesh_T_world @ s.world_T_shape
        m = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(V @ T[:3, :3].T + T[:3, 3]),
            o3d.utility.Vector3iVector(F.astype(np.int32)),
        )
        out.append(m)
    return out


def _candidates(P: np.ndarray, R: np.ndarray, half: float) -> np.ndarray:
    """Tag centres (N, 3) on the plane of the face's vertices P (axes R): a grid through the face's
    centroid, half / 5 apart, kept `half` inside the face's bounding rectangle, nearest the centroid first."""
    uv = P @ R[:, :2]
    lo, hi, c = uv.min(axis=0) + half, uv.max(axis=0) - half, P.mean(axis=0) @ R[:, :2]
    if np.any(lo > hi):
        return np.zeros((0, 3))
    step = half / 5
    axes = [
        c[i] + step * np.arange(np.floor((lo[i] - c[i]) / step), np.ceil((hi[i] - c[i]) / step) + 1)
        for i in (0, 1)
    ]
    gu, gv = (a.reshape(-1) for a in np.meshgrid(*axes))
    keep = (gu >= lo[0] - 1e-9) & (gu <= hi[0] + 1e-9) & (gv >= lo[1] - 1e-9) & (gv <= hi[1] + 1e-9)
    gu, gv = gu[keep], gv[keep]
    order = np.argsort(np.hypot(gu - c[0], gv - c[1]), kind="stable")
    return (gu[order, None] * R[:, 0] + gv[order, None] * R[:, 1]) + (P[0] @ R[:, 2]) * R[:, 2]


def place_tag(
    mesh: o3d.geometry.TriangleMesh,
    camera_dir_in_mesh,
    size: float,
    family: str = "36h11",
    occluders=(),
    margin: float = 0.002,
    max_angle_deg: float = 70.0,
    camera_in_mesh=None,
) -> np.ndarray:
    """mesh_T_tag for a tag glued on the flat face of the mesh that best faces the camera.

    The face is the plane of coplanar triangles most squarely facing the camera that has room for
    the printed tag (its white border included, plus `margin`) on the object's outer surface, in
    view (nothing of the mesh or the occluders between it and the camera). The tag goes at the free
    spot nearest the face's centroid, z = the outward normal, x along the mesh axis closest to the face.

    Args:
        mesh: the object's mesh in its own frame [m].
        camera_dir_in_mesh: direction from the object to the camera, mesh frame (any length).
        size: the tag's edge (black square) [m].
        family: the tag family (sets the white border's width).
        occluders: meshes in the mesh frame that may hide parts of it (`robot_occluders`) [m].
        margin: free space kept around the printed tag [m].
        max_angle_deg: largest angle between a face's normal and the camera direction [deg].
        camera_in_mesh: the camera's position in the mesh frame [m]; if given, a spot must be seen
            along its own ray to the camera (parallax past near occluders such as the other arm).

    Raises:
        TagError: no flat face seen by the camera has room for the tag.
    """
    toward = np.asarray(camera_dir_in_mesh, float).reshape(-1)
    if toward.shape != (3,) or not np.isfinite(toward).all() or np.linalg.norm(toward) < 1e-9:
        raise TagError(f"camera_dir_in_mesh must be a non-zero 3-vector, got {camera_dir_in_mesh!r}")
    toward = toward / np.linalg.norm(toward)
    cam = None if camera_in_mesh is None else np.asarray(camera_in_mesh, float).reshape(3)
    half = Tag(0, size, family=family).outer_size / 2 + margin
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.triangles)
    scene = o3d.t.geometry.RaycastingScene()
    for m in (mesh, *occluders):
        _add(scene, m.vertices, m.triangles, np.eye(4))
    for nrm, tris in _planes(V, F, toward, np.cos(np.radians(max_angle_deg))):
        R = _in_plane_axes(nrm)
        centres = _candidates(V[F[tris].reshape(-1)], R, half)
        free = np.flatnonzero(_free_square(scene, R, centres, half, toward, cam)) if len(centres) else []
        if len(free):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, centres[free[0]]
            return T
    raise TagError(
        f"no flat face of the mesh within {max_angle_deg:.0f} deg of the camera direction "
        f"{np.round(toward, 3).tolist()} has room for a {1000 * size:.1f} mm tag ({2000 * half:.1f} mm with border)"
    )

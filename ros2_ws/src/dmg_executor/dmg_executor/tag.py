"""The object's AprilTag: detection and pose in an RGB image, and the grasp it measures (issue 13).

Detection is OpenCV's `cv2.aruco.ArucoDetector` with the AprilTag dictionaries (36h11 by default)
on rectified images; the pose is `cv2.solvePnP` with `SOLVEPNP_IPPE_SQUARE` from the four corners,
then a Levenberg-Marquardt refinement of the reprojection error (`solvePnPRefineLM`).

Tag frame and corner order (OpenCV's square-marker convention, used throughout dmg):

- origin at the tag's centre, x to the right and y up as the tag is printed (its bitmap as
  `cv2.aruco.generateImageMarker` draws it, row 0 at the top), z out of the tag towards the viewer.
- corners in the order OpenCV's detector returns them, clockwise in the image from the printed
  top-left: 0 = (-s/2, +s/2, 0), 1 = (+s/2, +s/2, 0), 2 = (+s/2, -s/2, 0), 3 = (-s/2, -s/2, 0),
  s = the tag's size: the edge of its black square (apriltag_ros's `size`), not of the white border.
- apriltag_ros (the AprilTag 3 library) names its tag frame x right, y down, z into the tag: that
  frame is this one turned by pi about x. Its corners wrap counter-clockwise from the bottom-left.

Corner refinement (`refine`; measured on images rendered by dmg_executor.rgb at 1920 x 1080, a
3 cm tag 1.3 m away, 25 px wide): OpenCV's "subpix" (cornerSubPix) leaves the corners 0.3 to 0.5 px
off (its window takes in the data bits and the white border's outer edge) and "apriltag" (the
AprilTag 3 quad fit, which returns corners in AprilTag's pixel convention, +0.5 px, corrected here:
APRILTAG_OFFSET) 0.15 to 0.2 px, at ~0.5 to 1 s per image, and it sometimes finds no tag; a tag that
small needs ~0.05 px corners for a degree (its tilt is weakly observed). The default, "edges",
takes OpenCV's quad unrefined and fits a line to each edge of the black square from intensity
profiles across it (`refine_edges`, the idea of AprilTag 3's edge refinement): ~0.02 px, a few ms.

The measured grasp: the object frame O is the holding tcp at the initial grasp (DESIGN.md). The tag
is glued to the object, so its pose in O is constant: H0_T_tag, measured once at the start
(`anchor`). After a motion, H_T_tag = inv(world_T_H) world_T_camera camera_T_tag (forward
kinematics and the image) gives O_T_H = H0_T_tag inv(H_T_tag), the grasp held now
(`grasp_from_tag`, which is `world.grasp_in_object_frame` with the tag in place of the mesh).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from dmg_executor.exceptions import ExecutorError, TagNotVisible
from dmg_executor.world import check_pose, grasp_in_object_frame, planar_motion, planar_parts
from dmg_planner.grasp import Grasp

__all__ = [
    "FAMILIES",
    "REFINEMENTS",
    "Tag",
    "TagDetection",
    "TagError",
    "anchor",
    "detect_tags",
    "find_tag",
    "grasp_from_corners",
    "grasp_from_tag",
    "refine_edges",
    "tag_corners",
    "tag_pose",
]

# AprilTag families OpenCV's aruco module ships (name -> dictionary id).
FAMILIES = {
    "16h5": cv2.aruco.DICT_APRILTAG_16h5,
    "25h9": cv2.aruco.DICT_APRILTAG_25h9,
    "36h10": cv2.aruco.DICT_APRILTAG_36h10,
    "36h11": cv2.aruco.DICT_APRILTAG_36h11,
}
# Corner refinement -> OpenCV's method; "edges" is OpenCV's quad (no refinement) then `refine_edges`.
REFINEMENTS = {
    "edges": cv2.aruco.CORNER_REFINE_NONE,
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}
DEFAULT_REFINE = "edges"
# OpenCV's APRILTAG refinement returns corners in the AprilTag library's convention, pixel centres at
# +0.5 (AprilRobotics/apriltag#121; measured here: +0.42 px in u and v); moved back to OpenCV's.
APRILTAG_OFFSET = 0.5
EDGE_ITERATIONS, EDGE_TOLERANCE = 20, 0.002  # [px] refine_edges stops when no corner moves more
ENCODINGS = ("rgb8", "bgr8", "mono8")
# The smallest tag looked for: its black square's side in the image [px]. OpenCV's default minimum is
# relative (a perimeter of 3 % of the image's larger side: 14.4 px a side at 1920 x 1080), which drops
# the demo's 20 mm tag on the hammer's head at 1.2 m (17.7 px facing the camera, 12 to 16 px turned
# 35 to 60 degrees). 8 px is one pixel per cell of a 36h11 square, below which no code can be read.
MIN_SIDE_PX = 8.0


class TagError(ExecutorError, ValueError):
    """A bad tag, image or camera given to the tag functions."""


def _family(family: str) -> cv2.aruco.Dictionary:
    if family not in FAMILIES:
        raise TagError(f"unknown tag family {family!r}; known: {', '.join(FAMILIES)}")
    return _dictionary(family)


@lru_cache(maxsize=8)
def _dictionary(family: str) -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(FAMILIES[family])


def _positive(x, name: str, unit: str = "m") -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise TagError(f"{name} must be a number [{unit}], got {x!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise TagError(f"{name} must be positive and finite [{unit}], got {v}")
    return v


@dataclass(frozen=True, eq=False)
class Tag:
    """A printed AprilTag glued flat on an object.

    Attributes:
        id: the tag's id in its family.
        size: edge of its black square [m]; the printed tag has a white border one cell
            (size / (bits + 2)) wide around it.
        mesh_T_tag: the tag frame (centre, z out of the face) in the object's mesh frame, 4x4.
        family: the AprilTag family ("36h11").
    """

    id: int
    size: float
    mesh_T_tag: np.ndarray = field(default_factory=lambda: np.eye(4))
    family: str = "36h11"

    def __post_init__(self):
        n = len(_family(self.family).bytesList)
        if isinstance(self.id, bool) or not isinstance(self.id, int | np.integer) or not 0 <= self.id < n:
            raise TagError(
                f"tag id must be an integer in 0..{n - 1} for family {self.family}, got {self.id!r}"
            )
        object.__setattr__(self, "size", _positive(self.size, "tag size"))
        object.__setattr__(self, "mesh_T_tag", check_pose(self.mesh_T_tag, "mesh_T_tag"))

    @property
    def cells(self) -> int:
        """Cells across the printed tag: data bits, the black border and the white border."""
        return _family(self.family).markerSize + 4

    @property
    def outer_size(self) -> float:
        """Edge of the printed tag with its white border [m]."""
        return self.size * self.cells / (self.cells - 2)

    def bitmap(self) -> np.ndarray:
        """(cells, cells) float32 reflectance, 0 black, 1 white, row 0 at the tag's top (+y)."""
        return _bitmap(self.family, int(self.id))

    def __repr__(self) -> str:
        p = self.mesh_T_tag[:3, 3]
        return f"Tag({self.family}:{self.id}, {1000 * self.size:.1f} mm at {np.round(p, 4).tolist()} m)"


@lru_cache(maxsize=64)
def _bitmap(family: str, tag_id: int) -> np.ndarray:
    d = _family(family)
    marker = cv2.aruco.generateImageMarker(d, tag_id, d.markerSize + 2, borderBits=1)
    out = np.pad(marker, 1, constant_values=255).astype(np.float32) / 255.0
    out.setflags(write=False)
    return out


def tag_corners(size: float) -> np.ndarray:
    """(4, 3) corners of a tag of edge `size` [m] in the tag frame, in OpenCV's order (module docstring)."""
    h = _positive(size, "tag size") / 2
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass
class TagDetection:
    """One tag found in an image.

    Attributes:
        id: its id.
        corners: (4, 2) pixel coordinates (u right, v down) in OpenCV's corner order.
        camera_T_tag: the tag's pose in the camera's optical frame, 4x4 [m].
        reprojection_error: RMS distance of the corners from the projected pose [px].
        family: its family.
        size: the edge it was given [m].
    """

    id: int
    corners: np.ndarray
    camera_T_tag: np.ndarray
    reprojection_error: float
    family: str = "36h11"
    size: float = 0.03

    def __repr__(self) -> str:
        t = self.camera_T_tag[:3, 3]
        return (
            f"TagDetection({self.family}:{self.id} at {np.round(t, 4).tolist()} m, "
            f"reprojection {self.reprojection_error:.2f} px)"
        )


def _intrinsics(camera, distortion) -> tuple[np.ndarray, np.ndarray]:
    try:
        fx, fy, cx, cy = (float(getattr(camera, k)) for k in ("fx", "fy", "cx", "cy"))
    except AttributeError:
        raise TagError(
            f"camera must have fx, fy, cx, cy [px] (a dmg_perception Camera), got {camera!r}"
        ) from None
    if not (fx > 0 and fy > 0 and np.isfinite([fx, fy, cx, cy]).all()):
        raise TagError(f"bad camera intrinsics fx={fx}, fy={fy}, cx={cx}, cy={cy} [px]")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    D = np.zeros(5) if distortion is None else np.asarray(distortion, float).reshape(-1)
    if D.size not in (4, 5, 8, 12, 14) or not np.isfinite(D).all():
        raise TagError(f"distortion must be 4, 5, 8, 12 or 14 plumb-bob / rational coefficients, got {D}")
    return K, D


def _gray(image, encoding: str) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or img.size == 0:
        raise TagError(
            f"image must be a non-empty uint8 (H, W) or (H, W, 3) array, got {img.dtype} {img.shape}"
        )
    if img.ndim == 2:
        return img
    if encoding not in ENCODINGS or img.shape[2] != 3 or encoding == "mono8":
        raise TagError(
            f"a (H, W, {img.shape[2]}) image with encoding {encoding!r}: use rgb8 or bgr8 (H, W, 3)"
        )
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY if encoding == "rgb8" else cv2.COLOR_BGR2GRAY)


@lru_cache(maxsize=16)
def _detector(family: str, refine: str, min_perimeter_rate: float) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = REFINEMENTS[refine]
    params.minMarkerPerimeterRate = min_perimeter_rate  # relative to the image's larger side
    return cv2.aruco.ArucoDetector(_family(family), params)


def _edge_line(gray: np.ndarray, a: np.ndarray, b: np.ndarray, outward: np.ndarray, reach: float):
    """A point and unit direction of the black square's edge near a -> b, or None (too little contrast).

    Profiles across the edge, dark (inside) to bright (outside), at one sample per pixel along it; the
    edge of each is where the area above the dark level equals that of a step there (the integral of
    the normalised profile: unbiased for a straight edge under any symmetric blur, unlike a
    mid-level crossing, which pixel phase biases by up to ~0.1 px); then a total-least-squares line.
    """
    length = float(np.linalg.norm(b - a))
    t = np.linspace(0.12, 0.88, max(8, int(length)))
    p = a + t[:, None] * (b - a)
    s = np.linspace(-reach, reach, 31)
    q = (p[:, None, :] + s[None, :, None] * outward).astype(np.float32)
    prof = cv2.remap(gray, q[..., 0], q[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    lo, hi = prof[:, :3].mean(axis=1), prof[:, -3:].mean(axis=1)
    ok = hi - lo > 10.0  # grey levels of contrast between the black square and the white border
    if ok.sum() < 4:
        return None
    f = np.clip((prof[ok] - lo[ok, None]) / (hi - lo)[ok, None], -0.2, 1.2)
    offset = reach - ((f[:, 1:] + f[:, :-1]) / 2).sum(axis=1) * (s[1] - s[0])
    e = p[ok] + offset[:, None] * outward
    centre = e.mean(axis=0)
    return centre, np.linalg.svd(e - centre)[2][0]


def refine_edges(gray: np.ndarray, corners: np.ndarray, cells: int) -> np.ndarray:
    """Corners (4, 2) [px] moved to the intersections of lines fitted to the black square's edges.

    Iterated (the profiles re-centred on the last lines) until no corner moves by EDGE_TOLERANCE.

    Args:
        gray: the grey image, uint8 or float.
        corners: (4, 2) first corners in OpenCV's order (the detector's quad).
        cells: cells across the black square (bits + 2), which bounds the profile's reach.
    """
    g, c = np.asarray(gray, np.float32), np.asarray(corners, float).reshape(4, 2)
    for _ in range(EDGE_ITERATIONS):
        lines = []
        for i in range(4):
            a, b = c[i], c[(i + 1) % 4]
            d = (b - a) / max(np.linalg.norm(b - a), 1e-9)
            n = np.array([d[1], -d[0]])
            n = n if n @ ((a + b) / 2 - c.mean(axis=0)) > 0 else -n
            reach = float(np.clip(0.45 * np.linalg.norm(b - a) / cells, 0.6, 3.0))
            lines.append(_edge_line(g, a, b, n, reach))
        if any(line is None for line in lines):
            return c
        new = np.array([_intersect(lines[i - 1], lines[i]) for i in range(4)])
        if not np.isfinite(new).all() or np.abs(new - c).max() > 3.0:
            return c
        done = np.abs(new - c).max() < EDGE_TOLERANCE
        c = new
        if done:
            break
    return c


def _intersect(l1, l2) -> np.ndarray:
    (m1, d1), (m2, d2) = l1, l2
    A = np.c_[d1, -d2]
    if abs(np.linalg.det(A)) < 1e-9:
        return np.full(2, np.nan)
    return m1 + np.linalg.solve(A, m2 - m1)[0] * d1


def tag_pose(corners: np.ndarray, camera, size: float, distortion=None) -> tuple[np.ndarray, float]:
    """camera_T_tag and the RMS reprojection error [px] of a tag's four corners (IPPE_SQUARE + LM).

    Args:
        corners: (4, 2) pixel coordinates in OpenCV's order (module docstring).
        camera: intrinsics with fx, fy, cx, cy [px] (dmg_perception.camera.Camera).
        size: the tag's edge [m].
        distortion: plumb-bob coefficients (None: a rectified image).

    Returns:
        (camera_T_tag 4x4 in the camera's optical frame [m], reprojection error [px]).
    """
    K, D = _intrinsics(camera, distortion)
    img = np.asarray(corners, float).reshape(4, 2)
    obj = tag_corners(size)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, D, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        raise TagError(f"solvePnP found no pose for the corners {img.tolist()}")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, D, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, D)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.reshape(3)
    return T, float(np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - img) ** 2, axis=1))))


def detect_tags(
    image: np.ndarray,
    camera,
    family: str = "36h11",
    size: float = 0.03,
    ids=None,
    refine: str = DEFAULT_REFINE,
    encoding: str = "rgb8",
    distortion=None,
) -> list[TagDetection]:
    """The tags of `family` in an image, each with its pose; [] when none is seen.

    Args:
        image: (H, W, 3) uint8 in `encoding` ("rgb8" as ROS's rgb8 and render_rgb give it, or
            "bgr8"), or (H, W) uint8 grey; rectified with the camera's intrinsics.
        camera: intrinsics with fx, fy, cx, cy [px] (dmg_perception.camera.Camera; distortion zero).
        family: "36h11" (or another of FAMILIES).
        size: the tags' edge [m] (the black square).
        ids: keep only these ids (None: all); others are ignored.
        refine: corner refinement, one of REFINEMENTS: "edges" (default: line fits to the black
            square's edges, `refine_edges`), "subpix", "apriltag" (module docstring), "none".
        encoding: the channel order of a 3-channel image.
        distortion: plumb-bob coefficients of an unrectified image (None: zero).

    Returns:
        TagDetection per tag found, sorted by id.
    """
    if refine not in REFINEMENTS:
        raise TagError(f"unknown corner refinement {refine!r}; known: {', '.join(REFINEMENTS)}")
    size = _positive(size, "tag size")
    _intrinsics(camera, distortion)  # bad intrinsics are refused even when no tag is seen
    gray = _gray(image, encoding)
    min_rate = min(0.03, 4 * MIN_SIDE_PX / max(gray.shape))  # (OpenCV's 3 % where that is smaller)
    corners, found, _ = _detector(family, refine, min_rate).detectMarkers(gray)
    keep = None if ids is None else {int(i) for i in np.atleast_1d(ids)}
    out = []
    cells = _family(family).markerSize + 2
    for c, i in zip(corners, [] if found is None else found.reshape(-1), strict=True):
        if keep is not None and int(i) not in keep:
            continue
        c = c.reshape(4, 2).astype(float)
        if refine == "edges":
            c = refine_edges(gray, c, cells)
        elif refine == "apriltag":
            c = c - APRILTAG_OFFSET
        T, err = tag_pose(c, camera, size, distortion)
        out.append(TagDetection(int(i), c, T, err, family, size))
    return sorted(out, key=lambda d: d.id)


def find_tag(
    image: np.ndarray, camera, tag_id: int, family: str = "36h11", size: float = 0.03, **kw
) -> TagDetection:
    """The detection of tag `tag_id` (detect_tags' arguments in **kw).

    Raises:
        TagNotVisible: the tag is not in the image (the ids seen instead are in the error).
    """
    seen = detect_tags(image, camera, family, size, **kw)
    for d in seen:
        if d.id == int(tag_id):
            return d
    raise TagNotVisible(tag_id, family, tuple(d.id for d in seen))


def _H_T_tag(camera_T_tag, world_T_camera, world_T_H) -> np.ndarray:
    world_T_tag = check_pose(world_T_camera, "world_T_camera") @ check_pose(camera_T_tag, "camera_T_tag")
    return np.linalg.solve(check_pose(world_T_H, "world_T_H"), world_T_tag)


def anchor(camera_T_tag: np.ndarray, world_T_camera: np.ndarray, world_T_H0: np.ndarray) -> np.ndarray:
    """H0_T_tag: the tag's pose in the holding tcp at the initial grasp (the object frame O), 4x4.

    Args:
        camera_T_tag: the tag in the camera's optical frame at the start (detect_tags) [m].
        world_T_camera: the camera's optical frame in the world (forward kinematics) [m].
        world_T_H0: the holding tcp in the world at the start (forward kinematics) [m].
    """
    return _H_T_tag(camera_T_tag, world_T_camera, world_T_H0)


def grasp_from_tag(
    camera_T_tag: np.ndarray,
    world_T_camera: np.ndarray,
    world_T_H: np.ndarray,
    H0_T_tag: np.ndarray,
    opening: float,
    planar: bool = False,
) -> Grasp:
    """The grasp held now, in the object frame O, measured by the tag and forward kinematics.

    O_T_H = H0_T_tag inv(H_T_tag_now), H_T_tag_now = inv(world_T_H) world_T_camera camera_T_tag;
    g1, g2 = O_T_H (0, -+opening/2, 0), Q = the rotation of O_T_H (world.grasp_in_object_frame).

    Args:
        camera_T_tag: the tag in the camera's optical frame now [m].
        world_T_camera: the camera's optical frame in the world now [m].
        world_T_H: the holding tcp in the world now [m].
        H0_T_tag: the anchor (`anchor`), the tag in O [m].
        opening: distance between the holding fingertip contacts now [m].
        planar: keep only the part of O_T_H the holding fingers allow (a turn about the grasp line,
            H's y, and a move in H's x-z plane: world.planar_parts), which drops the tag's
            weakly observed tilt and depth; about halves the error at 1.3 m.
    """
    H_T_tag = _H_T_tag(camera_T_tag, world_T_camera, world_T_H)
    H0_T_tag = check_pose(H0_T_tag, "H0_T_tag")
    if not planar:
        return grasp_in_object_frame(H0_T_tag, H_T_tag, opening)
    O_T_H = planar_motion(*planar_parts(H0_T_tag @ np.linalg.inv(H_T_tag)))
    return grasp_in_object_frame(O_T_H, np.eye(4), opening)


def grasp_from_corners(
    detection: TagDetection,
    camera,
    world_T_camera: np.ndarray,
    world_T_H: np.ndarray,
    H0_T_tag: np.ndarray,
    opening: float,
    distortion=None,
) -> tuple[Grasp, float]:
    """The grasp held now, fitted to the tag's corners in the grip's own freedoms: (grasp, RMS px).

    The held object can only turn about the grasp line (H's y) and move in H's x-z plane, so O_T_H =
    world.planar_motion(vx, vz, angle), three numbers, and the tag's four corners (eight pixel
    coordinates) must lie where inv(world_T_camera) world_T_H inv(O_T_H) H0_T_tag projects them. The
    three are fitted to the detected corners by least squares (Levenberg-Marquardt), from the planar
    part of the corners' own 6-DoF pose (grasp_from_tag's `planar`) and from no motion; the better
    fit wins. Unlike
    the 6-DoF pose, the tag's tilt and depth, weakly observed in a small tag (IPPE's two-fold
    ambiguity), never enter: the grip fixes them.
    """
    from scipy.optimize import least_squares

    K, D = _intrinsics(camera, distortion)
    H0_T_tag = check_pose(H0_T_tag, "H0_T_tag")
    camera_T_H = np.linalg.solve(
        check_pose(world_T_camera, "world_T_camera"), check_pose(world_T_H, "world_T_H")
    )
    obj = np.c_[tag_corners(detection.size), np.ones(4)].T  # (4, 4) homogeneous, tag frame
    seen = np.asarray(detection.corners, float).reshape(4, 2)
    if not np.all(np.isfinite(seen)):
        raise TagError(f"the tag's corners must be finite pixel coordinates, got {seen.tolist()}")
    undistort = distortion is not None and np.any(np.asarray(distortion, float) != 0)
    if undistort:  # residuals on the ideal pinhole image
        seen = cv2.undistortPoints(seen.reshape(-1, 1, 2), K, D, P=K).reshape(4, 2)

    def residual(x: np.ndarray) -> np.ndarray:
        C = camera_T_H @ np.linalg.solve(planar_motion(*x), H0_T_tag @ obj)  # corners in the camera
        uv = (K[:2, :2] @ (C[:2] / C[2])).T + K[:2, 2]
        return (uv - seen).reshape(-1)

    H_T_tag = _H_T_tag(detection.camera_T_tag, world_T_camera, world_T_H)
    starts = [planar_parts(H0_T_tag @ np.linalg.inv(H_T_tag)), (0.0, 0.0, 0.0)]
    best = None
    for x0 in starts:
        fit = least_squares(residual, np.asarray(x0, float), method="lm", x_scale=[0.01, 0.01, 0.1])
        if best is None or fit.cost < best.cost:
            best = fit
    rms = float(np.sqrt(np.mean(np.sum(best.fun.reshape(4, 2) ** 2, axis=1))))  # as tag_pose's
    return grasp_in_object_frame(planar_motion(*best.x), np.eye(4), opening), rms

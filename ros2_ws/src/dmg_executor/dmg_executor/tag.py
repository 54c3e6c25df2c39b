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
small needs ~0.05 px corners for a degree (its tilt is weakly observed). "edges" takes OpenCV's
quad unrefined and fits a line to each edge of the black square from intensity profiles across it
(`refine_edges`, the idea of AprilTag 3's edge refinement): ~0.02 px sharp, a few ms, but 0.1 px
off under 1 px of blur (its short profiles meet the data bits); it is the default, the closed
loop's, which did no better with the next one (docs/BENCHMARKS.md, "The demo's mission on 40
recorded frames"). "photometric" starts there and fits the tag's own bitmap, blurred, to the grey
levels (`refine_photometric`): ~0.015 px under that blur, about 0.1 s.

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
    "refine_photometric",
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
    "photometric": cv2.aruco.CORNER_REFINE_NONE,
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
# refine_photometric: the residual above which a pixel counts as not the tag's (Huber's scale) and
# the least paper-ink contrast it accepts [grey levels]; how far beyond the white border it takes
# pixels [cells]; the most it may move a corner from refine_edges', and the corner step that ends it
# [px]; its iterations; the geometry's difference step; its sub-pixel offsets (2 x 2) [px].
PHOTO_F_SCALE, PHOTO_REACH, PHOTO_MAX_MOVE, PHOTO_CONTRAST = 12.0, 0.5, 1.5, 10.0
PHOTO_TOLERANCE, PHOTO_ITERATIONS, PHOTO_STEP = 1e-3, 30, 1e-4
PHOTO_BLURS = (0.1, 0.5, 0.9, 1.3, 1.7)  # [px] the blurs the fit may start from (the best of them)
SHARPEN_AMOUNT, SHARPEN_SIGMA = 1.0, 2.0  # detection's second look, when the first finds no tag
PHOTO_SUBPIXELS = np.array([[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]])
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


def _sharpened(gray: np.ndarray) -> np.ndarray:
    """gray with its detail (gray less a Gaussian blur of SHARPEN_SIGMA px) added SHARPEN_AMOUNT times
    (unsharp masking): OpenCV's detector reads the bits of a 25 px tag under 1.5 px of blur in it
    (1 of 3 images without), the corners then refined on the image as it came."""
    return cv2.addWeighted(
        gray, 1 + SHARPEN_AMOUNT, cv2.GaussianBlur(gray, (0, 0), SHARPEN_SIGMA), -SHARPEN_AMOUNT, 0
    )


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


def _homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """3x3 H, dst ~ H src, from four point pairs, in float64 (cv2's takes float32: 1e-4 px at 1000 px)."""
    A = np.zeros((8, 8))
    for k, ((x, y), (u, v)) in enumerate(zip(src, dst, strict=True)):
        A[2 * k] = [x, y, 1, 0, 0, 0, -u * x, -u * y]
        A[2 * k + 1] = [0, 0, 0, x, y, 1, -v * x, -v * y]
    return np.r_[np.linalg.solve(A, np.asarray(dst, float).ravel()), 1.0].reshape(3, 3)


def refine_photometric(
    gray: np.ndarray, corners: np.ndarray, bitmap: np.ndarray, reach: float = PHOTO_REACH
) -> tuple[np.ndarray, float]:
    """Corners (4, 2) [px] and blur [px] of the printed tag fitted to the image's grey levels.

    The model is the tag as printed, its known bitmap (black square, data bits and white border),
    seen through the homography of its four corners and blurred by a Gaussian of unknown width
    (optics, motion, demosaicing) on top of each pixel's area (2 x 2 sub-pixels, each a Gaussian
    of a half pixel's box). Near a point of the tag, the blur is a Gaussian in the tag's grid of
    cells too, whose widths along the grid's two axes make the blurred bitmap a sum over cells of
    products of two normal CDF differences. The fit's unknowns are the 8 corner coordinates, the
    blur and the grey levels of ink, paper and the surface beyond the border; Levenberg-Marquardt with Huber's loss (against pixels that are not
    the tag's: a finger, a glint) from `corners`, the best of a few blurs and the levels fitting them.

    Unlike an edge profile, every bit's edge takes part, the blur is modelled rather than assumed
    symmetric within a small window next to the data bits, and pixel phase does not bias it; on
    the rendered 25 px tag at 1.3 m with 1 px of blur it takes the corners from ~0.12 px
    (`refine_edges`) to ~0.015 px (bench/bench_tag.py).

    Args:
        gray: the grey image, uint8 or float.
        corners: (4, 2) starting corners of the black square in OpenCV's order (refine_edges').
        bitmap: the tag's (cells, cells) reflectance with its white border (Tag.bitmap()).
        reach: how far beyond the white border pixels are fitted [cells].

    Returns:
        (corners (4, 2), blur sigma [px]); `corners` unchanged and NaN blur where the fit fails,
        finds the paper less than PHOTO_CONTRAST grey levels brighter than the ink, or moves a
        corner by more than PHOTO_MAX_MOVE px.
    """
    try:
        return _photometric_fit(gray, corners, bitmap, reach)
    except np.linalg.LinAlgError:  # corners that no homography reaches (all at one point)
        return np.asarray(corners, float).reshape(4, 2), float("nan")


def _photometric_fit(gray, corners, bitmap, reach: float) -> tuple[np.ndarray, float]:
    from scipy.special import ndtr

    g = np.asarray(gray, np.float64)
    c0 = np.asarray(corners, float).reshape(4, 2)
    n = bitmap.shape[0]
    level_map = np.full((n + 2, n + 2), 2)  # 0 ink, 1 paper, 2 the surface beyond the border
    level_map[1:-1, 1:-1] = bitmap > 0.5
    classes = [(level_map == k).astype(float) for k in range(3)]
    edges = np.arange(-1.0, n + 2.0)  # cell j of level_map spans edges[j] .. edges[j + 1]
    edges[0], edges[-1] = -1e6, 1e6  # the surface around the tag runs on
    grid = np.array([[1, 1], [n - 1, 1], [n - 1, n - 1], [1, n - 1]], float)  # black corners [cells]
    if not np.isfinite(c0).all():
        return c0, float("nan")
    ring = np.array([[-reach, -reach], [n + reach, -reach], [n + reach, n + reach], [-reach, n + reach]])
    box = _homography(grid, c0) @ np.c_[ring, np.ones(4)].T
    box = box[:2] / box[2]
    lo = np.maximum(np.floor(box.min(axis=1)).astype(int) - 1, 0)
    hi = np.minimum(np.ceil(box.max(axis=1)).astype(int) + 2, [g.shape[1], g.shape[0]])
    if np.any(hi - lo < 4):
        return c0, float("nan")
    u, v = np.meshgrid(np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]))
    pix = np.c_[u.ravel(), v.ravel()].astype(float)

    def to_grid(c, p):  # grid coordinates (N, 2) of pixels p and the Jacobian d grid / d pixel
        H = _homography(c, grid)
        h = p @ H[:, :2].T + H[:, 2]
        xy = h[:, :2] / h[:, 2:]
        return xy, (H[None, :2, :2] - xy[:, :, None] * H[None, 2:, :2]) / h[:, 2:, None]

    xy, _ = to_grid(c0, pix)
    pix = pix[((xy > -reach) & (xy < n + reach)).all(axis=1)]
    if len(pix) < 4 * n * n:
        return c0, float("nan")
    image = g[pix[:, 1].astype(int), pix[:, 0].astype(int)]
    sub = (pix[:, None, :] + PHOTO_SUBPIXELS[None]).reshape(-1, 2)  # 4 sub-pixels per pixel

    def geometry(x, p=sub):  # per point: grid x, y and the blur's widths along the grid's axes
        xy, J = to_grid(x[:8].reshape(4, 2), p)
        s2 = np.exp(x[8])
        return np.c_[xy, np.sqrt(s2 * (J**2).sum(axis=2))]

    def axis_weights(q, s):  # (N, cells) weight of each cell along one axis, and its derivatives
        z = (q[:, None] - edges[None]) / s[:, None]
        F, f = ndtr(z), np.exp(-0.5 * z * z) / np.sqrt(2 * np.pi)
        return F[:, :-1] - F[:, 1:], (f[:, :-1] - f[:, 1:]) / s[:, None], (z * f)[:, 1:] - (z * f)[:, :-1]

    def weights(x):  # per pixel, how much of each grey level it sees (pixels, 3), and the parts
        G = geometry(x)
        wx, dwx, swx = axis_weights(G[:, 0], G[:, 2])
        wy, dwy, swy = axis_weights(G[:, 1], G[:, 3])
        W = np.stack([((wy @ m) * wx).sum(axis=1) for m in classes], axis=1)
        return W.reshape(len(pix), 4, 3).mean(axis=1), (G, wx, dwx, swx, wy, dwy, swy)

    def model(x):  # residuals (pixels) and their Jacobian (pixels, 12)
        W, (G, wx, dwx, swx, wy, dwy, swy) = weights(x)
        r = W @ x[9:] - image
        A = sum(level * m for level, m in zip(x[9:], classes, strict=True))  # the grey levels' map
        yA = wy @ A
        dm = np.c_[  # d model / d (x, y, sx, sy) per sub-pixel
            (yA * dwx).sum(axis=1),
            ((dwy @ A) * wx).sum(axis=1),
            (yA * swx).sum(axis=1) / G[:, 2],
            ((swy @ A) * wx).sum(axis=1) / G[:, 3],
        ]
        G0 = geometry(x, pix)  # the geometry's derivatives at the pixel's centre serve its sub-pixels
        dG = np.stack([(geometry(x + h, pix) - G0) / PHOTO_STEP for h in np.eye(12)[:9] * PHOTO_STEP], axis=2)
        return r, np.c_[np.einsum("nsq,nqk->nk", dm.reshape(len(pix), 4, 4), dG) / 4.0, W]

    def cost(r):  # Huber's: quadratic within PHOTO_F_SCALE grey levels, linear beyond
        a = np.abs(r)
        return float(
            np.where(a < PHOTO_F_SCALE, 0.5 * a * a, PHOTO_F_SCALE * (a - 0.5 * PHOTO_F_SCALE)).sum()
        )

    def start(blur):  # the corners given, a blur, the grey levels that fit them best, the cost
        x = np.r_[c0.ravel(), np.log(blur**2 + 1.0 / 48.0), np.zeros(3)]
        W = weights(x)[0]
        x[9:] = np.linalg.lstsq(W, image, rcond=None)[0]
        return cost(W @ x[9:] - image), x

    x = min((start(b) for b in PHOTO_BLURS), key=lambda cx: cx[0])[1]
    r, J = model(x)
    damping, converged = 1e-3, False
    for _ in range(PHOTO_ITERATIONS):  # Levenberg-Marquardt on Huber-weighted normal equations
        w = np.minimum(1.0, PHOTO_F_SCALE / np.maximum(np.abs(r), 1e-12))
        N, b = J.T @ (w[:, None] * J), J.T @ (w * r)
        try:
            step = np.linalg.solve(N + damping * np.diag(np.diag(N)), -b)
        except np.linalg.LinAlgError:
            return c0, float("nan")
        r_new, J_new = model(x + step)  # (its Jacobian serves the next step if it is taken)
        if np.isfinite(r_new).all() and cost(r_new) < cost(r):
            x, r, J, damping = x + step, r_new, J_new, damping / 3.0
            if np.abs(step[:8]).max() < PHOTO_TOLERANCE:
                converged = True
                break
        else:
            damping *= 4.0
    c = x[:8].reshape(4, 2)
    lost = not np.isfinite(x).all() or x[10] - x[9] < PHOTO_CONTRAST  # paper no brighter than ink
    if not converged or lost or np.abs(c - c0).max() > PHOTO_MAX_MOVE:
        return c0, float("nan")
    return c, float(np.sqrt(max(np.exp(x[8]) - 1.0 / 48.0, 0.0)))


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
            square's edges, `refine_edges`), "photometric" (those, then the tag's bitmap fitted to
            the image, `refine_photometric`), "subpix", "apriltag" (module docstring), "none".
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
    keep = None if ids is None else {int(i) for i in np.atleast_1d(ids)}
    corners, found, _ = _detector(family, refine, min_rate).detectMarkers(gray)
    wanted = [] if found is None else [i for i in found.reshape(-1) if keep is None or int(i) in keep]
    if not wanted:  # blur hides the bits from OpenCV's decoder: look again in a sharpened image
        corners, found, _ = _detector(family, refine, min_rate).detectMarkers(_sharpened(gray))
    out = []
    cells = _family(family).markerSize + 2
    for c, i in zip(corners, [] if found is None else found.reshape(-1), strict=True):
        if keep is not None and int(i) not in keep:
            continue
        c = c.reshape(4, 2).astype(float)
        if refine in ("edges", "photometric"):
            c = refine_edges(gray, c, cells)
        if refine == "photometric":
            c = refine_photometric(gray, c, _bitmap(family, int(i)))[0]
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

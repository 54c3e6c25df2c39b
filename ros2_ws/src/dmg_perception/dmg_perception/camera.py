"""A pinhole depth camera (the Kinect v2 by default): intrinsics, pixel rays, depth to points."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml

from dmg_perception.exceptions import CameraError


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics of a depth camera in its optical frame (x right, y down, z forward)."""

    width: int = 512
    height: int = 424
    fx: float = 365.0
    fy: float = 365.0
    cx: float = 256.0
    cy: float = 212.0
    min_range: float = 0.5
    max_range: float = 4.5
    noise_a: float = 0.0008
    noise_b: float = 0.0012

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise CameraError(f"bad camera intrinsics: {self}")

    @classmethod
    def from_yaml(cls, path: str | Path | None = None) -> Camera:
        """The camera of a YAML file with width, height, fx, fy, cx, cy (and ranges, noise); default the YuMi's Kinect."""
        if path is None:
            from yumi_description import config_path

            path = config_path("kinect")
        data = yaml.safe_load(Path(path).read_text())
        keys = cls.__dataclass_fields__
        return cls(**{k: v for k, v in data.items() if k in keys})

    @classmethod
    def from_k(cls, width: int, height: int, K: np.ndarray | list, **kw) -> Camera:
        """The camera of a CameraInfo-style 3x3 (or flat 9) intrinsic matrix K."""
        K = np.asarray(K, dtype=float).reshape(3, 3)
        return cls(int(width), int(height), K[0, 0], K[1, 1], K[0, 2], K[1, 2], **kw)

    @cached_property
    def directions(self) -> np.ndarray:
        """(H, W, 3) ray directions scaled so that their z component is 1 (t along them is depth)."""
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u, float)], -1)

    def sigma(self, z: np.ndarray) -> np.ndarray:
        """Standard deviation of the depth noise at depth z (m)."""
        return self.noise_a + self.noise_b * z**2

    def project(self, P: np.ndarray) -> np.ndarray:
        """Pixel coordinates (u, v) of camera-frame points P (N, 3)."""
        return np.c_[self.fx * P[:, 0] / P[:, 2] + self.cx, self.fy * P[:, 1] / P[:, 2] + self.cy]


def depth_to_meters(depth: np.ndarray, encoding: str) -> np.ndarray:
    """A depth image as float32 metres with NaN where invalid: '16UC1' (mm, 0 = none) or '32FC1' (m)."""
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.size == 0:
        raise CameraError(f"depth image must be a non-empty 2-D array, got shape {depth.shape}")
    if encoding in ("16UC1", "mono16"):
        out = depth.astype(np.float32) * 0.001
        out[depth == 0] = np.nan
    elif encoding == "32FC1":
        out = depth.astype(np.float32).copy()
        out[~np.isfinite(out) | (out <= 0)] = np.nan
    else:
        raise CameraError(f"unsupported depth encoding {encoding!r}; use 16UC1 (mm) or 32FC1 (m)")
    return out


def depth_to_points(depth_m: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points of the valid pixels of a metric depth image, and their flat pixel indices."""
    if depth_m.shape != (camera.height, camera.width):
        raise CameraError(
            f"depth image is {depth_m.shape[1]}x{depth_m.shape[0]} but the camera is {camera.width}x{camera.height}"
        )
    valid = np.isfinite(depth_m) & (depth_m >= camera.min_range) & (depth_m <= camera.max_range)
    idx = np.flatnonzero(valid)
    z = depth_m.reshape(-1)[idx]
    P = camera.directions.reshape(-1, 3)[idx] * z[:, None]
    return P, idx

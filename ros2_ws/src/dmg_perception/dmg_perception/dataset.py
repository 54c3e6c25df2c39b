"""Training data for the shape prior: full clouds of family members and their noisy partial views.

Each sample is one random member of a family, scaled and turned by a small rotation about its main
axes (the paper's augmentation), seen from a random viewpoint with Kinect-like noise. Both clouds
are expressed relative to the centroid of the partial view, which is what completion knows of a
real view; the network learns where the rest of the object lies from there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from dmg_perception.shapes import random_shape
from dmg_perception.views import partial_view

HELD_BY_A_HANDLE = (
    "hammer",
    "spoon",
)  # families whose views may lose the middle of the handle to the gripper


@dataclass
class ShapeSet:
    """Partial views (S, n_in, 3), full clouds (S, n_gt, 3), class index per sample, class names."""

    partial: np.ndarray
    full: np.ndarray
    label: np.ndarray
    classes: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.label)

    def save(self, path) -> None:
        """Write the set to an .npz file."""
        np.savez_compressed(
            path, partial=self.partial, full=self.full, label=self.label, classes=np.array(self.classes)
        )

    @classmethod
    def load(cls, path) -> ShapeSet:
        """Read a set written by save()."""
        d = np.load(path)
        return cls(d["partial"], d["full"], d["label"], tuple(str(c) for c in d["classes"]))


def resample(P: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Exactly n points of P: a random subset, or all of them plus repeats when P has fewer."""
    if len(P) >= n:
        return P[rng.choice(len(P), n, replace=False)]
    return np.concatenate([P, P[rng.choice(len(P), n - len(P), replace=True)]])


def augmentation(rng: np.random.Generator, max_angle_deg: float, scale: tuple[float, float]) -> np.ndarray:
    """A 3x3 map: a uniform scale times a rotation of at most max_angle_deg about a random axis."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = Rotation.from_rotvec(axis * np.deg2rad(rng.uniform(0, max_angle_deg))).as_matrix()
    return rng.uniform(*scale) * R


def make_set(
    classes: tuple[str, ...],
    shapes_per_class: int,
    views_per_shape: int,
    seed: int,
    n_in: int = 512,
    n_gt: int = 1024,
    max_angle_deg: float = 12.0,
    scale: tuple[float, float] = (0.9, 1.1),
    progress: bool = True,
    gripper_gap: float = 0.0,
) -> ShapeSet:
    """Generate a set; distinct seeds give disjoint random instances (the held-out split)."""
    rng = np.random.default_rng(seed)
    partial, full, label = [], [], []
    jobs = [(ci, c) for ci, c in enumerate(classes) for _ in range(shapes_per_class)]
    for ci, c in tqdm(jobs, desc=f"shapes (seed {seed})", disable=not progress, mininterval=2):
        shape = random_shape(c, rng)
        surface, _ = shape.sample_surface(n_gt * 4, rng)
        for _ in range(views_per_shape):
            A = augmentation(rng, max_angle_deg, scale)
            gap = gripper_gap if c in HELD_BY_A_HANDLE else 0.0
            Pv = partial_view(shape, rng, gripper_gap=gap) @ A.T
            F = resample(surface, n_gt, rng) @ A.T
            centre = Pv.mean(axis=0)
            partial.append(resample(Pv, n_in, rng) - centre)
            full.append(F - centre)
            label.append(ci)
    return ShapeSet(
        np.asarray(partial, np.float32),
        np.asarray(full, np.float32),
        np.asarray(label, np.int64),
        tuple(classes),
    )

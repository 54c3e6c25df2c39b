"""The grasp's contacts as observations of the hidden side (ROS-free).

At the initial grasp the two fingers of the holding gripper touch the object at their fingertip
contacts g1 and g2 (the fingertip frames of the URDF, which joint_states and forward kinematics
place), and each finger pad is tangent to the object there: the surface passes through g1 and g2
with the pad plane as its tangent, and no part of the object lies inside a finger. One finger is
usually on the side the camera cannot see, exactly where the planner starts (the grasp Gi), so
those touches are the only measurement of the hidden side there. Completion uses them in equations
(2) and (1) (a Diff term of the contact patch, `CompletionSettings.contact_weight`) and in Po (the
patch as measured points, the decoded points inside a finger dropped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FingerPad:
    """One finger pad at a grasp, in the object (gripper) frame [m]."""

    tip: np.ndarray  # the fingertip contact point (g1 or g2)
    normal: np.ndarray  # unit, from the pad into the object: towards the other finger
    across: np.ndarray  # unit, along the finger's width (the gripper's x)
    along: np.ndarray  # unit, from the fingertip towards the palm (the gripper's -z)
    width: float  # the pad's extent along `across`
    length: float  # how far the pad reaches from the tip towards the palm
    depth: float  # the finger's thickness behind the pad (along -normal)

    def local(self, P: np.ndarray) -> np.ndarray:
        """P (N, 3) in pad coordinates: (across, along, into the object) from the tip."""
        D = np.asarray(P, float) - self.tip
        return np.stack([D @ self.across, D @ self.along, D @ self.normal], axis=-1)


def finger_pads(
    gripper_T_tip1: np.ndarray, gripper_T_tip2: np.ndarray, width: float, length: float, depth: float
) -> tuple[FingerPad, FingerPad]:
    """The two pads of a parallel gripper from its fingertip frames (4x4, in the gripper frame)."""
    t1, t2 = gripper_T_tip1[:3, 3], gripper_T_tip2[:3, 3]
    a = t2 - t1
    if np.linalg.norm(a) < 1e-6:
        raise ValueError("the fingertips coincide: the gripper holds nothing")
    a = a / np.linalg.norm(a)
    z = gripper_T_tip1[:3, 2]  # the approach direction, palm towards fingertips
    z = z - (z @ a) * a
    z /= np.linalg.norm(z)
    x = np.cross(a, z)
    return (
        FingerPad(t1.copy(), a, x, -z, width, length, depth),
        FingerPad(t2.copy(), -a, x, -z, width, length, depth),
    )


def contact_patch(pads, radius: float, spacing: float = 0.001) -> np.ndarray:
    """Points of the pad planes within `radius` of each fingertip contact, on the pad (its width, and
    from the tip towards the palm), where the object touches it: (K, 3), empty for radius 0."""
    if radius <= 0:
        return np.zeros((0, 3))
    out = []
    for pad in pads:
        u = np.arange(-radius, radius + 1e-9, spacing)
        U, V = np.meshgrid(u, u, indexing="ij")
        inside = np.hypot(U, V) <= radius
        keep = inside & (np.abs(U) <= pad.width / 2) & (V >= 0) & (V - pad.length <= 0)
        out.append(pad.tip + U[keep, None] * pad.across + V[keep, None] * pad.along)
    return np.concatenate(out)


def inside_fingers(P: np.ndarray, pads, margin: float = 0.0) -> np.ndarray:
    """True for the points of P inside a finger (behind its pad plane by more than `margin`, within
    the pad's width and length): places the object cannot be."""
    hit = np.zeros(len(P), bool)
    for pad in pads:
        L = pad.local(P)
        hit |= (
            (np.abs(L[:, 0]) <= pad.width / 2)
            & (L[:, 1] >= 0)
            & (L[:, 1] <= pad.length)
            & (L[:, 2] < -margin)
            & (L[:, 2] > -pad.depth - margin)
        )
    return hit

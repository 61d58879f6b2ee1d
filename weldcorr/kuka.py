"""KUKA X Y Z A B C (mm, degrees) <-> 4x4 homogeneous matrices (metres, radians inside).

Only the robot boundary uses mm and degrees. KUKA's convention (see ../shared/kvp-protocol.md):
A about Z, B about Y, C about X, intrinsic Z-Y'-X'': ``R = Rz(A) · Ry(B) · Rx(C)``.
At B = ±90° (gimbal lock) only A - C (B = +90°) or A + C (B = -90°) is defined; we then report
C = 0 and put the whole angle into A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MM_PER_M = 1000.0
# |sin B| above this is treated as gimbal lock: cos B < ~1.4e-6, where A and C are not separable.
_GIMBAL_COS_B = 1e-6


@dataclass(frozen=True)
class KukaPose:
    """A pose as the KUKA controller writes it: X, Y, Z in mm, A, B, C in degrees."""

    x_mm: float
    y_mm: float
    z_mm: float
    a_deg: float
    b_deg: float
    c_deg: float

    def as_dict(self) -> dict[str, float]:
        """The pose as ``{"x", "y", "z"}`` (mm) and ``{"a", "b", "c"}`` (degrees)."""
        return {
            "x": self.x_mm,
            "y": self.y_mm,
            "z": self.z_mm,
            "a": self.a_deg,
            "b": self.b_deg,
            "c": self.c_deg,
        }


def rotation_from_abc(a_deg: float, b_deg: float, c_deg: float) -> np.ndarray:
    """3x3 rotation ``Rz(A) · Ry(B) · Rx(C)`` from KUKA angles in degrees."""
    a, b, c = (math.radians(v) for v in (a_deg, b_deg, c_deg))
    ca, sa = math.cos(a), math.sin(a)
    cb, sb = math.cos(b), math.sin(b)
    cc, sc = math.cos(c), math.sin(c)
    return np.array(
        [
            [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
            [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
            [-sb, cb * sc, cb * cc],
        ],
        dtype=np.float64,
    )


def matrix_from_kuka(
    x_mm: float, y_mm: float, z_mm: float, a_deg: float, b_deg: float, c_deg: float
) -> np.ndarray:
    """4x4 homogeneous matrix (translation in metres) from a KUKA pose in mm and degrees."""
    values = (x_mm, y_mm, z_mm, a_deg, b_deg, c_deg)
    if not all(math.isfinite(float(v)) for v in values):
        raise ValueError(f"KUKA pose has a non-finite component: {values}")
    T = np.eye(4)
    T[:3, :3] = rotation_from_abc(a_deg, b_deg, c_deg)
    T[:3, 3] = np.array([x_mm, y_mm, z_mm], dtype=np.float64) / MM_PER_M
    return T


def abc_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """KUKA A, B, C in degrees from a 3x3 rotation; C = 0 at gimbal lock (B = ±90°)."""
    R = np.asarray(R, dtype=np.float64)
    cos_b = math.hypot(R[0, 0], R[1, 0])
    b = math.atan2(-R[2, 0], cos_b)
    if cos_b > _GIMBAL_COS_B:
        a = math.atan2(R[1, 0], R[0, 0])
        c = math.atan2(R[2, 1], R[2, 2])
    elif R[2, 0] < 0:  # B = +90°: only A - C is defined
        b, a, c = math.pi / 2, math.atan2(R[1, 2], R[1, 1]), 0.0
    else:  # B = -90°: only A + C is defined
        b, a, c = -math.pi / 2, math.atan2(-R[1, 2], R[1, 1]), 0.0
    return math.degrees(a), math.degrees(b), math.degrees(c)


def kuka_from_matrix(T: np.ndarray) -> KukaPose:
    """KUKA pose (mm, degrees) from a 4x4 homogeneous matrix with translation in metres."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"expected a finite 4x4 matrix, got shape {T.shape}")
    a, b, c = abc_from_rotation(T[:3, :3])
    x, y, z = (float(v) * MM_PER_M for v in T[:3, 3])
    return KukaPose(x, y, z, a, b, c)

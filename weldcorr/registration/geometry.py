"""Small rigid-motion and point-cloud helpers shared by the registration modules (metres)."""

from __future__ import annotations

import math

import numpy as np

from weldcorr.filters.voxel import voxel_means

_EYE3 = np.eye(3)  # read only: every rotation adds onto it
_EYE3.setflags(write=False)


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices: (..., 3) -> (..., 3, 3) with skew(a) @ b = a x b."""
    if v.ndim == 1:  # the common case, in every solver step: no stacking
        x, y, w = float(v[0]), float(v[1]), float(v[2])
        return np.array([[0.0, -w, y], [w, 0.0, -x], [-y, x, 0.0]])
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def cross_rows(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Row-wise cross products of two (N, 3) arrays; ``np.cross`` without its axis handling.
    ``out``: an (N, 3) array (or view) to write them into."""
    if out is None:
        out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def row_norms(v: np.ndarray) -> np.ndarray:
    """Euclidean length of each row of an (N, 3) array."""
    return np.sqrt(np.einsum("ij,ij->i", v, v))


def vector_norm(v: np.ndarray) -> float:
    """``float(np.linalg.norm(v))`` bit for bit; for a 1-D float64 array (the solvers' steps)
    sqrt(v . v) as numpy computes it there, without its argument handling."""
    if isinstance(v, np.ndarray) and v.dtype == np.float64 and v.ndim == 1:
        return math.sqrt(float(v.dot(v)))
    return float(np.linalg.norm(v))


def rotation_from_vector(omega: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vector (radians) -> 3x3 rotation matrix."""
    theta = vector_norm(omega)
    if theta < 1e-12:
        return _EYE3 + skew(omega)
    k = skew(omega / theta)
    return _EYE3 + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


def rotation_onto_z(up) -> np.ndarray:
    """The smallest rotation (3x3) that turns the direction ``up`` onto +z; identity for +z."""
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    axis = np.array([u[1], -u[0], 0.0])  # u x z
    s, c = float(np.linalg.norm(axis)), float(u[2])
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])  # half a turn about x
    return rotation_from_vector(axis / s * np.arctan2(s, c))


def twist_to_matrix(delta: np.ndarray) -> np.ndarray:
    """A left increment (omega, v) -> 4x4 [R(omega), v]; exact to first order."""
    T = np.eye(4)
    T[:3, :3] = rotation_from_vector(delta[:3])
    T[:3, 3] = delta[3:]
    return T


def translation(t: np.ndarray) -> np.ndarray:
    """4x4 pure translation."""
    T = np.eye(4)
    T[:3, 3] = t
    return T


def transform(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) points."""
    return pts @ T[:3, :3].T + T[:3, 3]


def voxel_downsample(
    pts: np.ndarray, voxel: float, normals: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Mean point (and renormalized mean normal) per voxel on the grid anchored at the cloud's
    lowest corner (``weldcorr.filters.voxel``); voxel <= 0 returns the input."""
    return voxel_means(pts, voxel, normals, anchor="cloud")


def radius_of_gyration(pts: np.ndarray) -> float:
    """RMS distance of the points from their centroid (metres)."""
    return float(np.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1))))

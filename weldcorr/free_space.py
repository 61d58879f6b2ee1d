"""Free-space check: does the camera see *through* the part where the found pose puts it?

Fitness counts model points with a scene point nearby; a pose turned a few degrees off can
still match most of a part's large faces. What such a pose cannot explain is a pixel where the
model says "surface at 0.9 m" and the camera measured the table at 1.0 m: the camera saw through
the place the model occupies. Occlusion (a clamp in front) puts measurements in front of the
model, never behind it, so a violation is evidence against the pose (the free-space test of
model-based verification). Camera coordinates, metres; organized frames only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FreeSpace:
    """``share`` of the ``observed`` model points the camera saw through (NaN: not checked)."""

    share: float
    observed: int
    violations: int

    @classmethod
    def unknown(cls) -> FreeSpace:
        return cls(float("nan"), 0, 0)


def free_space_violation(points_base: np.ndarray, normals_base: np.ndarray,
                         T_base_camera: np.ndarray, intrinsics, frame_cam: np.ndarray,
                         tolerance_m: float, max_incidence_deg: float = 70.0) -> FreeSpace:
    """Model points (base frame, at the found pose, visible to the camera) whose pixel in the
    organized ``frame_cam`` (H, W, 3, camera coordinates, NaN = no return) holds a depth more
    than ``tolerance_m`` beyond them. Points seen more obliquely than ``max_incidence_deg``
    (noisy depth) and points whose pixel has no return are not counted."""
    T_cb = np.linalg.inv(np.asarray(T_base_camera, dtype=float))
    p = np.asarray(points_base, dtype=float) @ T_cb[:3, :3].T + T_cb[:3, 3]
    n = np.asarray(normals_base, dtype=float) @ T_cb[:3, :3].T
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = -np.einsum("ij,ij->i", n, p) / np.linalg.norm(p, axis=1)
    u, v, inside = intrinsics.project(p)  # in front of the camera and in the image
    z = p[:, 2]
    idx = np.flatnonzero(inside & (cos > np.cos(np.radians(max_incidence_deg))))
    z_meas = np.asarray(frame_cam)[np.rint(v[idx]).astype(int), np.rint(u[idx]).astype(int), 2]
    seen = np.isfinite(z_meas)
    observed = int(np.count_nonzero(seen))
    violations = int(np.count_nonzero(z_meas[seen] > z[idx][seen] + tolerance_m))
    if observed == 0:
        return FreeSpace.unknown()
    return FreeSpace(violations / observed, observed, violations)

"""Which model points a camera at ``viewpoint`` sees at a given pose: facing it and not hidden.

The model samples come from the surfaces visible at the nominal pose; once the part has moved
(a large yaw, a long shift) some of them are hidden by the part itself and would pull the fit
towards whatever scene surface lies near them. ``visible_mask`` is a point z-buffer: the
directions from the viewpoint are binned at ``resolution_rad``, and a point is hidden when a
point in its bin lies more than ``margin_m`` nearer the camera.
"""

from __future__ import annotations

import numpy as np


def facing_mask(pts: np.ndarray, normals: np.ndarray, viewpoint: np.ndarray,
                max_incidence_deg: float = 90.0) -> np.ndarray:
    """Points whose normal faces ``viewpoint`` at an incidence below ``max_incidence_deg``."""
    ray = np.asarray(viewpoint, dtype=float) - pts
    cos = np.einsum("ij,ij->i", normals, ray) / np.maximum(np.linalg.norm(ray, axis=1), 1e-12)
    return cos > np.cos(np.radians(max_incidence_deg))


def unoccluded_mask(pts: np.ndarray, viewpoint: np.ndarray, resolution_rad: float,
                    margin_m: float) -> np.ndarray:
    """Points with no other point in their direction bin nearer the viewpoint by ``margin_m``.

    The margin must exceed the depth span of one bin on an oblique surface
    (bin width x tan(incidence)), or the surface would hide itself.
    """
    ray = pts - np.asarray(viewpoint, dtype=float)
    depth = np.linalg.norm(ray, axis=1)
    axis = ray.mean(axis=0)
    axis /= np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    d = ray / depth[:, None]
    along = d @ axis
    u = np.floor(np.arctan2(d @ e1, along) / resolution_rad).astype(np.int64)
    v = np.floor(np.arctan2(d @ e2, along) / resolution_rad).astype(np.int64)
    u -= u.min()
    v -= v.min()
    keys = u * (int(v.max()) + 2) + v
    order = np.argsort(keys)
    uniq, first = np.unique(keys[order], return_index=True)
    nearest = np.minimum.reduceat(depth[order], first)
    closest = nearest[np.searchsorted(uniq, keys)]
    return depth <= closest + margin_m


def visible_mask(pts: np.ndarray, normals: np.ndarray, viewpoint: np.ndarray,
                 resolution_rad: float = 0.006, margin_m: float = 0.03) -> np.ndarray:
    """Points facing ``viewpoint`` and not hidden behind others (both in the same frame)."""
    mask = facing_mask(pts, normals, viewpoint)
    if np.count_nonzero(mask) > 10:
        idx = np.flatnonzero(mask)
        mask[idx] = unoccluded_mask(pts[idx], viewpoint, resolution_rad, margin_m)
    return mask

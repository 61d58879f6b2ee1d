"""Which model points a camera at ``viewpoint`` sees at a given pose: facing it and not hidden.

The model samples come from the surfaces visible at the nominal pose; once the part has moved
(a large yaw, a long shift) some of them are hidden by the part itself and would pull the fit
towards whatever scene surface lies near them. ``visible_mask`` is a point z-buffer: the
directions from the viewpoint are binned at ``resolution_rad``, and a point is hidden when a
point in its bin lies more than ``margin_m`` nearer the camera. ``hidden_mask`` asks the same
of a fitted model against the measured scene.
"""

from __future__ import annotations

import numpy as np


def facing_mask(pts: np.ndarray, normals: np.ndarray, viewpoint: np.ndarray,
                max_incidence_deg: float = 90.0) -> np.ndarray:
    """Points whose normal faces ``viewpoint`` at an incidence below ``max_incidence_deg``."""
    ray = np.asarray(viewpoint, dtype=float) - pts
    cos = np.einsum("ij,ij->i", normals, ray) / np.maximum(np.linalg.norm(ray, axis=1), 1e-12)
    return cos > np.cos(np.radians(max_incidence_deg))


def _direction_bins(rays: np.ndarray, axis: np.ndarray, resolution_rad: float) -> np.ndarray:
    """Integer (u, v) bins (K, 2) of the directions of ``rays`` (K, 3) about ``axis`` (unit)."""
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    d = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    along = d @ axis
    u = np.floor(np.arctan2(d @ e1, along) / resolution_rad)
    v = np.floor(np.arctan2(d @ e2, along) / resolution_rad)
    return np.stack([u, v], axis=1).astype(np.int64)


def _nearest_per_bin(bins: np.ndarray, depth: np.ndarray, query_bins: np.ndarray) -> np.ndarray:
    """The least ``depth`` among the points in each of ``query_bins`` (inf for an empty bin)."""
    lo = np.minimum(bins.min(axis=0), query_bins.min(axis=0))
    span = int(max(bins[:, 1].max(), query_bins[:, 1].max()) - lo[1]) + 2
    keys = (bins[:, 0] - lo[0]) * span + (bins[:, 1] - lo[1])
    qkeys = (query_bins[:, 0] - lo[0]) * span + (query_bins[:, 1] - lo[1])
    order = np.argsort(keys)
    uniq, first = np.unique(keys[order], return_index=True)
    nearest = np.minimum.reduceat(depth[order], first)
    at = np.clip(np.searchsorted(uniq, qkeys), 0, len(uniq) - 1)
    return np.where(uniq[at] == qkeys, nearest[at], np.inf)


def unoccluded_mask(pts: np.ndarray, viewpoint: np.ndarray, resolution_rad: float,
                    margin_m: float) -> np.ndarray:
    """Points with no other point in their direction bin nearer the viewpoint by ``margin_m``.

    The margin must exceed the depth span of one bin on an oblique surface
    (bin width x tan(incidence)), or the surface would hide itself.
    """
    ray = pts - np.asarray(viewpoint, dtype=float)
    depth = np.linalg.norm(ray, axis=1)
    axis = ray.mean(axis=0)
    bins = _direction_bins(ray, axis / np.linalg.norm(axis), resolution_rad)
    return depth <= _nearest_per_bin(bins, depth, bins) + margin_m


def hidden_mask(pts: np.ndarray, occluders: np.ndarray, viewpoint: np.ndarray,
                resolution_rad: float, margin_m: float) -> np.ndarray:
    """Points (N, 3) behind ``occluders`` (M, 3) as seen from ``viewpoint`` (all in one frame,
    metres): an occluder in the point's direction bin (``resolution_rad`` wide) lies more than
    ``margin_m`` nearer the viewpoint. For a fitted model against the measured scene: the
    samples a clamp or another part stands in front of, which the camera could not measure."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    occ = np.asarray(occluders, dtype=float).reshape(-1, 3)
    if not len(pts) or not len(occ):
        return np.zeros(len(pts), dtype=bool)
    vp = np.asarray(viewpoint, dtype=float)
    ray, oray = pts - vp, occ - vp
    axis = ray.mean(axis=0)
    axis /= np.linalg.norm(axis)
    nearest = _nearest_per_bin(_direction_bins(oray, axis, resolution_rad),
                               np.linalg.norm(oray, axis=1),
                               _direction_bins(ray, axis, resolution_rad))
    return np.linalg.norm(ray, axis=1) > nearest + margin_m


def visible_mask(pts: np.ndarray, normals: np.ndarray, viewpoint: np.ndarray,
                 resolution_rad: float = 0.006, margin_m: float = 0.03) -> np.ndarray:
    """Points facing ``viewpoint`` and not hidden behind others (both in the same frame)."""
    mask = facing_mask(pts, normals, viewpoint)
    if np.count_nonzero(mask) > 10:
        idx = np.flatnonzero(mask)
        mask[idx] = unoccluded_mask(pts[idx], viewpoint, resolution_rad, margin_m)
    return mask

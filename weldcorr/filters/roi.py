"""Region of interest: keep the points inside the part's nominal bounding box plus a margin.

Cropping first is what makes the later stages fast (the published system's authors named a
missing ROI as the cause of its slowness). Base frame, metres.
"""

from __future__ import annotations

import numpy as np


def roi_bounds(model_points: np.ndarray, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box (lo, hi) around the model's nominal points, grown by ``margin_m``."""
    pts = np.asarray(model_points, dtype=np.float64)
    return pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m


def box_mask(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which points (N, 3) have lo <= p <= hi in every coordinate (False for NaN points)."""
    pts = np.asarray(points)
    inside = np.ones(len(pts), dtype=bool)
    for k in range(3):  # column by column: cheaper than a (N, 3) comparison and all()
        col = pts[:, k]
        inside &= (col >= lo[k]) & (col <= hi[k])
    return inside


def crop_box(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The points (N, 3) with lo <= p <= hi in every coordinate (NaN points are dropped)."""
    pts = np.asarray(points)
    return pts[box_mask(pts, lo, hi)]


def camera_box(lo: np.ndarray, hi: np.ndarray, T_base_camera: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box in camera coordinates that holds the base-frame box lo..hi.

    Cropping camera points to it first (cheap, before any transform) keeps a superset of the
    points the base-frame crop keeps.
    """
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    T_camera_base = np.linalg.inv(np.asarray(T_base_camera, dtype=np.float64))
    cam = corners @ T_camera_base[:3, :3].T + T_camera_base[:3, 3]
    return cam.min(axis=0), cam.max(axis=0)

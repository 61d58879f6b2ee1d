"""Removal of the supporting plane (table, fixture plate) by RANSAC (Open3D ``segment_plane``).

A plane counts as the support only if it is close to the expected orientation (base z up by
default) and passes near the part's nominal bottom, so a large flat face of the part itself is
never mistaken for the table; such a plane is set aside and the search goes on. The support
found is refit by least squares to all points near it until that set settles, so the same
points give the same plane (Open3D's RANSAC is not repeatable). Points on the support and on
its far side are removed. Base frame, metres.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from weldcorr.config.pipeline import PlaneConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Plane:
    """A plane n . p + d = 0 with unit normal n pointing to the part's side."""

    normal: np.ndarray
    d: float
    inliers: int

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (metres) of (N, 3) points, positive on the part's side."""
        return points @ self.normal + self.d


def _fit(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through points: (unit normal, d)."""
    c = points.mean(axis=0)
    X = points - c
    _, vectors = np.linalg.eigh(X.T @ X)  # ascending: the normal is the least spread
    n = vectors[:, 0]
    return n, -float(n @ c)


def _near(points: np.ndarray, n: np.ndarray, d: float, distance_m: float) -> np.ndarray:
    """|points . n + d| <= distance_m, in place on one array."""
    dist = points @ n
    dist += d
    np.abs(dist, out=dist)
    return dist <= distance_m


def _settle(points: np.ndarray, n: np.ndarray, d: float, distance_m: float,
            rounds: int = 10) -> tuple[np.ndarray, float, int]:
    """Refit the plane by least squares to all ``points`` within ``distance_m`` until that set
    stops changing: (unit normal, d, inlier count), the normal's side kept.

    Open3D's RANSAC is not repeatable (its threads draw in any order, whatever the seed), and
    its plane comes from a subsample; the settled plane is the same from any nearby start, so the
    same frames give the same correction.
    """
    inl = _near(points, n, d, distance_m)
    for _ in range(rounds):
        if np.count_nonzero(inl) < 3:
            break
        n2, d2 = _fit(points[inl])
        if float(n2 @ n) < 0:
            n2, d2 = -n2, -d2
        n, d = n2, d2
        now = _near(points, n, d, distance_m)
        if np.array_equal(now, inl):
            break
        inl = now
    return n, d, int(np.count_nonzero(inl))


def find_support_plane(
    points: np.ndarray,
    cfg: PlaneConfig | None = None,
    reference_point: np.ndarray | None = None,
    part_point: np.ndarray | None = None,
    max_ransac_points: int = 5000,
    min_inlier_share: float = 0.05,
) -> Plane | None:
    """The supporting plane among ``points`` or None (settings: ``cfg``, the
    ``[filters.plane]`` section; its ``enabled`` is the caller's to read).

    ``reference_point``: where the support should pass (the part's nominal bottom centre);
    ``part_point``: a point on the part's side (its nominal centre) that orients the normal.
    """
    import open3d as o3d

    cfg = cfg or PlaneConfig()
    distance_m, iterations, expected_normal = cfg.distance_m, cfg.iterations, cfg.normal
    max_tilt_deg, max_offset_m, attempts, seed = (cfg.max_tilt_deg, cfg.max_offset_m,
                                                  cfg.attempts, cfg.seed)
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 50:
        return None
    rng = np.random.default_rng(seed)
    cand = pts if len(pts) <= max_ransac_points else pts[rng.choice(len(pts), max_ransac_points,
                                                                      replace=False)]
    o3d.utility.random.seed(seed)
    cos_tilt = math.cos(math.radians(max_tilt_deg))
    # the shares below are of the draw: of all points, a cloud of over 100 000 would leave no
    # attempt at all
    drawn = len(cand)
    for attempt in range(attempts):
        if len(cand) < max(50, min_inlier_share * drawn):
            break
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cand))
        model, idx = cloud.segment_plane(distance_m, 3, iterations)
        idx = np.asarray(idx, dtype=np.int64)
        if len(idx) < min_inlier_share * len(cand):
            break
        n, d = _fit(cand[idx])
        if part_point is not None:
            if float(np.dot(n, part_point) + d) < 0:
                n, d = -n, -d
        elif expected_normal is not None and float(n @ np.asarray(expected_normal)) < 0:
            n, d = -n, -d
        ok = True
        if expected_normal is not None:
            e = np.asarray(expected_normal, dtype=np.float64)
            ok &= abs(float(n @ e)) / float(np.linalg.norm(e)) >= cos_tilt
        if reference_point is not None:
            ok &= abs(float(n @ np.asarray(reference_point) + d)) <= max_offset_m
        if ok:
            n, d, count = _settle(pts, n, d, distance_m)
            log.debug("support plane n=%s d=%.4f (%d points, attempt %d)", n, d, count, attempt)
            return Plane(n, d, count)
        log.debug("plane n=%s d=%.4f is not the support; set aside", n, d)
        keep = np.ones(len(cand), dtype=bool)
        keep[idx] = False
        cand = cand[keep]
    return None


def plane_mask(points: np.ndarray, plane: Plane | None, distance_m: float) -> np.ndarray:
    """Which points lie more than ``distance_m`` above the plane (on the part's side); all
    without a plane."""
    if plane is None:
        return np.ones(len(points), dtype=bool)
    return plane.signed_distance(points) > distance_m


def remove_plane(points: np.ndarray, plane: Plane | None, distance_m: float) -> np.ndarray:
    """The points more than ``distance_m`` above the plane (on the part's side)."""
    return points[plane_mask(points, plane, distance_m)]

"""Fit quality of a final pose: fitness, inlier RMSE, constraint of the point-to-plane fit."""

from __future__ import annotations

import numpy as np

from weldcorr.neighbours import NearestIndex
from weldcorr.registration.geometry import radius_of_gyration, transform
from weldcorr.registration.result import AXES, DIRECTIONS, Constraint


def fitness_rmse(
    model_pts: np.ndarray, model_normals: np.ndarray, tree: NearestIndex, T: np.ndarray,
    tolerance_m: float,
) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Share of moved model points with a scene point within ``tolerance_m``, and the inliers'
    RMS point-to-plane distance (scene point from the model's tangent plane, metres).

    Also returns the inlier mask and the nearest scene index of each model point.
    """
    p = transform(T, model_pts)
    d, idx = tree.query(p, distance_upper_bound=tolerance_m)
    inl = np.isfinite(d)
    n = int(np.count_nonzero(inl))
    fitness = n / len(model_pts) if len(model_pts) else 0.0
    rmse = float("nan")
    if n:
        q = tree.data[idx[inl]]
        r = np.einsum("ij,ij->i", model_normals[inl] @ T[:3, :3].T, p[inl] - q)
        rmse = float(np.sqrt(np.mean(r**2)))
    return float(fitness), rmse, inl, idx


def inlier_mask(model_pts: np.ndarray, tree: NearestIndex, T: np.ndarray,
                tolerance_m: float) -> np.ndarray:
    """Which moved model points have a scene point within ``tolerance_m`` (K,) bool: the
    inliers ``inlier_share`` counts, for probes that count what changes."""
    if not len(model_pts):
        return np.zeros(0, dtype=bool)
    d, _ = tree.query(transform(T, model_pts), distance_upper_bound=tolerance_m)
    return np.isfinite(d)


def inlier_share(model_pts: np.ndarray, tree: NearestIndex, T: np.ndarray,
                 tolerance_m: float) -> float:
    """The fitness of ``fitness_rmse`` alone (share of moved model points with a scene point
    within ``tolerance_m``), without the RMSE: for probes of many poses."""
    if not len(model_pts):
        return 0.0
    d, _ = tree.query(transform(T, model_pts), distance_upper_bound=tolerance_m)
    return float(np.count_nonzero(np.isfinite(d)) / len(model_pts))


def constraint_of_fit(
    model_pts: np.ndarray,
    model_normals: np.ndarray,
    T: np.ndarray,
    inliers: np.ndarray,
    threshold: float,
) -> Constraint:
    """Normalized information matrix of the point-to-plane fit on the inliers (see ``Constraint``).

    Rotations are about the model's centroid (moved by T), scaled by its radius of gyration.
    """
    if np.count_nonzero(inliers) < 6:
        return Constraint.unknown(threshold)
    p = transform(T, model_pts[inliers])
    n = model_normals[inliers] @ T[:3, :3].T
    radius = radius_of_gyration(p)
    J = np.hstack([np.cross(p - p.mean(axis=0), n) / radius, n])
    H = J.T @ J / len(p)
    values, vectors = np.linalg.eigh(H)
    values = np.clip(values, 0.0, None)
    cov = np.linalg.pinv(H, rcond=1e-12, hermitian=True)
    per_axis = tuple(float(1.0 / v) if v > 0 else 0.0 for v in np.diag(cov))
    per_axis = tuple(min(a, float(H[i, i])) for i, a in enumerate(per_axis))
    weak = tuple(name_direction(vectors[:, i]) for i in range(6) if values[i] < threshold)
    return Constraint(
        eigenvalues=tuple(float(v) for v in values),
        eigenvectors=vectors,
        per_axis=per_axis,
        weak=weak,
        radius_m=radius,
        threshold=threshold,
        n_points=len(p),
        centre_m=p.mean(axis=0),
    )


def name_direction(v: np.ndarray) -> str:
    """Human name of a 6-vector (scaled rotation, translation): 'rotation about z', ...

    The larger of the two parts names the motion; an axis is named when it holds over 90 % of
    that part, otherwise the unit direction is printed.
    """
    rot, trans = v[:3], v[3:]
    if np.linalg.norm(rot) >= np.linalg.norm(trans):
        part, word = rot, "rotation about"
    else:
        part, word = trans, "translation along"
    u = part / np.linalg.norm(part)
    k = int(np.argmax(np.abs(u)))
    if u[k] ** 2 >= 0.9:
        return f"{word} {AXES[k]}"
    u = u if u[k] > 0 else -u
    return f"{word} ({u[0]:+.2f}, {u[1]:+.2f}, {u[2]:+.2f})"


__all__ = ["fitness_rmse", "inlier_mask", "inlier_share", "constraint_of_fit", "name_direction",
           "DIRECTIONS"]

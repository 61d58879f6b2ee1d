"""How well a simulated camera can hold a part's pose: the information its depth pixels carry.

For a camera pose, the part (and what stands in front of it) is ray-cast once without noise.
Every pixel that sees the part measures range along its ray with the noise model's standard
deviation ``sigma_m(z, incidence)``, averaged over the frames that return (the dropout ramp at
grazing incidence takes some away). Its distance from the part's surface moves by
``n . (omega x h + v)`` for a small motion (omega, v) of the part about its centre, and by
``cos(incidence)`` times the range error, so the pixel adds ``J^T J / sigma_n^2`` with
``J = [h x n, n]`` and ``sigma_n = sigma_range cos(incidence) / sqrt(frames)``. The inverse of
the sum is the smallest covariance any unbiased estimator from these pixels reaches (the
Cramér-Rao bound): outlines, flying pixels and filters are not in it, so real fits come out a
little worse. Base frame, metres, radians; rotations about base axes through the part's centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from cad.camera import Intrinsics, NoiseModel
from cad.raycast import cast, raycasting_scene


@dataclass(frozen=True)
class PoseInformation:
    """The bound for one camera pose: ``covariance`` (6x6, twist (omega, v) about ``centre_m``,
    base axes; inf in the rows and columns of coordinates a free direction moves), the pixels
    on the part, and figures in the robot's units. What it means for the part's vertices is
    ``weldcorr.registration.uncertainty.from_covariance``, the one mapping the fit's own
    uncertainty uses too."""

    covariance: np.ndarray
    centre_m: np.ndarray
    pixels: int

    @property
    def rotation_sd_deg(self) -> np.ndarray:
        """1-sigma rotation about base x, y, z through the centre (degrees)."""
        return np.degrees(np.sqrt(np.diag(self.covariance)[:3]))

    @property
    def translation_sd_mm(self) -> np.ndarray:
        """1-sigma translation along base x, y, z (millimetres)."""
        return np.sqrt(np.diag(self.covariance)[3:]) * 1e3


def pose_information(part: trimesh.Trimesh, T_base_camera: np.ndarray,
                     intrinsics: Intrinsics | None = None, noise: NoiseModel | None = None,
                     frames: int = 5, others: list[trimesh.Trimesh] | None = None,
                     max_incidence_deg: float = 88.0) -> PoseInformation:
    """The Cramér-Rao bound of the part's pose (base frame, metres) seen by one camera.

    ``others`` (e.g. clamps) can hide the part; ``frames`` are averaged per pixel; pixels seen
    beyond ``max_incidence_deg`` are left out, like the registration's ray step.
    """
    K = intrinsics or Intrinsics.kinect_v2()
    nm = noise or NoiseModel.kinect_v2()
    T = np.asarray(T_base_camera, dtype=float)
    rays_cam = K.pixel_rays()
    dirs = rays_cam @ T[:3, :3].T
    scene = raycasting_scene([part, *(others or [])])
    t_hit, normals, geometry = cast(scene, T[:3, 3].astype(np.float32),
                                    dirs.astype(np.float32))
    on_part = np.isfinite(t_hit) & (geometry == 0)
    t, d = t_hit[on_part].astype(float), dirs[on_part]
    n = normals[on_part].astype(float)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    cos = np.abs(np.einsum("ij,ij->i", n, d))
    keep = cos > math.cos(math.radians(max_incidence_deg))
    t, d, n, cos = t[keep], d[keep], n[keep], cos[keep]
    incidence = np.arccos(np.clip(cos, 0.0, 1.0))
    z = t * rays_cam[on_part][keep][:, 2]  # depth along the optical axis
    returns = frames * (1.0 - nm.dropout_probability(incidence))
    sigma_n = nm.sigma_m(z, incidence) * cos / np.sqrt(np.maximum(returns, 1e-9))
    w = np.where(returns >= 1.0, 1.0 / np.maximum(sigma_n, 1e-9) ** 2, 0.0)
    centre = np.asarray(part.vertices, dtype=float).mean(axis=0)
    h = T[:3, 3] + t[:, None] * d - centre
    J = np.hstack([np.cross(h, n), n])
    return PoseInformation(covariance_of(J.T @ (J * w[:, None])), centre,
                           int(np.count_nonzero(w)))


def covariance_of(H: np.ndarray) -> np.ndarray:
    """inv(H) (H symmetrized) on the directions H holds; a coordinate with a part in a
    direction it does not hold (eigenvalue below 1e-9 of the trace: nothing the camera sees
    moves) gets inf. Also ``weldcorr plan``'s."""
    H = 0.5 * (np.asarray(H, dtype=float) + np.asarray(H, dtype=float).T)
    lam, U = np.linalg.eigh(H)
    held = lam > 1e-9 * max(float(np.trace(H)), 1e-300)
    cov = (U[:, held] / lam[held]) @ U[:, held].T
    free = np.sum(U[:, ~held] ** 2, axis=1) > 1e-6
    cov[free, :] = np.inf
    cov[:, free] = np.inf
    return cov

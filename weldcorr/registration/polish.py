"""The refinements after a local ICP fit: visibility, then the mesh (closest points, then rays).

``polish`` takes a fit of the local ICP and returns it refined, with the model samples still
visible at it and, where the ray refinement ran, the uncertainty its measured points predict.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from weldcorr.config.registration import LocalConfig, RegistrationConfig
from weldcorr.model_view import Resample, validated_samples
from weldcorr.registration.geometry import transform
from weldcorr.registration.native import LocalFit, register_native
from weldcorr.registration.rays import information_along_rays, refine_along_rays, with_sensor
from weldcorr.registration.surface import MeshSurface, refine_to_surface
from weldcorr.registration.uncertainty import Uncertainty, from_information
from weldcorr.registration.visibility import visible_mask

if TYPE_CHECKING:
    from weldcorr.observation import RayPoints
    from weldcorr.sensor import SensorModel

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Problem:
    """One registration's inputs as the refinements and the judging read them (base frame):
    the model samples ``P``, ``N`` (subsampled), the scene ``Q``, the camera centre, the mesh
    surface (None: no mesh step), the ray refinement's points, the resample hook, the settings."""

    P: np.ndarray
    N: np.ndarray
    Q: np.ndarray
    viewpoint: np.ndarray | None
    surface: MeshSurface | None
    rays: RayPoints
    resample: Resample | None
    cfg: RegistrationConfig
    inflation: float = 1.0  # the sensor model's: the covariance is multiplied by it
    sensor: SensorModel | None = None  # the capture's noise (the fitness-peak probes read it)

    @property
    def rays_due(self) -> bool:
        """Whether a polished fit gets the ray refinement, and with it an uncertainty."""
        return (self.surface is not None and self.cfg.rays.enabled
                and self.viewpoint is not None)


@dataclass(frozen=True, eq=False)
class Polished:
    """A refined fit, the model samples it was judged on and its predicted uncertainty."""

    fit: LocalFit
    P: np.ndarray
    N: np.ndarray
    uncertainty: Uncertainty


def step_size(T_a: np.ndarray, T_b: np.ndarray, P: np.ndarray) -> float:
    """Largest displacement (m) of the points P between poses T_a and T_b."""
    D = T_b @ np.linalg.inv(T_a)
    moved = P @ T_a[:3, :3].T + T_a[:3, 3]
    return float(np.max(np.linalg.norm(moved @ (D[:3, :3] - np.eye(3)).T + D[:3, 3], axis=1)))


def _finest(cfg: LocalConfig) -> LocalConfig:
    return cfg.model_copy(update={"schedule": cfg.schedule[-1:]})


def _fresh_samples(pb: Problem, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The samples visible with the part at T, drawn afresh (at most ``max_model_points``)."""
    P2, N2 = validated_samples(*pb.resample(T))
    limit = pb.cfg.local.max_model_points
    if len(P2) > limit:
        pick = np.random.default_rng(1).choice(len(P2), limit, replace=False)
        P2, N2 = P2[pick], N2[pick]
    return P2, N2


def refine_visible(fit: LocalFit, pb: Problem) -> tuple[LocalFit, np.ndarray, np.ndarray]:
    """Model samples still visible at the found pose, and the fine levels re-run with them.

    With a resample hook the samples are drawn afresh for the found pose (exact, from the mesh),
    when more than ``visibility.resample_min_hidden`` of the nominal ones are hidden there, for
    up to ``visibility.resample_rounds`` rounds (ending early once the pose settles); otherwise
    the point z-buffer drops the hidden ones. Returns (fit, P, N); unchanged when nothing is
    hidden (over 98 % of the samples kept) and no resampling is due.
    """
    vc, P, N = pb.cfg.visibility, pb.P, pb.N
    if pb.viewpoint is None or not vc.enabled or not np.isfinite(fit.T).all():
        return fit, P, N
    moved = P @ fit.T[:3, :3].T + fit.T[:3, 3]
    keep = visible_mask(moved, N @ fit.T[:3, :3].T, pb.viewpoint, vc.resolution_rad,
                        vc.margin_m)
    hidden = 1.0 - np.count_nonzero(keep) / len(P)
    use_resample = pb.resample is not None and hidden > vc.resample_min_hidden
    if not use_resample and (hidden <= 0.02 or np.count_nonzero(keep) < 10):
        return fit, P, N
    fine = pb.cfg.local.model_copy(update={"schedule": pb.cfg.local.schedule[-2:],
                                           "centroid_start": False})
    rounds = vc.resample_rounds if use_resample else 1
    P2, N2 = P[keep], N[keep]
    for k in range(rounds):
        if use_resample:
            P2, N2 = _fresh_samples(pb, fit.T)
        refit = register_native(P2, N2, pb.Q, fine if k == 0 else _finest(fine),
                                pb.cfg.solver, fit.T, pb.viewpoint)
        step = step_size(fit.T, refit.T, P2)
        fit = LocalFit(refit.T, fit.iterations + refit.iterations, refit.converged)
        log.debug("visibility refine round %d (%s): %d samples, %.1f %% hidden, step %.3f mm",
                  k, "resampled" if use_resample else "z-buffer", len(P2), 100 * hidden,
                  step * 1e3)
        if step < vc.resample_settle_m:
            break
    return fit, P2, N2


def _mesh_steps(pb: Problem):
    """The mesh refinements due, in order: (name, step(T) -> (T, iterations, converged),
    largest change of a model sample it may make)."""
    cfg, surface, steps = pb.cfg, pb.surface, []
    if cfg.surface.enabled:
        steps.append(("surface", lambda T: refine_to_surface(
            surface, pb.Q, T, cfg.surface, cfg.solver, pb.viewpoint), cfg.surface.max_change_m))
    if cfg.rays.enabled and pb.viewpoint is not None:
        steps.append(("ray", lambda T: refine_along_rays(
            surface, pb.rays, pb.viewpoint, T, with_sensor(cfg.rays, pb.sensor), cfg.solver),
            cfg.rays.max_change_m))
    return steps


def polish(fit: LocalFit, pb: Problem) -> Polished:
    """Visibility refinement, then (with a mesh) the closest-point mesh step
    (``surface.enabled``) and, with a viewpoint, the ray step (``rays.enabled``, on the
    problem's ray points). A mesh step that moves a model sample more than its ``max_change_m``
    from the ICP's pose is not used. The uncertainty comes from the rays' information at the
    final pose where the ray step ran; unknown where it could not be used, else not checked."""
    fit, P, N = refine_visible(fit, pb)
    if pb.surface is None or not np.isfinite(fit.T).all():
        return Polished(fit, P, N, Uncertainty.unknown() if pb.rays_due
                        else Uncertainty.not_checked())
    icp, ray_used = fit, False
    for name, step, max_change_m in _mesh_steps(pb):
        T, its, conv = step(fit.T)
        moved = step_size(icp.T, T, P)
        if np.isfinite(T).all() and moved <= max_change_m:
            fit = LocalFit(T, fit.iterations + its, conv)
            ray_used |= name == "ray"
        else:  # a polish that moves the part this far found no better fit: keep the last
            log.info("%s refinement moved the model %.2f mm from the ICP's pose (> %.2f mm): "
                     "not used", name, moved * 1e3, max_change_m * 1e3)
    if not pb.rays_due:
        return Polished(fit, P, N, Uncertainty.not_checked())
    H = None
    if ray_used:
        H = information_along_rays(pb.surface, pb.rays, pb.viewpoint, fit.T,
                                   with_sensor(pb.cfg.rays, pb.sensor), pb.cfg.solver)
    if H is None:
        return Polished(fit, P, N, Uncertainty.unknown())
    return Polished(fit, P, N, from_information(H, pb.surface.centre,
                                                transform(fit.T, pb.surface.vertices),
                                                pb.inflation))

"""The figures of a fit the gates read: fitness, RMSE, constraint, the fitness peak.

``finish`` turns a (polished) fit into a ``RegistrationResult``; ``rough_fitness`` gives the
fitness alone, to choose which global candidates to refine; ``better`` orders two results.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from weldcorr.neighbours import NearestIndex
from weldcorr.registration.geometry import transform
from weldcorr.registration.native import LocalFit
from weldcorr.registration.peak import probe_fit, probe_tolerance_m
from weldcorr.registration.polish import Polished, Problem, _fresh_samples
from weldcorr.registration.quality import (
    constraint_of_fit,
    fitness_rmse,
    inlier_mask,
    inlier_share,
)
from weldcorr.registration.result import Constraint, FitnessPeak, RegistrationResult
from weldcorr.registration.uncertainty import Uncertainty
from weldcorr.registration.visibility import hidden_mask

Accept = Callable[[RegistrationResult], bool]


def _facing(P, N, T, viewpoint, max_incidence_deg: float = 90.0) -> np.ndarray:
    """Model points the camera at ``viewpoint`` can measure once moved by T: facing it, at an
    incidence below ``max_incidence_deg`` (depth cameras lose grazing surfaces). All without
    a viewpoint."""
    if viewpoint is None:
        return np.ones(len(P), dtype=bool)
    p = P @ T[:3, :3].T + T[:3, 3]
    n = N @ T[:3, :3].T
    ray = np.asarray(viewpoint, dtype=float) - p
    cos = np.einsum("ij,ij->i", n, ray) / np.maximum(np.linalg.norm(ray, axis=1), 1e-12)
    return cos > np.cos(np.radians(max_incidence_deg))


def _counted(P, N, T, viewpoint, max_incidence_deg: float = 90.0) -> np.ndarray:
    """The model points a quality figure counts at pose T: those ``_facing`` the camera, or
    all of them when fewer than 10 do."""
    mask = _facing(P, N, T, viewpoint, max_incidence_deg)
    if np.count_nonzero(mask) < 10:
        mask[:] = True
    return mask


def _probed(moved, tree: NearestIndex, pb: Problem) -> np.ndarray:
    """Which counted model samples (``moved``: at the fit, base frame) the fitness-peak probes
    count: all but those the camera could not measure at the fit because a scene point (a
    clamp, another part) lies in front of them (``peak.hidden_margin_m``). Such a sample
    turns into an inlier as a probe slides it out of the occluder's shadow, and that gain would
    flatten the peak of a fit the data hold (see weldcorr/registration/peak.py)."""
    pc = pb.cfg.peak
    keep = np.ones(len(moved), dtype=bool)
    if pb.viewpoint is None or pc.hidden_margin_m <= 0.0 or not len(tree) or not len(moved):
        return keep
    hidden = hidden_mask(moved, tree.data, pb.viewpoint, pc.hidden_resolution_rad,
                         pc.hidden_margin_m)
    if np.count_nonzero(~hidden) < 10:  # nearly all hidden: the figure would mean nothing
        return keep
    return ~hidden


def _peak(T, P, seen_inliers, tree: NearestIndex, constraint: Constraint,
          pb: Problem, keep: np.ndarray) -> FitnessPeak:
    """The fitness peak of the fit T over the counted samples ``P`` the probes may count
    (``keep``: ``_probed``)."""
    tol = probe_tolerance_m(pb.cfg.peak, pb.cfg.quality.fitness_tolerance_m, pb.sensor)
    if tol != pb.cfg.quality.fitness_tolerance_m:
        seen_inliers = inlier_mask(P, tree, T, tol)
    moved = transform(T, P)
    probed = P[keep]

    def inliers_at(T_probe: np.ndarray) -> np.ndarray:  # the probed samples' inliers at a pose
        return inlier_mask(probed, tree, T_probe, tol)

    peak = probe_fit(inliers_at, T, seen_inliers[keep], constraint, moved,
                     pb.cfg.peak.steps_m, pb.cfg.peak.directions)
    return dataclasses.replace(peak, hidden=int(np.count_nonzero(~keep)))


def _least(c: Constraint) -> float:
    """The least eigenvalue of a constraint (-1 where unknown)."""
    values = np.asarray(c.eigenvalues, dtype=float)
    return float(values.min()) if len(values) == 6 and np.isfinite(values).all() else -1.0


def _fresh_constraint(T: np.ndarray, tree: NearestIndex, pb: Problem) -> Constraint:
    """The constraint on samples drawn afresh for the part at T: the samples visible at the
    nominal pose miss a face the correction turns into view (a time-of-flight tframe turned
    14 deg: its end plate at 74-77 deg holds 283 of the ray fit's pairs, 0 of the samples)."""
    qc = pb.cfg.quality
    P, N = _fresh_samples(pb, T)
    facing = _counted(P, N, T, pb.viewpoint)
    _, _, inliers, _ = fitness_rmse(P[facing], N[facing], tree, T, qc.fitness_tolerance_m)
    return constraint_of_fit(P[facing], N[facing], T, inliers, qc.weak_constraint)


def finish(done: Polished, tree: NearestIndex, pb: Problem, method: str, used_global: bool,
           timings: dict[str, float]) -> RegistrationResult:
    """The result of a fit with every figure the gates read."""
    t0 = time.perf_counter()
    fit, P, N, qc = done.fit, done.P, done.N, pb.cfg.quality
    T, centre = fit.T, P.mean(axis=0)
    if not np.isfinite(T).all():
        return RegistrationResult(T, float("nan"), float("nan"), Constraint.unknown(),
                                  method, fit.iterations, used_global, timings, False, centre,
                                  FitnessPeak.unknown(), Uncertainty.unknown())
    # A surface turned away (or seen too obliquely to return light) cannot count against the fit.
    seen = _counted(P, N, T, pb.viewpoint, qc.fitness_max_incidence_deg)
    fitness, rmse, seen_inliers, _ = fitness_rmse(P[seen], N[seen], tree, T,
                                                  qc.fitness_tolerance_m)
    # The constraint counts every matched model point that faces the camera, however obliquely.
    facing = _counted(P, N, T, pb.viewpoint)
    _, _, inliers, _ = fitness_rmse(P[facing], N[facing], tree, T, qc.fitness_tolerance_m)
    constraint = constraint_of_fit(P[facing], N[facing], T, inliers, qc.weak_constraint)
    if constraint.weak and pb.resample is not None:
        constraint = max(constraint, _fresh_constraint(T, tree, pb), key=_least)
    # A sample behind a clamp or another part cannot return light either (the gate decides
    # how many of them it lets go uncounted: gates.max_hidden_share).
    keep = _probed(transform(T, P[seen]), tree, pb)
    visible = float(np.mean(seen_inliers[keep])) if keep.any() else float("nan")
    peak = _peak(T, P[seen], seen_inliers, tree, constraint, pb, keep)
    timings = dict(timings, quality=(time.perf_counter() - t0) * 1e3)
    return RegistrationResult(T, fitness, rmse, constraint, method, fit.iterations, used_global,
                              timings, fit.converged, centre, peak, done.uncertainty,
                              visible_fitness=visible,
                              hidden_share=float(np.mean(~keep)) if len(keep) else float("nan"))


def rough_fitness(fit: LocalFit, tree: NearestIndex, pb: Problem) -> float:
    """The fitness ``finish`` gives the fit (0 for a non-finite one), without its other
    figures: enough to choose which global candidates to refine."""
    T = fit.T
    if not np.isfinite(T).all():
        return 0.0
    qc = pb.cfg.quality
    counted = _counted(pb.P, pb.N, T, pb.viewpoint, qc.fitness_max_incidence_deg)
    return inlier_share(pb.P[counted], tree, T, qc.fitness_tolerance_m)


def better(a: RegistrationResult, b: RegistrationResult, accept: Accept | None) -> bool:
    """True when ``a`` is the better result: accepted first, then fitness, then RMSE."""
    if accept is not None:
        ok_a, ok_b = accept(a), accept(b)
        if ok_a != ok_b:
            return ok_a
    fa, fb = np.nan_to_num(a.fitness, nan=-1.0), np.nan_to_num(b.fitness, nan=-1.0)
    if abs(fa - fb) > 0.01:
        return fa > fb
    return np.nan_to_num(a.rmse_m, nan=np.inf) < np.nan_to_num(b.rmse_m, nan=np.inf)

"""Is the fit a peak of fitness? Probes along the fit's weakest directions.

A pose the data hold sits on a peak of fitness: move the part a few millimetres along any
direction, its weakest included, and fewer model points stay near the scene. A fit that slid
along a weakly held direction into a wrong minimum of the ICP cost does not: moving it on, or
back, along that direction raises fitness. (Seen with the camera at azimuth 260°, 50° from
vertical: a clamp hides the faces that hold a bracket along its length, the fit stops 7-10 mm
along it with every other gate passed, and fitness rises when the part is moved back.)

``fitness_peak`` moves the fitted pose along each of the weakest eigen-directions of the fit's
information matrix (``Constraint``), both ways, far enough that the model's points move by each
step (RMS), and reports the largest fitness gain. Cheap: one nearest-neighbour query per probe,
no refit.

The probes count only the model samples the camera could measure at the fit: ``align`` leaves
out those a scene point stands in front of (``visibility.hidden_mask``: a clamp's shadow) and
moves the same samples with every probe. Counted, the shadowed samples are misses at the fit
and turn into inliers as a probe slides them out into the light; along a part's length that
gain can match what the probe loses at the part's edges, and a fit the data hold then looks
flat. (Seen from the benchmark's camera, azimuth 40°, 40° from vertical: 9 correct brackets
in 480 ±150 mm scenes were refused so.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from weldcorr.registration.geometry import translation, twist_to_matrix
from weldcorr.registration.quality import name_direction
from weldcorr.registration.result import Constraint, FitnessPeak, Probe

if TYPE_CHECKING:
    from weldcorr.config.registration import PeakConfig
    from weldcorr.sensor import SensorModel


def moved_along(T: np.ndarray, direction: np.ndarray, step: float, centre_m: np.ndarray,
                radius_m: float) -> np.ndarray:
    """The pose T moved by ``step`` along a 6-vector ``direction`` of a ``Constraint``.

    ``direction``: rotation (scaled by ``radius_m``) then translation; the rotation is about
    ``centre_m`` (base frame, the fitted model's centroid). Returns M @ T (4x4).
    """
    u = np.asarray(direction, dtype=float) * step
    c = np.asarray(centre_m, dtype=float)
    twist = np.concatenate([u[:3] / radius_m, u[3:]])
    return translation(c) @ twist_to_matrix(twist) @ translation(-c) @ T


def rms_motion(points_m: np.ndarray, direction: np.ndarray, centre_m: np.ndarray,
               radius_m: float) -> float:
    """RMS distance (m) the points move per unit step along ``direction`` (first order)."""
    u = np.asarray(direction, dtype=float)
    d = np.cross(u[:3] / radius_m, np.asarray(points_m) - centre_m) + u[3:]
    return float(np.sqrt(np.mean(np.einsum("ij,ij->i", d, d))))


#: ``PeakConfig.tolerance_m = "auto"``: the probes' inlier distance in units of the capture's
#: noise of one point, and the least one (the scene's 1 mm voxel grid and the model's sampling
#: leave on-surface samples up to about 0.7 mm from the nearest scene point).
PROBE_NOISE_FACTOR = 6.0
PROBE_TOLERANCE_FLOOR_M = 0.0015


def probe_tolerance_m(cfg: PeakConfig, fitness_tolerance_m: float,
                      sensor: SensorModel | None) -> float:
    """The inlier distance of the probes: ``cfg.tolerance_m``, or for ``"auto"`` 6 times the
    capture's noise of one point (``weldcorr.gate_limits.point_noise_mm``), between 1.5 mm and
    the fitness tolerance (the fitness tolerance where no noise is known)."""
    if cfg.tolerance_m != "auto":
        return float(cfg.tolerance_m)
    from weldcorr.gate_limits import point_noise_mm

    noise = point_noise_mm(sensor)
    if noise is None:
        return fitness_tolerance_m
    return min(fitness_tolerance_m, max(PROBE_TOLERANCE_FLOOR_M,
                                        PROBE_NOISE_FACTOR * noise * 1e-3))


def fitness_peak(fitness_at: Callable[[np.ndarray], float], T: np.ndarray, fitness: float,
                 constraint: Constraint, points_m: np.ndarray, steps_m: Sequence[float],
                 directions: int) -> FitnessPeak:
    """Probe the fit ``T`` (4x4, base frame) along its ``directions`` weakest eigen-directions,
    by motions that move the model ``points_m`` ((N, 3), base frame, at the fitted pose) by ±
    each of ``steps_m`` (RMS). ``fitness_at(T)`` is the fitness of a pose, ``fitness`` the
    fit's own. Unknown when the fit, its fitness or its constraint is not finite. Without the
    inlier masks (``probe_fit``) the peak carries no sample counts."""
    return _probe(lambda Td: float(fitness_at(Td)), T, fitness, None, constraint, points_m,
                  steps_m, directions)


def probe_fit(inliers_at: Callable[[np.ndarray], np.ndarray], T: np.ndarray,
              inliers: np.ndarray, constraint: Constraint, points_m: np.ndarray,
              steps_m: Sequence[float], directions: int) -> FitnessPeak:
    """``fitness_peak`` from the probed samples' inlier masks: ``inliers_at(T)`` (K,) bool at
    a pose, ``inliers`` the mask at the fit. The peak then also counts, for each probe, the
    samples that stop being inliers (``lost``) and those that become inliers (``gained``):
    the gates judge the fitness drop against the count's own noise (``Probe.significance``)."""
    at_fit = np.asarray(inliers, dtype=bool)
    fitness = float(np.mean(at_fit)) if len(at_fit) else float("nan")
    return _probe(inliers_at, T, fitness, at_fit, constraint, points_m, steps_m, directions)


def _probe(measure, T, fitness, at_fit, constraint, points_m, steps_m, directions
           ) -> FitnessPeak:
    if not steps_m or directions < 1:
        return FitnessPeak.not_checked()
    U = np.asarray(constraint.eigenvectors, dtype=float)
    centre, radius = constraint.centre_m, constraint.radius_m
    if (not np.isfinite(T).all() or not np.isfinite(fitness) or U.shape != (6, 6)
            or not np.isfinite(U).all() or centre is None or not np.isfinite(centre).all()
            or not np.isfinite(radius) or radius <= 0.0 or len(points_m) == 0):
        return FitnessPeak.unknown()
    best = FitnessPeak(-np.inf, 0.0, "none")
    probes: list[Probe] = []
    for i in range(min(directions, 6)):
        per_unit = rms_motion(points_m, U[:, i], centre, radius)
        if not np.isfinite(per_unit) or per_unit <= 0.0:
            return FitnessPeak.unknown()
        name = name_direction(U[:, i])
        for step in steps_m:
            for signed in (-step, step):
                Td = moved_along(T, U[:, i], signed / per_unit, centre, radius)
                value = measure(Td)
                if at_fit is None:
                    gain = float(value) - fitness
                else:
                    mask = np.asarray(value, dtype=bool)
                    lost = int(np.count_nonzero(at_fit & ~mask))
                    gained = int(np.count_nonzero(mask & ~at_fit))
                    gain = (gained - lost) / len(at_fit)
                    probes.append(Probe(signed, name, lost, gained))
                if not np.isfinite(gain):
                    return FitnessPeak.unknown()
                if gain > best.gain:
                    best = FitnessPeak(gain, signed, name)
    if at_fit is None:
        return best
    return FitnessPeak(best.gain, best.step_m, best.direction, probed=len(at_fit),
                       probes=tuple(probes))


__all__ = ["Probe", "fitness_peak", "moved_along", "probe_fit", "probe_tolerance_m", "rms_motion"]

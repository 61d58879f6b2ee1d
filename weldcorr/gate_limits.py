"""The limits the gates apply to one capture: ``GateLimits.of(cfg, sensor, n_points)``.

A gate whose ``GatesConfig`` key is a number applies that number, as configured. A key set to
``"auto"`` (the default of ``max_rmse_mm``, ``min_constraint`` and ``min_fitness_drop``) is
judged against the capture's measured noise (``weldcorr.sensor.SensorModel``, the prior where
the capture could not be measured) and the number of points:

- **RMSE**: ``rmse_noise_factor`` times one frame's noise, at least ``rmse_floor_mm``, at most
  2.5 mm (2.5 mm where no noise is known). The inliers of a correct fit lie far closer to the
  model than one frame's noise (the median, the mean and MLS average it); a wrong fit's
  inliers spread over the whole inlier distance.
- **constraint**: a direction with normalized information λ over n matched samples, measured
  with an effective noise σ (one frame's noise, what more frames do not average, times the
  correlated pixels' inflation), is held to about σ / sqrt(n λ). 0.001 was set for the
  Kinect v2 at 0.7 m (σ about 0.55 mm over 5 frames, 3000 samples); a capture that holds its
  directions more tightly gets ``0.001 (σ / 0.55 mm)² (3000 / n)``, never above 0.001 and
  never below ``constraint_floor`` (below it the model's own faceting passes, as on the pipe's
  axis).
- **fitness peak**: each probe must lose inliers, at least one sample net, and by at least
  ``peak_significance`` standard deviations of its own count: a fitness difference is a count
  of samples that changed status, and where the fit is not held each is as likely to change
  either way, so the net count has a spread of sqrt(lost + gained). A precise camera changes
  few samples by chance, so a small drop is significant; a noisy one changes many, and the
  same drop is not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from weldcorr.config.gates import GatesConfig
from weldcorr.sensor import SensorModel

#: The fixed limits of the gates where the key is a number (and the ceilings of "auto").
RMSE_CAP_MM = 2.5
CONSTRAINT_CAP = 0.001
#: The effective noise (mm) and matched samples the fixed constraint limit was chosen for.
REFERENCE_NOISE_MM = 0.55
REFERENCE_SAMPLES = 3000


def point_noise_mm(sensor: SensorModel | None) -> float | None:
    """The noise (mm, 1 sigma) of one point of the capture over its frames: one frame's noise,
    of which the part that changes between frames averages over the frames. None without a
    known noise."""
    if sensor is None or not (math.isfinite(sensor.noise_m) and sensor.noise_m > 0):
        return None
    frames = max(int(sensor.frames), 1)
    static = sensor.static_share if sensor.static_share is not None else 0.0
    return sensor.noise_m * 1e3 * math.sqrt(static + (1.0 - static) / frames)


def effective_noise_mm(sensor: SensorModel | None) -> float | None:
    """The noise (mm, 1 sigma) of one point as the information sees it: ``point_noise_mm``
    times the square root of the inflation of correlated pixels (they do not each carry
    independent information). None without a known noise."""
    noise = point_noise_mm(sensor)
    if noise is None:
        return None
    return noise * math.sqrt(max(sensor.inflation, 1.0))


@dataclass(frozen=True)
class GateLimits:
    """The limits of one capture (units in the names). ``min_fitness_drop`` None: the
    significance rule of ``peak_significance``; ``noise_mm`` / ``effective_noise_mm``: the
    figures the automatic limits came from (None: none known, the fixed values apply)."""

    max_rmse_mm: float
    min_constraint: float
    min_fitness_drop: float | None
    peak_significance: float
    noise_mm: float | None
    effective_noise_mm: float | None

    @classmethod
    def of(cls, cfg: GatesConfig, sensor: SensorModel | None = None,
           n_points: int = 0) -> GateLimits:
        """The limits for a capture with ``sensor`` (None: unknown) and a fit over
        ``n_points`` matched model samples (0: unknown, taken as the reference count)."""
        noise = sensor.noise_m * 1e3 if sensor is not None and sensor.noise_m > 0 else None
        eff = effective_noise_mm(sensor)
        rmse = cfg.max_rmse_mm
        if rmse == "auto":
            rmse = RMSE_CAP_MM if noise is None else min(
                RMSE_CAP_MM, max(cfg.rmse_floor_mm, cfg.rmse_noise_factor * noise))
        constraint = cfg.min_constraint
        if constraint == "auto":
            constraint = CONSTRAINT_CAP
            if eff is not None:
                n = n_points if n_points > 0 else REFERENCE_SAMPLES
                scale = (eff / REFERENCE_NOISE_MM) ** 2 * REFERENCE_SAMPLES / n
                constraint = min(CONSTRAINT_CAP, max(cfg.constraint_floor,
                                                     CONSTRAINT_CAP * scale))
        drop = None if cfg.min_fitness_drop == "auto" else float(cfg.min_fitness_drop)
        return cls(float(rmse), float(constraint), drop, cfg.peak_significance, noise, eff)


__all__ = ["GateLimits", "effective_noise_mm", "point_noise_mm"]

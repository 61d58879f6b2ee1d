"""Quality gates: accept a registration result or reject it with every failed gate named.

Fail closed: a missing or non-finite figure (NaN correction, NaN fitness, unknown constraint)
fails its gate, so nothing half-computed can be accepted.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from weldcorr.config.gates import GatesConfig
from weldcorr.registration.result import RegistrationResult, rotation_angle, shift_of

log = logging.getLogger(__name__)


#: How the reason of a correction held less precisely than the uncertainty limits begins.
UNCERTAIN_PREFIX = "uncertain: the measured points hold the part only to "


@dataclass(frozen=True)
class Verdict:
    """``accepted`` only when ``reasons`` is empty; each reason states the figure and the limit.
    ``uncertain_only``: rejected, and only because the (finite) predicted standard error is
    over ``max_uncertainty_mm`` / ``_deg``: more frames of the same scene may be accepted."""

    accepted: bool
    reasons: tuple[str, ...]
    uncertain_only: bool = False


def _finite(x: float) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _correction_reasons(T: np.ndarray, centre, cfg: GatesConfig) -> list[str]:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return ["correction is not a finite 4x4 matrix"]
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0.0:
        return ["correction rotation is not orthonormal with determinant +1"]
    reasons = []
    t_mm = shift_of(T, centre) * 1e3
    if not math.isfinite(t_mm):
        return ["part centre is not finite"]
    if t_mm > cfg.max_translation_mm:
        reasons.append(f"translation {t_mm:.1f} mm (of the part centre) > max "
                       f"{cfg.max_translation_mm:g} mm")
    r_deg = math.degrees(rotation_angle(R))
    if r_deg > cfg.max_rotation_deg:
        reasons.append(f"rotation {r_deg:.2f} deg > max {cfg.max_rotation_deg:g} deg")
    return reasons


def evaluate(result: RegistrationResult, cfg: GatesConfig | None = None,
             free_space: float | None = None) -> Verdict:
    """Check a registration result against every gate (the result itself is not changed).

    ``free_space``: the share of the visible model points the camera saw through at the
    result's pose (``weldcorr.free_space``), when it could be checked (organized frames, a
    calibration and a mesh); None or NaN leaves that gate out.
    """
    cfg = cfg or GatesConfig()
    reasons = _correction_reasons(result.T, result.centre_m, cfg)
    if not _finite(result.fitness):
        reasons.append("fitness is not a number")
    elif result.fitness < cfg.min_fitness:
        reasons.append(f"fitness {result.fitness:.3f} < min {cfg.min_fitness:g}")
    if not _finite(result.rmse_m):
        reasons.append("inlier RMSE is not a number")
    elif result.rmse_m * 1e3 > cfg.max_rmse_mm:
        reasons.append(f"inlier RMSE {result.rmse_m * 1e3:.2f} mm > max {cfg.max_rmse_mm:g} mm")
    c = result.constraint
    values = list(c.eigenvalues)
    if len(values) != 6 or not all(_finite(v) for v in values):
        reasons.append("fit constraint is unknown")
    else:
        weak = [f"{name} ({value:.4f})" for name, value in zip(_weak_names(c), values, strict=False)
                if value < cfg.min_constraint]
        if weak:
            reasons.append(f"weakly constrained (< {cfg.min_constraint:g}): " + ", ".join(weak))
    peak = result.peak
    if peak.checked and not _finite(peak.gain):
        reasons.append("fitness peak is unknown (the fit could not be probed)")
    elif peak.checked and (peak.gain >= 0.0 or -peak.gain < cfg.min_fitness_drop):
        reasons.append(f"not a peak of fitness: moving the part {abs(peak.step_m) * 1e3:.0f} mm "
                       f"along one of its weakest directions ({peak.direction}) changes fitness "
                       f"by {peak.gain:+.4f} (each probe must lower it by at least "
                       f"{cfg.min_fitness_drop:g}): the data do not hold the part where the fit "
                       "put it")
    uncertain = _uncertainty_reasons(result.uncertainty, cfg)
    only = not reasons and bool(uncertain) and uncertain[0].startswith(UNCERTAIN_PREFIX)
    reasons += uncertain
    if free_space is not None and _finite(free_space) and free_space > cfg.max_free_space:
        reasons.append(f"the camera sees through {100 * free_space:.1f} % of the part where the "
                       f"pose puts it (> max {100 * cfg.max_free_space:g} %)")
        only = False
    verdict = Verdict(accepted=not reasons, reasons=tuple(reasons), uncertain_only=only)
    log.info("gates: %s%s", "accepted" if verdict.accepted else "rejected",
             "" if verdict.accepted else ": " + "; ".join(reasons))
    return verdict


def _uncertainty_reasons(u, cfg: GatesConfig) -> list[str]:
    """The predicted standard error against its limits (left out when it was not computed)."""
    if not u.checked:
        return []
    rms, rot = float(u.vertex_rms_mm), float(u.rotation_deg)
    if math.isnan(rms) or math.isnan(rot):
        return ["uncertainty of the correction is unknown"]
    if math.isinf(rms) or math.isinf(rot):
        return ["uncertain: the measured points do not hold every direction of the pose"]
    over = []
    if rms > cfg.max_uncertainty_mm:
        over.append(f"{rms:.3f} mm RMS over the part (max {cfg.max_uncertainty_mm:g} mm)")
    if rot > cfg.max_uncertainty_deg:
        over.append(f"{rot:.3f} deg (max {cfg.max_uncertainty_deg:g} deg)")
    if not over:
        return []
    return [UNCERTAIN_PREFIX + " and ".join(over)
            + ", one standard deviation"]


def _weak_names(c) -> list[str]:
    """Names of the eigen-directions in eigenvalue order (for the reason text)."""
    from weldcorr.registration.quality import name_direction

    vectors = np.asarray(c.eigenvectors)
    if vectors.shape != (6, 6) or not np.isfinite(vectors).all():
        return [f"direction {i}" for i in range(6)]
    return [name_direction(vectors[:, i]) for i in range(6)]

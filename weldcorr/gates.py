"""Quality gates: accept a registration result or reject it with every failed gate named.

Fail closed: a missing or non-finite figure (NaN correction, NaN fitness, unknown constraint)
fails its gate, so nothing half-computed can be accepted.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from weldcorr.advice import advise
from weldcorr.config.gates import GatesConfig
from weldcorr.gate_limits import GateLimits
from weldcorr.reasons import Reason, ReasonCode, uncertain_only
from weldcorr.registration.result import RegistrationResult, rotation_angle, shift_of
from weldcorr.sensor import SensorModel

log = logging.getLogger(__name__)

Code = ReasonCode

#: How the message of a correction held less precisely than the uncertainty limits begins.
UNCERTAIN_PREFIX = "uncertain: the measured points hold the part only to "


@dataclass(frozen=True)
class Verdict:
    """``accepted`` only when ``reasons`` is empty; each reason states the figure and the limit."""

    accepted: bool
    reasons: tuple[Reason, ...]

    @property
    def uncertain_only(self) -> bool:
        """Rejected, and only because the (finite) predicted standard error is over
        ``max_uncertainty_mm`` / ``_deg``: more frames of the same scene may be accepted."""
        return uncertain_only(self.reasons)


def _finite(x: float) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _correction_reasons(T: np.ndarray, centre, cfg: GatesConfig) -> list[Reason]:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return [Reason(Code.NO_CORRECTION, "correction is not a finite 4x4 matrix")]
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0.0:
        return [Reason(Code.NOT_RIGID, "correction rotation is not orthonormal with "
                       "determinant +1")]
    reasons = []
    t_mm = shift_of(T, centre) * 1e3
    if not math.isfinite(t_mm):
        return [Reason(Code.NO_CORRECTION, "part centre is not finite")]
    if t_mm > cfg.max_translation_mm:
        reasons.append(Reason(Code.TRANSLATION_LIMIT,
                              f"translation {t_mm:.1f} mm (of the part centre) > max "
                              f"{cfg.max_translation_mm:g} mm",
                              {"value_mm": t_mm, "limit_mm": cfg.max_translation_mm}))
    r_deg = math.degrees(rotation_angle(R))
    if r_deg > cfg.max_rotation_deg:
        reasons.append(Reason(Code.ROTATION_LIMIT,
                              f"rotation {r_deg:.2f} deg > max {cfg.max_rotation_deg:g} deg",
                              {"value_deg": r_deg, "limit_deg": cfg.max_rotation_deg}))
    return reasons


def evaluate(result: RegistrationResult, cfg: GatesConfig | None = None,
             free_space: float | None = None, sensor: SensorModel | None = None) -> Verdict:
    """Check a registration result against every gate (the result itself is not changed).

    ``free_space``: the share of the visible model points the camera saw through at the
    result's pose (``weldcorr.free_space``), when it could be checked (organized frames, a
    calibration and a mesh); None or NaN leaves that gate out. ``sensor``: the capture's
    sensor model (``Observation.sensor``): the limits set to ``"auto"`` follow its noise
    (``weldcorr.gate_limits``), and each reason's advice reads it; None: the fixed limits.
    """
    cfg = cfg or GatesConfig()
    limits = GateLimits.of(cfg, sensor, int(result.constraint.n_points))
    reasons = _correction_reasons(result.T, result.centre_m, cfg)
    reasons += _fit_reasons(result, cfg, limits)
    reasons += _constraint_reasons(result.constraint, limits)
    reasons += _peak_reasons(result.peak, limits)
    reasons += _uncertainty_reasons(result.uncertainty, cfg)
    reasons += _search_reasons(result)
    if free_space is not None and _finite(free_space) and free_space > cfg.max_free_space:
        reasons.append(Reason(Code.SEE_THROUGH,
                              f"the camera sees through {100 * free_space:.1f} % of the part "
                              f"where the pose puts it (> max {100 * cfg.max_free_space:g} %)",
                              {"value": free_space, "limit": cfg.max_free_space}))
    reasons = [advise(r, result, sensor) for r in reasons]
    verdict = Verdict(accepted=not reasons, reasons=tuple(reasons))
    log.info("gates: %s%s", "accepted" if verdict.accepted else "rejected",
             "" if verdict.accepted else ": " + "; ".join(map(str, reasons)))
    return verdict


def _fit_reasons(result: RegistrationResult, cfg: GatesConfig,
                 limits: GateLimits) -> list[Reason]:
    """Fitness and inlier RMSE against their limits."""
    reasons = []
    fitness, hidden = judged_fitness(result, cfg)
    if not _finite(fitness):
        reasons.append(Reason(Code.FITNESS, "fitness is not a number"))
    elif fitness < cfg.min_fitness:
        over = ("" if hidden is None else f" over the {100 * (1 - hidden):.0f} % of the "
                "model points no scene point hides")
        figures = {"value": fitness, "limit": cfg.min_fitness}
        if hidden is not None:
            figures["hidden_share"] = hidden
        reasons.append(Reason(Code.FITNESS,
                              f"fitness {fitness:.3f}{over} < min {cfg.min_fitness:g}", figures))
    if not _finite(result.rmse_m):
        reasons.append(Reason(Code.RMSE, "inlier RMSE is not a number"))
    elif result.rmse_m * 1e3 > limits.max_rmse_mm:
        why = ("" if cfg.max_rmse_mm != "auto" or limits.noise_mm is None else
               f" ({cfg.rmse_noise_factor:g} x the measured noise of one frame, "
               f"{limits.noise_mm:.2f} mm)")
        figures = {"value_mm": result.rmse_m * 1e3, "limit_mm": limits.max_rmse_mm}
        if limits.noise_mm is not None:
            figures["noise_mm"] = limits.noise_mm
        reasons.append(Reason(Code.RMSE, f"inlier RMSE {result.rmse_m * 1e3:.2f} mm > max "
                              f"{limits.max_rmse_mm:.3g} mm{why}", figures))
    return reasons


def judged_fitness(result: RegistrationResult, cfg: GatesConfig) -> tuple[float, float | None]:
    """The fitness the gate judges and the hidden share it was judged with (None: over every
    counted model point, as ``result.fitness``): over those no scene point hides from the
    camera where some are hidden, but no more than ``cfg.max_hidden_share`` of them."""
    hidden, visible = result.hidden_share, result.visible_fitness
    if (cfg.max_hidden_share > 0 and _finite(hidden) and _finite(visible)
            and _finite(result.fitness) and 0 < hidden <= cfg.max_hidden_share):
        return float(visible), float(hidden)
    return result.fitness, None


def _constraint_reasons(c, limits: GateLimits) -> list[Reason]:
    """Every pose direction's information against ``min_constraint`` (as ``limits`` sets it)."""
    values = list(c.eigenvalues)
    if len(values) != 6 or not all(_finite(v) for v in values):
        return [Reason(Code.WEAKLY_CONSTRAINED, "fit constraint is unknown")]
    weak = [(name, value) for name, value in zip(_weak_names(c), values, strict=False)
            if value < limits.min_constraint]
    if not weak:
        return []
    return [Reason(Code.WEAKLY_CONSTRAINED,
                   f"weakly constrained (< {limits.min_constraint:.2g}): "
                   + ", ".join(f"{name} ({value:.4f})" for name, value in weak),
                   {"value": min(v for _, v in weak), "limit": limits.min_constraint})]


def _peak_reasons(peak, limits: GateLimits) -> list[Reason]:
    """Whether every probe of the fit lowered fitness (left out when probing was off): by
    ``min_fitness_drop``, or, where that is automatic and the probes' counts are known,
    significantly for its own count noise (``weldcorr.gate_limits``)."""
    if not peak.checked:
        return []
    if not _finite(peak.gain):
        return [Reason(Code.NOT_A_PEAK, "fitness peak is unknown (the fit could not be probed)")]
    least = peak.least_significant()
    if limits.min_fitness_drop is None and least is not None:
        z = limits.peak_significance
        if least.drop >= 1 and least.significance >= z:
            return []
        return [Reason(Code.NOT_A_PEAK,
                       f"not a peak of fitness: moving the part {abs(least.step_m) * 1e3:.0f} "
                       f"mm along one of its weakest directions ({least.direction}) loses "
                       f"{least.lost} and gains {least.gained} of {peak.probed} samples, "
                       f"{least.significance:.1f} standard deviations of that count (each "
                       f"probe must lose at least {z:g}): the data do not hold the part where "
                       "the fit put it",
                       {"gain": -least.drop / max(peak.probed, 1),
                        "step_mm": least.step_m * 1e3, "significance": least.significance,
                        "limit": z, "lost": least.lost, "gained": least.gained,
                        "probed": peak.probed})]
    need = 0.001 if limits.min_fitness_drop is None else limits.min_fitness_drop
    if peak.gain >= 0.0 or -peak.gain < need:
        return [Reason(Code.NOT_A_PEAK,
                       f"not a peak of fitness: moving the part {abs(peak.step_m) * 1e3:.0f} mm "
                       f"along one of its weakest directions ({peak.direction}) changes fitness "
                       f"by {peak.gain:+.4f} (each probe must lower it by at least "
                       f"{need:g}): the data do not hold the part where the fit put it",
                       {"gain": peak.gain, "step_mm": peak.step_m * 1e3, "limit": need})]
    return []


def _uncertainty_reasons(u, cfg: GatesConfig) -> list[Reason]:
    """The predicted standard error against its limits (left out when it was not computed)."""
    if not u.checked:
        return []
    rms, rot = float(u.vertex_rms_mm), float(u.rotation_deg)
    if math.isnan(rms) or math.isnan(rot):
        return [Reason(Code.UNCERTAINTY_UNKNOWN, "uncertainty of the correction is unknown")]
    if math.isinf(rms) or math.isinf(rot):
        return [Reason(Code.UNHELD, "uncertain: the measured points do not hold every "
                       "direction of the pose")]
    over = []
    if rms > cfg.max_uncertainty_mm:
        over.append(f"{rms:.3f} mm RMS over the part (max {cfg.max_uncertainty_mm:g} mm)")
    if rot > cfg.max_uncertainty_deg:
        over.append(f"{rot:.3f} deg (max {cfg.max_uncertainty_deg:g} deg)")
    if not over:
        return []
    return [Reason(Code.UNCERTAIN, UNCERTAIN_PREFIX + " and ".join(over)
                   + ", one standard deviation",
                   {"value_mm": rms, "limit_mm": cfg.max_uncertainty_mm, "value_deg": rot,
                    "limit_deg": cfg.max_uncertainty_deg})]


def _search_reasons(result: RegistrationResult) -> list[Reason]:
    """Whether the global search stopped at its time budget with starts left untried."""
    s = result.search
    if not s.cut:
        return []
    return [Reason(Code.SEARCH_CUT,
                   f"the global search stopped after {s.spent_s:.2f} s of CPU time (its "
                   f"budget, global_init.max_search_s, is {s.budget_s:g} s) with {s.starts} starts "
                   "fitted and others left untried: no pose the gates accept was found in time",
                   {"value_s": s.spent_s, "limit_s": s.budget_s, "starts": s.starts})]


def _weak_names(c) -> list[str]:
    """Names of the eigen-directions in eigenvalue order (for the reason text)."""
    from weldcorr.registration.quality import name_direction

    vectors = np.asarray(c.eigenvectors)
    if vectors.shape != (6, 6) or not np.isfinite(vectors).all():
        return [f"direction {i}" for i in range(6)]
    return [name_direction(vectors[:, i]) for i in range(6)]

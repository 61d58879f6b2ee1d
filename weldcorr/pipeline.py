"""The pose pipeline: frames of one capture + calibration + part model -> correction or refusal.

``run_alignment`` reads like the algorithm: observe (the frames into one filtered cloud in the
base frame, ``weldcorr.observe``), sample the model (``ModelView``), align (local robust ICP,
the global search when the gates refuse, ``weldcorr.registration.align``), judge by the gates.
Every stage is timed (``AlignmentResult.timings_ms``). Base frame, metres, 4x4 matrices.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from weldcorr import gates
from weldcorr.advice import advise
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.free_space import FreeSpace, free_space_violation
from weldcorr.kuka import KukaPose, kuka_from_matrix
from weldcorr.model_view import ModelView
from weldcorr.observation import Observation
from weldcorr.observe import PartRegion, Progress, StageTimer, observe
from weldcorr.part_model import PartModel
from weldcorr.reasons import Reason, ReasonCode
from weldcorr.registration.result import FitnessPeak, RegistrationResult
from weldcorr.registration.uncertainty import Uncertainty
from weldcorr.rigid import transform_points
from weldcorr.sensor import SensorModel

log = logging.getLogger(__name__)

__all__ = ["AlignmentResult", "PartModel", "Progress", "run_alignment", "transform_points"]


def _num(x: float) -> float | None:
    """A JSON-safe number: None for NaN/inf (a failed figure is never printed as a value)."""
    return float(x) if x is not None and math.isfinite(float(x)) else None


@dataclass
class AlignmentResult:
    """The outcome of one alignment; ``correction`` C maps nominal to measured (base frame)."""

    accepted: bool
    reasons: list[Reason]
    correction: np.ndarray
    kuka: KukaPose | None
    fitness: float
    rmse_m: float
    constraint: list[float]
    timings_ms: dict[str, float]
    scene_points: np.ndarray = field(repr=False)
    model_points: np.ndarray = field(repr=False)
    weak: list[str] = field(default_factory=list)
    free_space: float = float("nan")  # share of the visible part the camera saw through
    method: str = ""
    used_global: bool = False
    peak: FitnessPeak = field(default_factory=FitnessPeak.not_checked)  # probes of the fit
    uncertainty: Uncertainty = field(default_factory=Uncertainty.not_checked)  # 1 sigma
    table_normal: np.ndarray | None = field(default=None, repr=False)  # base frame, unit
    uncertain_only: bool = False  # rejected only as held less precisely than the limits
    sensor: SensorModel | None = field(default=None, repr=False)  # the capture's noise model

    def to_json(self) -> dict:
        """The ``weldcorr align --json`` object; non-finite figures are written as null."""
        finite = bool(np.isfinite(self.correction).all())
        return {
            "accepted": bool(self.accepted),
            "reasons": [r.as_json() for r in self.reasons],
            "correction": {
                "matrix": self.correction.tolist() if finite else None,
                "kuka": self.kuka.as_dict() if self.kuka is not None else None,
            },
            "quality": {
                "fitness": _num(self.fitness),
                "rmse_mm": _num(self.rmse_m * 1e3),
                "constraint": [_num(v) for v in self.constraint],
                "free_space": _num(self.free_space),
                "peak": self.peak.as_json(),
                "uncertainty": self.uncertainty.as_json(),
            },
            "timings_ms": {k: round(float(v), 3) for k, v in self.timings_ms.items()},
        }

    def summary_lines(self) -> list[str]:
        """A few human lines: verdict, correction in KUKA units, quality, reasons."""
        lines = ["ACCEPTED" if self.accepted else "REJECTED"]
        if self.kuka is not None:
            k = self.kuka
            lines.append(f"correction X {k.x_mm:.2f} Y {k.y_mm:.2f} Z {k.z_mm:.2f} mm, "
                         f"A {k.a_deg:.3f} B {k.b_deg:.3f} C {k.c_deg:.3f} deg")
        fit, rmse = _num(self.fitness), _num(self.rmse_m * 1e3)
        lines.append("fitness " + (f"{fit:.3f}" if fit is not None else "n/a") + ", RMSE "
                     + (f"{rmse:.2f} mm" if rmse is not None else "n/a")
                     + f", {len(self.scene_points)} scene points, {self.method or 'no fit'}")
        pk = self.peak
        if pk.checked and math.isfinite(pk.gain) and pk.gain < 0:
            lines.append(f"every probe along the weakest directions lowers fitness (by "
                         f"{-pk.gain:.4f} or more)")
        elif pk.checked and math.isfinite(pk.gain):
            lines.append(f"NOT a peak of fitness: a probe {abs(pk.step_m) * 1e3:.0f} mm along "
                         f"{pk.direction} changes it by {pk.gain:+.4f}")
        u = self.uncertainty
        if u.checked and math.isfinite(u.vertex_rms_mm):
            lines.append(f"uncertainty (1 sigma) {u.vertex_rms_mm:.3f} mm RMS over the part "
                         f"(largest {u.vertex_max_mm:.3f} mm), {u.rotation_deg:.3f} deg")
        if math.isfinite(self.free_space):
            lines.append(f"camera sees through {100 * self.free_space:.1f} % of the part "
                         "at this pose")
        lines += [f"reason: {r.text}" for r in self.reasons]
        return lines

    def corrected_model_points(self) -> np.ndarray:
        """The model samples moved by the correction (the nominal ones if it is not finite)."""
        if not np.isfinite(self.correction).all():
            return self.model_points
        return transform_points(self.correction, self.model_points)

    def preview_png(self, path=None) -> bytes:
        """PNG of scene and model before/after the correction (``weldcorr.preview``)."""
        from weldcorr.preview import render_preview

        return render_preview(self.scene_points, self.model_points,
                              self.corrected_model_points(), self.summary_lines(), path,
                              up=self.table_normal)


FREE_SPACE_SAMPLES = 2000


class FreeSpaceCheck:
    """The free-space figure of a pose (``weldcorr.free_space``), computed once per pose; unknown
    without organized frames, a calibration, or a mesh."""

    def __init__(self, part: PartModel, cfg: PipelineConfig, observation: Observation) -> None:
        self.part, self.cfg, self.obs = part, cfg, observation
        self.usable = (observation.organized and part.mesh is not None
                       and cfg.model.visible_only)
        self.seen: dict[bytes, FreeSpace] = {}
        # a share needs fewer samples than a fit: 2000 give it to about +-0.5 %
        self.model_cfg = cfg.model.model_copy(update={"samples": min(cfg.model.samples,
                                                                     FREE_SPACE_SAMPLES)})

    def __call__(self, C: np.ndarray) -> FreeSpace:
        C = np.asarray(C, dtype=np.float64)
        if not self.usable or not np.isfinite(C).all():
            return FreeSpace.unknown()
        key = C.tobytes()
        if key not in self.seen:
            obs = self.obs
            P, N = self.part.samples_at(C, self.model_cfg, obs.T_base_camera, obs.intrinsics)
            self.seen[key] = free_space_violation(
                transform_points(C, P), N @ C[:3, :3].T, obs.T_base_camera, obs.intrinsics,
                obs.frame, self.cfg.gates.free_space_tolerance_mm * 1e-3)
            log.debug("free space at the pose: %s", self.seen[key])
        return self.seen[key]


def _refused(reason: Reason, timer: StageTimer, obs: Observation,
             model: ModelView) -> AlignmentResult:
    """A refusal before registration (no correction, every figure unknown)."""
    log.warning("alignment rejected before registration: %s", reason)
    return AlignmentResult(False, [reason], np.full((4, 4), np.nan), None, float("nan"),
                           float("nan"), [float("nan")] * 6, timer.total(), obs.points,
                           model.points, peak=FitnessPeak.unknown(),
                           uncertainty=Uncertainty.unknown(), table_normal=obs.up)


def _too_few_points(obs: Observation, cfg: PipelineConfig) -> Reason | None:
    need = cfg.filters.min_scene_points
    if len(obs.points) >= need:
        return None
    return advise(Reason(ReasonCode.PART_MISSING,
                         f"scene has {len(obs.points)} points after filtering (need at least "
                         f"{need}): part missing or outside the ROI",
                         {"value": len(obs.points), "limit": need}))


def _result(reg: RegistrationResult, verdict: gates.Verdict, fs: FreeSpace, obs: Observation,
            model: ModelView, timer: StageTimer) -> AlignmentResult:
    """The alignment's outcome: accepted only with the gates' approval and a finite correction."""
    for key, value in reg.timings_ms.items():
        timer.ms[f"registration.{key}"] = float(value)
    finite = bool(np.isfinite(reg.T).all())
    return AlignmentResult(
        accepted=bool(verdict.accepted) and finite,
        reasons=list(verdict.reasons) or ([] if finite else [
            Reason(ReasonCode.NO_CORRECTION, "no finite correction")]),
        correction=np.asarray(reg.T, dtype=np.float64),
        kuka=kuka_from_matrix(reg.T) if finite else None,
        fitness=float(reg.fitness), rmse_m=float(reg.rmse_m),
        constraint=reg.constraint.as_list(), timings_ms=timer.total(),
        scene_points=obs.points, model_points=model.points, weak=list(reg.constraint.weak),
        free_space=float(fs.share), method=reg.method, used_global=bool(reg.used_global),
        peak=reg.peak, uncertainty=reg.uncertainty, table_normal=obs.up,
        uncertain_only=bool(verdict.uncertain_only) and finite, sensor=obs.sensor,
    )


def run_alignment(
    part: PartModel,
    frames: Sequence[np.ndarray],
    T_base_camera: np.ndarray | None,
    config: PipelineConfig | None = None,
    progress: Progress | None = None,
) -> AlignmentResult:
    """Align ``part`` to the frames of one capture and judge the result by the gates.

    ``frames``: organized (H, W, 3) or (N, 3) arrays, camera coordinates (metres) when
    ``T_base_camera`` is given, else already in the base frame. ``progress`` is called with
    each stage's name as it starts.
    """
    from weldcorr.registration import align

    cfg = config or PipelineConfig()
    timer = StageTimer(progress)
    obs = observe(frames, T_base_camera, PartRegion.of(part), cfg, timer)
    with timer.stage("model"):  # model samples, cached per calibration and intrinsics
        model = ModelView.of_part(part, cfg.model, obs)
    log.info("%d scene points, %d model samples", len(obs.points), len(model.points))
    missing = _too_few_points(obs, cfg)
    if missing is not None:
        return _refused(missing, timer, obs, model)
    free_space = FreeSpaceCheck(part, cfg, obs)

    def refusals(result: RegistrationResult) -> list[ReasonCode]:
        return [r.code for r in gates.evaluate(result, cfg.gates, free_space(result.T).share,
                                               obs.sensor).reasons]

    log.info("table normal (base frame) %s, from the %s", np.round(obs.up, 4).tolist(),
             "support plane found" if obs.plane is not None else "configuration")
    with timer.stage("registration"):
        reg = align(model, obs, cfg.registration, refusals=refusals)
    with timer.stage("gates"):
        fs = free_space(reg.T)
        verdict = gates.evaluate(reg, cfg.gates, fs.share, obs.sensor)
    result = _result(reg, verdict, fs, obs, model, timer)
    log.info("alignment %s: kuka=%s fitness=%.3f rmse=%.2f mm method=%s reasons=%s",
             "accepted" if result.accepted else "rejected",
             result.kuka.as_dict() if result.kuka else None, result.fitness,
             result.rmse_m * 1e3, result.method, [str(r) for r in result.reasons])
    return result

"""The pose pipeline: frames of one capture + calibration + part model -> correction or refusal.

``run_alignment`` reads like the algorithm (KISS-ICP's ``register_frame`` style): median of the
frames, into the base frame, region of interest, supporting plane, voxel grid, outliers, MLS,
clusters, registration (local robust ICP, global search when the gates refuse), quality gates.
Every stage is timed (``AlignmentResult.timings_ms``). Base frame, metres, 4x4 matrices.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from weldcorr import frames as fr
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.filters.clusters import keep_touching_clusters
from weldcorr.filters.edges import remove_jump_edges
from weldcorr.filters.mls import mls_smooth
from weldcorr.filters.outliers import remove_statistical_outliers
from weldcorr.filters.plane import find_support_plane, plane_mask
from weldcorr.filters.roi import box_mask, camera_box, roi_bounds
from weldcorr.filters.voxel import voxel_downsample
from weldcorr.free_space import FreeSpace, free_space_violation
from weldcorr.kuka import KukaPose, kuka_from_matrix
from weldcorr.part_model import PartModel, intrinsics_for
from weldcorr.registration.result import FitnessPeak
from weldcorr.registration.uncertainty import Uncertainty

log = logging.getLogger(__name__)

Progress = Callable[[str], None]

__all__ = ["AlignmentResult", "PartModel", "run_alignment"]


def _num(x: float) -> float | None:
    """A JSON-safe number: None for NaN/inf (a failed figure is never printed as a value)."""
    return float(x) if x is not None and math.isfinite(float(x)) else None


@dataclass
class AlignmentResult:
    """The outcome of one alignment; ``correction`` C maps nominal to measured (base frame)."""

    accepted: bool
    reasons: list[str]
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

    def to_json(self) -> dict:
        """The ``weldcorr align --json`` object; non-finite figures are written as null."""
        finite = bool(np.isfinite(self.correction).all())
        return {
            "accepted": bool(self.accepted),
            "reasons": [str(r) for r in self.reasons],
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
        lines += [f"reason: {r}" for r in self.reasons]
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


class _Timer:
    def __init__(self, progress: Progress | None) -> None:
        self.ms: dict[str, float] = {}
        self.progress = progress
        self.start = time.perf_counter()

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        if self.progress is not None:
            self.progress(name)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.ms[name] = (time.perf_counter() - t0) * 1e3


def transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) points, column by column.

    Avoids a BLAS call: on a busy 2-core machine a threaded BLAS for N x 3 @ 3 x 3 costs more
    than it saves.
    """
    out = np.empty_like(pts, dtype=np.float64)
    for i in range(3):
        out[:, i] = pts[:, 0] * T[i, 0] + pts[:, 1] * T[i, 1] + pts[:, 2] * T[i, 2] + T[i, 3]
    return out


FREE_SPACE_SAMPLES = 2000


class _FreeSpaceCheck:
    """The free-space figure of a pose (``weldcorr.free_space``), computed once per pose; unknown
    without organized frames, a calibration, or a mesh."""

    def __init__(self, part: PartModel, cfg: PipelineConfig, T_bc, intrinsics, frame) -> None:
        self.part, self.cfg, self.T_bc, self.intrinsics, self.frame = (part, cfg, T_bc,
                                                                        intrinsics, frame)
        self.usable = (T_bc is not None and part.mesh is not None and np.ndim(frame) == 3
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
            P, N = self.part.samples_at(C, self.model_cfg, self.T_bc, self.intrinsics)
            self.seen[key] = free_space_violation(
                transform_points(C, P), N @ C[:3, :3].T, self.T_bc, self.intrinsics,
                self.frame, self.cfg.gates.free_space_tolerance_mm * 1e-3)
            log.debug("free space at the pose: %s", self.seen[key])
        return self.seen[key]


def _in_base(frame: np.ndarray, box, T_bc: np.ndarray | None,
             candidates: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Finite points of a frame (camera coordinates with ``T_bc``, else base) in the base
    frame, inside the ROI ``box`` (lo, hi; base frame) when one is given, and their indices
    in the flattened frame; only among the flat indices ``candidates`` when given."""
    pts = np.asarray(frame).reshape(-1, 3)
    idx = np.arange(len(pts)) if candidates is None else np.asarray(candidates, dtype=np.intp)
    if box is not None and T_bc is not None:  # cheap pre-crop before the transform
        idx = idx[box_mask(pts[idx], *camera_box(*box, T_bc))]
    idx = idx[fr.return_mask(pts[idx])]  # NaN / inf / the all-zero point: no return
    out = pts[idx].astype(np.float64)
    if T_bc is not None:
        out = transform_points(T_bc, out)
    if box is not None:
        inside = box_mask(out, *box)
        out, idx = out[inside], idx[inside]
    return out, idx


def _bottom(part: PartModel, normal) -> np.ndarray:
    """Where the part's nominal placement meets its table, whose normal (base frame) is
    ``normal``: the centre of its bounding box moved down to its lowest vertex. Metres."""
    u = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    lo, hi = part.bounds()
    centre = (lo + hi) / 2
    return centre + u * float(np.min((part.vertices - centre) @ u))


def _up(plane, normal) -> np.ndarray:
    """The table's normal (base frame, unit) the global search turns the part about: the
    support plane's where one was found, else the configured one, else base z."""
    u = np.asarray(plane.normal if plane is not None else normal if normal is not None
                   else (0.0, 0.0, 1.0), dtype=np.float64)
    return u / np.linalg.norm(u)


def _rejected(reason, timer, scene, model_pts, config) -> AlignmentResult:
    timer.ms["total"] = (time.perf_counter() - timer.start) * 1e3
    log.warning("alignment rejected before registration: %s", reason)
    return AlignmentResult(False, [reason], np.full((4, 4), np.nan), None, float("nan"),
                           float("nan"), [float("nan")] * 6, timer.ms, scene, model_pts,
                           peak=FitnessPeak.unknown(), uncertainty=Uncertainty.unknown())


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
    from weldcorr import gates
    from weldcorr.registration import align

    cfg = config or PipelineConfig()
    flt = cfg.filters
    timer = _Timer(progress)
    T_bc = None if T_base_camera is None else np.asarray(T_base_camera, dtype=np.float64)

    # The ray refinement fits points still on their pixels' rays (before any smoothing); from
    # organized frames, the mean of the frames consistent with the median (more information),
    # including pixels with fewer returns than the other stages need (``sparse``).
    fc = cfg.frames
    rays_measured = (fc.measured == "mean" and T_bc is not None and len(frames) > 1
                     and cfg.registration.ray_refine and part.mesh is not None
                     and all(fr.is_organized(np.asarray(f)) for f in frames))
    need = min(fc.min_valid_frames, len(frames))
    with_sparse = rays_measured and fc.ray_min_frames < need
    with timer.stage("median"):  # several frames -> one, per pixel (organized) or per voxel
        combined = fr.combine_frames(frames, fc.ray_min_frames if with_sparse else need,
                                     fc.voxel_m)
        sparse = few = None  # the pixels with ray_min_frames to min_valid_frames - 1 returns
        if with_sparse:
            few = np.flatnonzero(fr.returns_per_pixel(frames) < need)
            sparse = combined
            combined = np.array(sparse, copy=True)
            combined.reshape(-1, 3)[few] = np.nan
    if flt.edges.enabled and T_bc is not None and np.ndim(combined) == 3:  # camera coords
        with timer.stage("edges"):
            e = flt.edges
            combined, n_edge = remove_jump_edges(combined, e.abs_m, e.rel, e.veil_angle_deg,
                                                 e.connectivity, e.dilation, e.min_support)
            if sparse is not None:  # judged with their neighbours of fewer returns too
                sparse, _ = remove_jump_edges(sparse, e.abs_m, e.rel, e.veil_angle_deg,
                                              e.connectivity, e.dilation, e.min_support)
        log.debug("edges: %d jump-edge pixels removed", n_edge)
    with timer.stage("model"):  # model samples, cached per calibration and intrinsics
        intrinsics = intrinsics_for(cfg.model.camera, combined if T_bc is not None else None)
        model_pts, model_nrm = part.samples(cfg.model, T_bc, intrinsics)
    lo, hi = part.bounds()
    box = roi_bounds(np.stack([lo, hi]), flt.roi.margin_m) if flt.roi.enabled else None
    with timer.stage("to_base"):  # camera -> base frame, cropped early to the part's box
        n_input = int(np.prod(np.shape(combined)[:-1]))
        pts, pixels = _in_base(combined, box, T_bc)
    plane = None
    if flt.plane.enabled and len(pts):  # the table under the part
        with timer.stage("plane"):
            pc = flt.plane
            plane = find_support_plane(
                pts, pc.distance_m, pc.iterations, pc.normal, pc.max_tilt_deg,
                reference_point=None if pc.normal is None else _bottom(part, pc.normal),
                max_offset_m=pc.max_offset_m, part_point=(lo + hi) / 2, attempts=pc.attempts,
                seed=pc.seed)
            above = plane_mask(pts, plane, pc.distance_m)
            pts, pixels = pts[above], pixels[above]
    measured = neighbours = neighbour_dirs = returns = None
    if rays_measured:
        with timer.stage("mean"):
            parts = [(combined, pixels)]
            if sparse is not None:  # in the ROI and off the table, like the others
                extra_pts, extra = _in_base(sparse, box, T_bc, few)
                extra = extra[plane_mask(extra_pts, plane, flt.plane.distance_m)]
                parts.append((sparse, extra))
            means = [fr.consistent_mean(frames, f, fc.consistency_m, px, return_counts=True)
                     for f, px in parts]
            measured = transform_points(T_bc, np.concatenate([m for m, _ in means]))
            returns = np.concatenate([n for _, n in means])
            ray_pixels = np.concatenate([px for _, px in parts])
            if cfg.registration.ray_step_m > 0:  # what lies beside each: depth steps
                nb = fr.nearest_neighbours(frames, ray_pixels)  # (pixels, 4, 3); 0 pixels possible
                neighbours = transform_points(T_bc, nb.reshape(-1, 3)).reshape(nb.shape)
                K = intrinsics  # their pixel rays: the part, where the fit puts it, says
                # where each ends (a neighbour may have no return, or a jittered one)
                nd = fr.neighbour_rays(np.shape(frames[0])[:2], ray_pixels, K.fx, K.fy, K.cx,
                                       K.cy)
                neighbour_dirs = nd @ T_bc[:3, :3].T
        log.debug("ray refinement: %d measured points, %d with fewer than %d returns",
                  len(measured), len(measured) - len(pixels) if sparse is not None else 0,
                  need)
    if flt.voxel.enabled:
        with timer.stage("voxel"):
            pts = voxel_downsample(pts, flt.voxel.size_m)
    if flt.outliers.enabled:
        with timer.stage("outliers"):
            pts = remove_statistical_outliers(pts, flt.outliers.nb_neighbors,
                                              flt.outliers.std_ratio)
    if measured is None:
        measured = pts
    if flt.mls.enabled and len(pts):
        with timer.stage("mls"):
            m = flt.mls
            pts, _ = mls_smooth(pts, m.radius_m, m.order, m.max_neighbors, m.min_neighbors)
    if flt.clusters.enabled and len(pts):
        with timer.stage("clusters"):
            c = flt.clusters
            pts = keep_touching_clusters(pts, lo - c.touch_margin_m, hi + c.touch_margin_m,
                                         c.eps_m, c.min_points, c.min_cluster_points)
    log.info("scene: %d pixels/points in, %d after filtering; model: %d samples",
             n_input, len(pts), len(model_pts))
    if len(pts) < flt.min_scene_points:
        return _rejected(f"scene has {len(pts)} points after filtering (need at least "
                         f"{flt.min_scene_points}): part missing or outside the ROI",
                         timer, pts, model_pts, cfg)

    free_space = _FreeSpaceCheck(part, cfg, T_bc, intrinsics, combined)

    def accept(result) -> bool:
        return gates.evaluate(result, cfg.gates, free_space(result.T).share).accepted

    up = _up(plane, flt.plane.normal)
    log.info("table normal (base frame) %s, from the %s", np.round(up, 4).tolist(),
             "support plane found" if plane is not None else "configuration")
    with timer.stage("registration"):
        viewpoint = None if T_bc is None else T_bc[:3, 3]
        resample = None
        if T_bc is not None and part.mesh is not None and cfg.model.visible_only:
            def resample(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                return part.samples_at(C, cfg.model, T_bc, intrinsics)
        reg = align(model_pts, model_nrm, pts, cfg.registration, accept=accept,
                    viewpoint=viewpoint, resample=resample, mesh=part.mesh,
                    measured_pts=measured, measured_neighbours=neighbours,
                    measured_returns=returns, measured_neighbour_rays=neighbour_dirs,
                    up=up)
    with timer.stage("gates"):
        fs = free_space(reg.T)
        verdict = gates.evaluate(reg, cfg.gates, fs.share)
    for key, value in reg.timings_ms.items():
        timer.ms[f"registration.{key}"] = float(value)
    timer.ms["total"] = (time.perf_counter() - timer.start) * 1e3
    finite = bool(np.isfinite(reg.T).all())
    result = AlignmentResult(
        accepted=bool(verdict.accepted) and finite,
        reasons=list(verdict.reasons) or ([] if finite else ["no finite correction"]),
        correction=np.asarray(reg.T, dtype=np.float64),
        kuka=kuka_from_matrix(reg.T) if finite else None,
        fitness=float(reg.fitness),
        rmse_m=float(reg.rmse_m),
        constraint=reg.constraint.as_list(),
        timings_ms=timer.ms,
        scene_points=pts,
        model_points=model_pts,
        weak=list(reg.constraint.weak),
        free_space=float(fs.share),
        method=reg.method,
        used_global=bool(reg.used_global),
        peak=reg.peak,
        uncertainty=reg.uncertainty,
        table_normal=up,
        uncertain_only=bool(verdict.uncertain_only) and finite,
    )
    log.info("alignment %s: kuka=%s fitness=%.3f rmse=%.2f mm method=%s reasons=%s",
             "accepted" if result.accepted else "rejected",
             result.kuka.as_dict() if result.kuka else None, result.fitness,
             result.rmse_m * 1e3, result.method, result.reasons)
    return result

"""The plan's report: lines for a person, and one JSON object for a program."""

from __future__ import annotations

import math

from weldcorr.plan.prediction import FIT_MARGIN, Prediction
from weldcorr.plan.sweep import SweepRow


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _fmt(x: float, spec: str) -> str:
    return format(x, spec) if math.isfinite(x) else ("free" if x == math.inf else "-")


def prediction_json(pred: Prediction) -> dict:
    """The prediction, machine-readable (mm, degrees; null for an infinite or unknown figure)."""
    plan = pred.plan
    mm, mm90 = pred.sigma_quantiles("sigma_mm")
    deg, deg90 = pred.sigma_quantiles("sigma_deg")
    lim = plan.limits
    return {
        "part": plan.part.name, "camera": plan.preset.name, "frames": plan.frames,
        "sensor": {"source": plan.sensor.source, "noise_scale": plan.sensor.noise_scale,
                   "correlation_px": plan.sensor.correlation_px,
                   "static_share": plan.sensor.static_share},
        "mounting": plan.mounting.as_json(),
        "tolerance": {"shift_mm": plan.tolerance.shift_mm, "yaw_deg": plan.tolerance.yaw_deg},
        "samples": plan.samples, "seed": plan.seed,
        "limits": {"max_uncertainty_mm": lim.max_uncertainty_mm,
                   "max_uncertainty_deg": lim.max_uncertainty_deg},
        "accepted_share": pred.accepted_share, "marginal_share": pred.marginal_share,
        "in_view_share": pred.in_view_share,
        "sigma_mm_median": _num(mm), "sigma_mm_p90": _num(mm90),
        "sigma_deg_median": _num(deg), "sigma_deg_p90": _num(deg90),
        "nominal": pred.nominal.as_json(),
        "advice": advice(pred),
    }


def advice(pred: Prediction) -> list[str]:
    """What would help where the prediction falls short (empty where every pose passes)."""
    if pred.accepted_share >= 1.0:
        return []
    out = []
    lim = pred.plan.limits
    if pred.in_view_share < 1.0:
        out.append(f"{100 * (1 - pred.in_view_share):.0f} % of the range puts part of the part "
                   "out of view or range: mount the camera farther off or aim it at the work "
                   "area's centre")
    mm90 = pred.sigma_quantiles("sigma_mm")[1]
    deg90 = pred.sigma_quantiles("sigma_deg")[1]
    if mm90 > lim.max_uncertainty_mm or deg90 > lim.max_uncertainty_deg:
        share = pred.plan.sensor.static_share
        frames = ("more frames help little (a static share of the noise, "
                  f"{share:.2f}, does not average), " if share >= 0.3 else "more frames, ")
        out.append(f"too uncertain (weakest: {pred.nominal.weak.name}): a nearer camera, "
                   f"{frames}or another angle that sees the faces of the picture squarely "
                   "(weldcorr plan --sweep compares mountings)")
    return out


def prediction_lines(pred: Prediction) -> list[str]:
    plan = pred.plan
    mm, mm90 = pred.sigma_quantiles("sigma_mm")
    deg, deg90 = pred.sigma_quantiles("sigma_deg")
    lim = plan.limits
    n = pred.nominal
    sensor = ("the preset's noise" if plan.sensor.source == "preset" else
              f"measured noise x{plan.sensor.noise_scale:.2f} of the preset's")
    lines = [
        f"plan: {plan.part.name} seen by {plan.preset.name} ({plan.preset.label}), "
        f"{plan.mounting.describe()}, {plan.frames} frame(s), {sensor}, correlation "
        f"{plan.sensor.correlation_px:.2f} px, static share {plan.sensor.static_share:.2f}",
        f"nominal pose: {n.pixels} pixels on the part"
        + ("" if n.grid_step == 1 else f" (the pipeline keeps 1 row and column in "
           f"{n.grid_step}: [filters.budget] pixels, correlation_factor)")
        + f", information inflation {n.inflation:.1f}, predicted 1 sigma "
        f"{_fmt(n.sigma_mm, '.3g')} mm / {_fmt(n.sigma_deg, '.3g')} deg"
        + ("" if n.in_view else " (NOT wholly in view and range)"),
        f"weakest direction: {n.weak.name} ({_fmt(n.weak.sigma_mm, '.3g')} mm vertex RMS, "
        "1 sigma)",
        f"over {plan.samples} poses within ±{plan.tolerance.shift_mm:g} mm / "
        f"±{plan.tolerance.yaw_deg:g} deg: {100 * pred.in_view_share:.0f} % wholly in view, "
        f"{100 * pred.accepted_share:.0f} % predicted accepted (1 sigma within "
        f"{lim.max_uncertainty_mm:g} mm and {lim.max_uncertainty_deg:g} deg), of them "
        f"{100 * pred.marginal_share:.0f} % marginal (within {FIT_MARGIN:g} times a limit)",
        f"predicted 1 sigma: median {_fmt(mm, '.3g')} mm / {_fmt(deg, '.3g')} deg, 90th "
        f"percentile {_fmt(mm90, '.3g')} mm / {_fmt(deg90, '.3g')} deg",
    ]
    lines += [f"advice: {a}" for a in advice(pred)]
    return lines


def sweep_lines(rows: list[SweepRow], top: int) -> list[str]:
    lines = [f"{'rank':>4} {'dist m':>6} {'az deg':>6} {'tilt':>5} {'accepted':>8} "
             f"{'in view':>7} {'sigma mm med/p90':>17} {'sigma deg med/p90':>18}  weakest"]
    for i, r in enumerate(rows[:top], 1):
        p = r.prediction
        mm, mm90 = p.sigma_quantiles("sigma_mm")
        deg, deg90 = p.sigma_quantiles("sigma_deg")
        lines.append(f"{i:>4} {r.distance_m:>6.2f} {r.azimuth_deg:>6.0f} {r.tilt_deg:>5.1f} "
                     f"{100 * p.accepted_share:>7.0f}% {100 * p.in_view_share:>6.0f}% "
                     f"{_fmt(mm, '.3g'):>8}/{_fmt(mm90, '.3g'):<8} "
                     f"{_fmt(deg, '.3g'):>9}/{_fmt(deg90, '.3g'):<8}  {p.nominal.weak.name}")
    if len(rows) > top:
        lines.append(f"... {len(rows) - top} more mountings (--top N, or --json for all)")
    return lines

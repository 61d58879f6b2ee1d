"""``weldcorr plan --sweep``: the prediction over a grid of mountings, best first.

Every mounting is judged on the same poses of the part (the same seed), so two mountings
differ by where the camera stands, not by the draw. Best first: the larger predicted accepted
share, then the smaller 90th percentile of the predicted sigma (mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from weldcorr.errors import InputError
from weldcorr.plan.inputs import mounting_from_placement
from weldcorr.plan.prediction import Plan, Prediction, predict

#: Default grid: azimuth every 45 deg, tilt 25-50 deg from vertical, 3 distances over the
#: preset's mounting range.
AZIMUTHS_DEG = tuple(float(a) for a in range(0, 360, 45))
TILTS_DEG = (25.0, 37.5, 50.0)


@dataclass(frozen=True)
class Grid:
    """The mountings of a sweep (degrees, metres)."""

    azimuths_deg: tuple[float, ...]
    tilts_deg: tuple[float, ...]
    distances_m: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("azimuths_deg", "tilts_deg", "distances_m"):
            values = getattr(self, name)
            if not values or not all(math.isfinite(v) for v in values):
                raise InputError(f"sweep {name.split('_')[0]}: give at least one finite value")
        if len(self) > 2000:
            raise InputError(f"sweep of {len(self)} mountings: at most 2000")

    def __len__(self) -> int:
        return len(self.azimuths_deg) * len(self.tilts_deg) * len(self.distances_m)

    @classmethod
    def for_preset(cls, preset, azimuths=None, tilts=None, distances=None) -> Grid:
        lo, hi = preset.mounting_range_m
        d = tuple(np.round(np.linspace(lo, hi, 3), 3).tolist()) if distances is None else distances
        return cls(tuple(azimuths or AZIMUTHS_DEG), tuple(tilts or TILTS_DEG), tuple(d))


def parse_values(text: str, what: str) -> tuple[float, ...]:
    """``"0,90,180"`` or a range ``"START:STOP:STEP"`` (STOP included where the steps meet it)."""
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            n = int(math.floor((stop - start) / step + 1e-9)) + 1
            if n > 1000:
                raise InputError(f"--{what} {text}: more than 1000 values")
            return tuple(round(start + i * step, 6) for i in range(n))
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise InputError(f"--{what} {text!r}: give comma-separated numbers or "
                         "START:STOP:STEP") from None


@dataclass(frozen=True)
class SweepRow:
    """One mounting's prediction."""

    distance_m: float
    azimuth_deg: float
    tilt_deg: float
    prediction: Prediction

    def as_json(self) -> dict:
        p = self.prediction
        mm, mm90 = p.sigma_quantiles("sigma_mm")
        deg, deg90 = p.sigma_quantiles("sigma_deg")

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {"distance_m": self.distance_m, "azimuth_deg": self.azimuth_deg,
                "tilt_deg": self.tilt_deg, "accepted_share": p.accepted_share,
                "marginal_share": p.marginal_share,
                "in_view_share": p.in_view_share, "sigma_mm_median": num(mm),
                "sigma_mm_p90": num(mm90), "sigma_deg_median": num(deg),
                "sigma_deg_p90": num(deg90), "weak_direction": p.nominal.weak.name,
                "nominal_in_view": p.nominal.in_view}


def _key(row: SweepRow) -> tuple[float, float]:
    p90 = row.prediction.sigma_quantiles("sigma_mm")[1]
    return (-row.prediction.accepted_share, p90 if math.isfinite(p90) else math.inf)


def sweep(plan: Plan, grid: Grid) -> list[SweepRow]:
    """The prediction at every mounting of ``grid`` (``plan``'s own mounting is not used),
    best first."""
    rows = []
    for d in grid.distances_m:
        for tilt in grid.tilts_deg:
            for az in grid.azimuths_deg:
                m = mounting_from_placement(d, az, tilt)
                pred, _ = predict(plan.with_mounting(m), require_nominal_in_view=False)
                rows.append(SweepRow(float(d), float(az) % 360.0, float(tilt), pred))
    return sorted(rows, key=_key)

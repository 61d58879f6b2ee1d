"""The camera's noise as one capture shows it: ``SensorModel``, ``measure``, ``inflation``.

Measured on the organized frames (camera coordinates) inside the part's region: each pixel's
depth minus a plane fitted to its ``window_px`` x ``window_px`` neighbourhood (every pixel of
it returned, the fit's own RMS not above twice the median: windows over a crease or a depth
step are left out). A local plane rather than the fitted part: it needs no pose, so it is the
same before the fit, on a bare plate (``weldcorr camera-check``) and on any surface flat over a
window, and it cannot mistake a pose error for noise. The plane takes part of correlated noise
with it; the residuals' autocorrelation at lags 1-3 is matched to the one a Gaussian-correlated
noise leaves after the same fit (computed exactly), which gives the correlation length and the
noise level before the fit.

- ``noise_m``: one frame's noise (1 sigma) over the region; ``noise_by_range``: the same per
  range (camera z) quartile;
- ``temporal_m``: the per-pixel spread over frames (the part more frames average); with it
  ``static_share``: the share of one frame's noise variance that is the same in every frame;
- ``correlation_px``: the distance (pixels) at which the noise's autocorrelation falls to 1/e;
- ``inflation``: the factor the covariance of the correction is multiplied by, because
  correlated points do not each carry independent information: ``inflation_factor`` of the
  correlation length in units of the points' spacing ``spacing_px`` (1 where the fit weighs
  every pixel, k for every k-th pixel: ``for_spacing``), or ``block_inflation`` where it weighs
  voxel means ``spacing_px`` pixels wide (``for_voxels``).

The fit's weights come from its own residuals (``weldcorr.registration.rays``); the model sets
their floor there (``rays.with_sensor``) and the inflation of the covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Literal

import numpy as np
from scipy import ndimage

from weldcorr.config.sensor import SensorConfig
from weldcorr.errors import InputError

_LAGS = (1, 2, 3)
_KERNEL_GRID = np.round(np.arange(0.0, 10.0001, 0.02), 4)  # Gaussian kernel sigma, pixels


def inflation_factor(correlation_px: float, independent_px: float = 1.0) -> float:
    """The covariance's inflation for noise correlated over ``correlation_px`` (1/e distance
    of its autocorrelation, pixels): exactly 1 at or below ``independent_px``; above it the
    correlated patch's area in pixels (the sum of the autocorrelation over the pixel grid)
    less the patch of ``independent_px`` taken as one pixel, so that it grows from 1."""
    if not math.isfinite(correlation_px) or correlation_px <= independent_px:
        return 1.0

    def patch(length: float) -> float:
        if length <= 0:
            return 1.0
        k = int(math.ceil(4 * length))
        d = np.arange(-k, k + 1, dtype=float)
        g = np.exp(-(d**2) / length**2)
        return float(g.sum() ** 2)  # separable: exp(-(x^2 + y^2) / L^2)

    return max(1.0, patch(correlation_px) - patch(independent_px) + 1.0)


def _block_ratio(length: float, block_px: float) -> float:
    """Along one image axis: the correlation a block mean of ``block_px`` pixels shares with
    the blocks that tile the line (itself included), over its own variance (1 for
    independent pixels; the line's sum of the autocorrelation for one-pixel blocks)."""
    if length <= 0:
        return 1.0
    half = block_px / 2
    k = int(math.ceil(half + 0.5))
    i = np.arange(-k, k + 1, dtype=float)
    w = np.clip(np.minimum(i + 0.5, half) - np.maximum(i - 0.5, -half), 0.0, 1.0)
    m = int(math.ceil(4 * length))
    d = np.arange(-m, m + 1, dtype=float)
    line = float(np.exp(-(d**2) / length**2).sum())
    rho = np.exp(-np.subtract.outer(i, i) ** 2 / length**2)
    return float(w.sum()) * line / float(w @ rho @ w)


def block_inflation(correlation_px: float, block_px: float,
                    independent_px: float = 1.0) -> float:
    """The covariance's inflation for points that each average a block of ``block_px`` x
    ``block_px`` pixels (a voxel grid over the pixels: the fit weighs each by its own
    residuals' spread, which already holds the correlation inside the block, not that
    between neighbouring blocks). The same rule as ``inflation_factor``: 1 at or below
    ``independent_px``, above it the blocks' share of correlation (separable: the square
    of one axis's) less that of an ``independent_px`` correlation, plus 1. One-pixel blocks
    give ``inflation_factor``'s value."""
    if not math.isfinite(correlation_px) or correlation_px <= independent_px:
        return 1.0
    block = max(float(block_px), 1.0)
    return max(1.0, _block_ratio(correlation_px, block) ** 2
               - _block_ratio(independent_px, block) ** 2 + 1.0)


@dataclass(frozen=True)
class SensorModel:
    """The camera's noise in one capture (see the module docstring). Metres, pixels."""

    noise_m: float
    correlation_px: float
    inflation: float
    pixels: int
    frames: int
    temporal_m: float | None = None
    static_share: float | None = None
    noise_by_range: tuple[tuple[float, float], ...] = ()
    source: Literal["measured", "prior"] = "measured"
    independent_px: float = 1.0
    spacing_px: float = 1.0

    def __post_init__(self) -> None:
        for name in ("noise_m", "correlation_px"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"sensor model {name} must be finite and >= 0, got {v}")
        if not (math.isfinite(self.inflation) and self.inflation >= 1):
            raise InputError(f"sensor model inflation must be >= 1, got {self.inflation}")
        if self.static_share is not None and not 0 <= self.static_share <= 1:
            raise InputError(f"sensor model static_share must be in [0, 1], got "
                             f"{self.static_share}")
        if self.temporal_m is not None and not (math.isfinite(self.temporal_m)
                                                and self.temporal_m >= 0):
            raise InputError(f"sensor model temporal_m must be finite and >= 0, got "
                             f"{self.temporal_m}")
        if not (math.isfinite(self.spacing_px) and self.spacing_px >= 1):
            raise InputError(f"sensor model spacing_px must be >= 1, got {self.spacing_px}")
        object.__setattr__(self, "noise_by_range", tuple(
            (float(z), float(s)) for z, s in self.noise_by_range))

    def for_spacing(self, spacing_px: float) -> SensorModel:
        """The same model for a fit that weighs single pixels ``spacing_px`` pixels apart
        (>= 1: every k-th pixel): ``inflation_factor`` with both lengths in units of the
        spacing (``independent_px`` too is a length in pixels)."""
        spacing = max(float(spacing_px), 1.0)
        return replace(self, spacing_px=spacing, inflation=inflation_factor(
            self.correlation_px / spacing, self.independent_px / spacing))

    def for_voxels(self, spacing_px: float) -> SensorModel:
        """The same model for a fit that weighs the means of voxels ``spacing_px`` pixels
        wide (>= 1; ``block_inflation``)."""
        spacing = max(float(spacing_px), 1.0)
        return replace(self, spacing_px=spacing, inflation=block_inflation(
            self.correlation_px, spacing, self.independent_px))

    @classmethod
    def prior(cls, cfg: SensorConfig) -> SensorModel | None:
        """The configured prior, None without one (then the pixels count as independent)."""
        if cfg.correlation_px <= 0:
            return None
        return cls(cfg.noise_mm * 1e-3, cfg.correlation_px,
                   inflation_factor(cfg.correlation_px, cfg.independent_px), 0, 0,
                   static_share=cfg.static_share, source="prior",
                   independent_px=cfg.independent_px)

    def as_json(self) -> dict:
        """The figures in user units (mm, pixels)."""
        return {
            "source": self.source, "noise_mm": self.noise_m * 1e3,
            "temporal_mm": None if self.temporal_m is None else self.temporal_m * 1e3,
            "static_share": self.static_share, "correlation_px": self.correlation_px,
            "inflation": self.inflation, "spacing_px": self.spacing_px, "pixels": self.pixels,
            "frames": self.frames,
            "noise_by_range": [{"range_m": z, "noise_mm": s * 1e3}
                               for z, s in self.noise_by_range],
        }


def _box(x: np.ndarray, w: int) -> np.ndarray:
    return ndimage.uniform_filter(x, w, mode="constant")


@lru_cache(maxsize=8)
def _residual_acf_table(window_px: int) -> tuple[np.ndarray, np.ndarray]:
    """For each Gaussian kernel sigma of ``_KERNEL_GRID``: the autocorrelation at ``_LAGS``
    (K, len(_LAGS)) of unit noise smoothed by that kernel after the centred box (the local
    plane fit at its centre), and its variance (K,) as a share of the noise's. Separable: the
    noise's autocorrelation and the box are products of one function per axis."""
    k = 3 * window_px + 40
    d = np.arange(-k, k + 1, dtype=float)
    rho = np.zeros((len(_KERNEL_GRID), len(_LAGS)))
    var = np.zeros(len(_KERNEL_GRID))
    lags = np.array(_LAGS)
    for i, s in enumerate(_KERNEL_GRID):
        g = (d == 0).astype(float) if s == 0 else np.exp(-(d**2) / (4 * s * s))
        b = ndimage.uniform_filter1d(g, window_px, mode="constant")
        bb = ndimage.uniform_filter1d(b, window_px, mode="constant")
        # r(x, y) = g(x) g(y) - 2 (Bg)(x) (Bg)(y) + (BBg)(x) (BBg)(y), at y = 0
        r = g * g[k] - 2 * b * b[k] + bb * bb[k]
        var[i] = r[k]
        rho[i] = r[k + lags] / r[k]
    return rho, var


def _local_plane(z: np.ndarray, valid: np.ndarray, w: int,
                 min_share: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """(residual of each valid pixel from a plane fitted to the valid pixels of its w x w
    window, the fit's RMS); NaN where fewer than ``min_share`` of the window returned."""
    h, wd = z.shape
    v, u = np.mgrid[0:h, 0:wd].astype(float)
    u -= wd / 2
    v -= h / 2
    m = valid.astype(float)
    zz = np.where(valid, z, 0.0)
    zc = zz - (zz.sum() / max(m.sum(), 1.0))  # centred: better conditioned sums
    zc *= m
    S = {k: _box(x, w) for k, x in (("1", m), ("u", u * m), ("v", v * m), ("uu", u * u * m),
                                     ("uv", u * v * m), ("vv", v * v * m), ("z", zc),
                                     ("uz", u * zc), ("vz", v * zc), ("zz", zc * zc))}
    enough = valid & (S["1"] >= min_share)
    S = {k: x[enough] for k, x in S.items()}  # the sums of the fitted pixels only
    A = np.empty((len(S["1"]), 3, 3))
    for r, row in enumerate((("1", "u", "v"), ("u", "uu", "uv"), ("v", "uv", "vv"))):
        for c, key in enumerate(row):
            A[:, r, c] = S[key]
    b = np.stack([S["z"], S["uz"], S["vz"]], -1)
    beta = np.linalg.solve(A, b[..., None])[..., 0]
    n = S["1"] * w * w
    rss = (S["zz"] - np.einsum("ij,ij->i", beta, b)) * w * w
    res = np.full(z.shape, np.nan)
    rms = np.full(z.shape, np.nan)
    fit = beta[:, 0] + beta[:, 1] * u[enough] + beta[:, 2] * v[enough]
    res[enough] = zc[enough] - fit
    rms[enough] = np.sqrt(np.maximum(rss, 0.0) / np.maximum(n - 3, 1.0))
    return res, rms


def _lag_products(r: np.ndarray, lag: int) -> tuple[float, int]:
    """Sum of r(x) r(x + lag) over both image axes and how many pairs (NaN: none)."""
    total, count = 0.0, 0
    for a, b in ((r[:, :-lag], r[:, lag:]), (r[:-lag, :], r[lag:, :])):
        p = a * b
        ok = np.isfinite(p)
        total += float(p[ok].sum())
        count += int(ok.sum())
    return total, count


def _kernel(rho: np.ndarray, window_px: int) -> int:
    """Index into ``_KERNEL_GRID`` of the kernel whose residual autocorrelation matches."""
    table, _ = _residual_acf_table(window_px)
    return int(np.argmin(((table - rho) ** 2).sum(axis=1)))


def central_window(usable: np.ndarray, max_pixels: int) -> tuple[slice, slice]:
    """(rows, columns) of the central part of the (H, W) ``usable`` pixels (same aspect) with
    at most ``max_pixels`` usable ones (all of them where there are no more): the
    autocorrelation needs whole neighbourhoods, not a thinned grid."""
    count = int(np.count_nonzero(usable))
    if count <= max_pixels:
        return slice(None), slice(None)
    rows, cols = np.nonzero(usable)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    scale = math.sqrt(max_pixels / count)
    h, w = max(int((r1 - r0) * scale), 1), max(int((c1 - c0) * scale), 1)
    rs, cs = (r0 + r1 - h) // 2, (c0 + c1 - w) // 2
    return slice(rs, rs + h), slice(cs, cs + w)


def measure(frames_z: np.ndarray, usable: np.ndarray, cfg: SensorConfig,
            windowed: bool = False) -> SensorModel | None:
    """The sensor model of a capture: ``frames_z`` (n, H, W) each frame's depth (camera z,
    metres; NaN or <= 0: no return), ``usable`` (H, W) the pixels to measure on (the part's
    region, edges removed). None where fewer than ``cfg.min_pixels`` residuals remain.
    ``windowed``: both are already ``central_window``'s part (the caller cut it before
    copying the frames)."""
    Z = np.asarray(frames_z, dtype=float)
    if Z.ndim == 2:
        Z = Z[None]
    usable = np.asarray(usable, dtype=bool)
    if Z.shape[1:] != usable.shape:
        raise InputError(f"sensor model: frames {Z.shape[1:]} and usable pixels "
                         f"{usable.shape} differ in shape")
    if not windowed:
        rows, cols = central_window(usable, cfg.max_pixels)
        Z, usable = Z[:, rows, cols], usable[rows, cols]
    n, w = len(Z), cfg.window_px
    ok = usable & (np.isfinite(Z) & (Z > 0)).all(axis=0)
    if np.count_nonzero(ok) < cfg.min_pixels:
        return None
    zbar = np.where(ok, np.where(ok[None], Z, 0.0).mean(axis=0), np.nan)
    res, rms = _local_plane(zbar, ok, w)
    fin = np.isfinite(res)
    if np.count_nonzero(fin) < cfg.min_pixels:
        return None
    keep = fin & (rms <= 2.0 * np.median(rms[fin]))
    mad = 1.4826 * np.median(np.abs(res[keep])) if keep.any() else 0.0
    keep &= np.abs(res) <= 4.0 * mad if mad > 0 else keep
    if np.count_nonzero(keep) < cfg.min_pixels:
        return None
    r = np.where(keep, res, np.nan)
    s0 = float(np.nanmean(r**2))
    rho = []
    for lag in _LAGS:
        total, count = _lag_products(r, lag)
        rho.append(total / count / s0 if count and s0 > 0 else 0.0)
    i = _kernel(np.array(rho), w)
    _, var_share = _residual_acf_table(w)
    gain = float(var_share[i])  # the fit's residual variance per unit noise variance
    corr = 2.0 * float(_KERNEL_GRID[i])
    mean_var = s0 / gain  # the noise of the frames' mean
    temporal = static = None
    single_var = mean_var
    if n > 1:  # each pixel's spread about its own mean: no surface to remove
        dv = np.square(Z - zbar[None]).sum(axis=0) / (n - 1)
        t_var = float(np.mean(dv[keep]))
        temporal = math.sqrt(t_var)
        static_var = max(mean_var - t_var / n, 0.0)
        single_var = static_var + t_var
        static = static_var / single_var if single_var > 0 else 0.0
    by_range = []
    zk = zbar[keep]
    rk = res[keep]
    if len(zk) >= 4 * 200:
        edges = np.quantile(zk, [0, 0.25, 0.5, 0.75, 1.0])
        scale = math.sqrt(single_var / mean_var) if mean_var > 0 else 1.0
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = (zk >= lo) & (zk <= hi)
            by_range.append((float(np.median(zk[sel])),
                             float(np.sqrt(np.mean(rk[sel] ** 2) / gain)) * scale))
    return SensorModel(math.sqrt(single_var), corr, inflation_factor(corr, cfg.independent_px),
                       int(np.count_nonzero(keep)), n, temporal, static, tuple(by_range),
                       independent_px=cfg.independent_px)

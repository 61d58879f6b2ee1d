"""Pictures of a plan: where on the part the information comes from, and a sweep's map.

``information_png``: the camera's view of the part at its nominal pose; each pixel coloured by
its share of the information about the weakest direction (the motion the pixels hold least),
light grey where a pixel sees the part but says (almost) nothing about that motion, white off
the part. Those coloured faces are
the ones to keep in view, unshadowed and square to the camera. ``sweep_png``: the predicted
accepted share over azimuth and tilt, one panel per distance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from weldcorr.errors import InputError
from weldcorr.plan.information import PixelInformation
from weldcorr.plan.prediction import Prediction
from weldcorr.plan.sweep import SweepRow


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def information_image(info: PixelInformation, twist: np.ndarray, shape: tuple[int, int]
                      ) -> np.ndarray:
    """(H/stride, W/stride) float image: each sampled pixel's information about ``twist``
    ((J twist)^2 weight) as a share of the largest; NaN off the part."""
    h, w = (shape[0] + info.stride - 1) // info.stride, (shape[1] + info.stride - 1) // info.stride
    img = np.full((h, w), np.nan)
    if len(info.weight):
        c = (info.J @ twist) ** 2 * info.weight
        top = float(c.max())
        img[info.rows // info.stride, info.cols // info.stride] = c / top if top > 0 else 0.0
    return img


def _save(fig, path: Path) -> Path:
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        _pyplot().close(fig)
    return path


def information_png(prediction: Prediction, info: PixelInformation, path: Path) -> Path:
    """Write the information picture of the nominal pose to ``path`` (PNG)."""
    plt = _pyplot()
    plan, weak = prediction.plan, prediction.nominal.weak
    K = plan.preset.intrinsics
    g = info.grid_step  # the pixels the pipeline processes: every g-th row and column
    img = information_image(info, weak.twist, (-(-K.height // g), -(-K.width // g)))
    on_part = np.isfinite(img)
    fig, ax = plt.subplots(figsize=(7.5, 7.5 * K.height / K.width + 1.2))
    ax.set_facecolor("white")
    grey = np.where(on_part & (np.nan_to_num(img) < 0.02), 1.0, np.nan)
    ax.imshow(grey, cmap="gray", vmin=0, vmax=1.6, interpolation="nearest")
    shown = np.where(on_part & (np.nan_to_num(img) >= 0.02), img, np.nan)
    im = ax.imshow(shown, cmap="inferno", vmin=0, vmax=1, interpolation="nearest")
    if on_part.any():
        r, c = np.nonzero(on_part)
        pad = 10
        ax.set_xlim(max(c.min() - pad, 0), min(c.max() + pad, img.shape[1] - 1))
        ax.set_ylim(min(r.max() + pad, img.shape[0] - 1), max(r.min() - pad, 0))
    ax.set_xticks([])
    ax.set_yticks([])
    sig = weak.sigma_mm
    ax.set_title(f"{plan.part.name} seen by {plan.preset.name} ({plan.mounting.describe()})\n"
                 f"weakest: {weak.name}, 1 sigma {sig:.3g} mm (vertex RMS)", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.04, label="information about the weakest direction "
                 "(share of the most)")
    fig.tight_layout()
    return _save(fig, path)


def sweep_png(rows: list[SweepRow], path: Path) -> Path:
    """Write the sweep's map (accepted share over azimuth x tilt, a panel per distance)."""
    plt = _pyplot()
    dists = sorted({r.distance_m for r in rows})
    azs = sorted({r.azimuth_deg for r in rows})
    tilts = sorted({r.tilt_deg for r in rows})
    fig, axes = plt.subplots(1, len(dists), figsize=(3.2 * len(dists) + 1.2, 3.4), squeeze=False)
    im = None
    for ax, d in zip(axes[0], dists, strict=True):
        grid = np.full((len(tilts), len(azs)), np.nan)
        for r in rows:
            if r.distance_m == d:
                grid[tilts.index(r.tilt_deg), azs.index(r.azimuth_deg)] = (
                    r.prediction.accepted_share)
        im = ax.imshow(grid, vmin=0, vmax=1, cmap="viridis", aspect="auto", origin="lower")
        ax.set_xticks(range(len(azs)), [f"{a:g}" for a in azs], fontsize=7)
        ax.set_yticks(range(len(tilts)), [f"{t:g}" for t in tilts], fontsize=7)
        ax.set_xlabel("azimuth (deg)")
        ax.set_title(f"{d:.2f} m", fontsize=9)
        for i in range(len(tilts)):
            for j in range(len(azs)):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{100 * grid[i, j]:.0f}", ha="center", va="center",
                            fontsize=6, color="white" if grid[i, j] < 0.6 else "black")
    axes[0][0].set_ylabel("tilt from vertical (deg)")
    fig.colorbar(im, ax=axes[0].tolist(), fraction=0.03, label="predicted accepted share")
    return _save(fig, path)

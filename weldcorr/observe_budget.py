"""Point budgets of ``observe``: at most so many points for the registration, whatever the
camera's pixel count (``[filters.budget]``). A coarser voxel grid for the scene cloud, a pixel
stride for the ray points; both say how far apart the points they keep lie, for the sensor
model (``weldcorr.sensor.SensorModel.for_spacing``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator

import numpy as np

from weldcorr.filters.image_crop import ImageCrop
from weldcorr.filters.voxel import voxel_downsample

log = logging.getLogger("weldcorr.observe")


def _strides() -> Iterator[tuple[int, int]]:
    """Pixel strides (rows, columns), fewest pixels dropped first: 1 x 2, 2 x 2, 2 x 3, ..."""
    kr, kc = 1, 2
    while True:
        yield kr, kc
        kr, kc = (kc, kc) if kr < kc else (kr, kc + 1)


def pixel_stride(parts: list[tuple[np.ndarray, np.ndarray]], width: int,
                 crop: ImageCrop | None, budget: int) -> tuple[list, float]:
    """The pixels of ``parts`` ((frame, flat pixel indices of a ``width``-wide image or crop)
    each) on every kc-th column of every kr-th row of the whole image, the finest stride that
    leaves at most ``budget`` (0: no budget), and the points' spacing in pixels, sqrt(kr kc)
    (1: all kept): a correlated patch holds 1 / (kr kc) of its pixels."""
    n = sum(len(px) for _, px in parts)
    if budget <= 0 or n <= budget:
        return parts, 1.0
    r0, c0 = (0, 0) if crop is None else (crop.r0, crop.c0)
    rc = [np.divmod(np.asarray(px, dtype=np.intp), width) for _, px in parts]
    for kr, kc in _strides():
        if kr * kc * budget < n:  # cannot fit
            continue
        keep = [((r + r0) % kr == 0) & ((cc + c0) % kc == 0) for r, cc in rc]
        if sum(int(m.sum()) for m in keep) <= budget:
            break
    log.info("ray points: %d over the budget of %d, every %d-th pixel of every %d-th row "
             "kept", n, budget, kc, kr)
    return [(f, px[m]) for (f, px), m in zip(parts, keep, strict=True)], math.sqrt(kr * kc)


def within_budget(raw: np.ndarray, pts: np.ndarray, voxel_m: float, budget: int
                  ) -> tuple[np.ndarray, float]:
    """``pts`` (the voxel grid of ``raw`` at ``voxel_m``; 0: none) when it holds at most
    ``budget`` points (0: no budget), else the voxel grid of ``raw`` coarse enough to: (points,
    the grid's voxel, metres)."""
    if budget <= 0 or len(pts) <= budget:
        return pts, voxel_m
    n, size = len(pts), voxel_m if voxel_m > 0 else 1e-3
    for _ in range(8):  # a surface's voxel count falls with the voxel's area
        size *= max(math.sqrt(n / budget), 1.0) * 1.02
        pts = voxel_downsample(raw, size)
        n = len(pts)
        if n <= budget:
            break
    log.info("scene: %d points over the budget of %d; voxel grid of %.2f mm, %d points",
             len(raw), budget, size * 1e3, n)
    return pts, size

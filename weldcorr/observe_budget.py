"""Point budgets of ``observe``: at most so many pixels for the per-pixel stages and points
for the registration, whatever the camera's pixel count (``[filters.budget]``). Every k-th
row and column of the image (``weldcorr.filters.image_decimate``: k for the pixel count, at
least the prior's correlation length times ``correlation_factor``; the config then in that
grid's pixels), a coarser voxel grid for the scene cloud, a pixel stride for the ray points;
the last two say how far apart the points they keep lie, for the sensor model
(``weldcorr.sensor.SensorModel.for_spacing``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator

import numpy as np

from weldcorr import frames as fr
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.filters.image_crop import ImageCrop
from weldcorr.filters.image_decimate import PixelGrid, correlation_step, decimation_step
from weldcorr.filters.voxel import voxel_downsample
from weldcorr.observe_crop import processed_shape, rough_intrinsics
from weldcorr.part_model import INTRINSICS_STEP_PX

log = logging.getLogger("weldcorr.observe")


def pixel_grid(frames, T_bc, box, cfg: PipelineConfig
               ) -> tuple[PixelGrid, PipelineConfig] | None:
    """The grid of every k-th row and column the per-pixel stages run on when the area they
    process (``observe_crop.processed_shape``) holds more than ``[filters.budget] pixels``,
    with the config in the grid's pixels (``on_grid``); None: every pixel (no budget, within
    it, or frames not organized and of one size)."""
    budget = cfg.filters.budget.pixels
    correlated = prior_step(cfg) > 1
    shape = fr.organized_shape(frames) if budget > 0 or correlated else None
    if shape is None or (not correlated and shape[0] * shape[1] <= budget):
        return None  # the whole image fits: no crop to place
    return grid_for(shape, T_bc, box, cfg, rough_intrinsics(frames[0], cfg))


def prior_step(cfg: PipelineConfig, correlation_px: float | None = None,
               independent_px: float | None = None) -> int:
    """``correlation_step`` of ``[filters.budget] correlation_factor`` and a correlation
    length (image pixels): ``correlation_px`` / ``independent_px``, else the ``[sensor]``
    prior's."""
    s = cfg.sensor
    return correlation_step(s.correlation_px if correlation_px is None else correlation_px,
                            cfg.filters.budget.correlation_factor,
                            s.independent_px if independent_px is None else independent_px)


def grid_for(shape: tuple[int, int], T_bc, box, cfg: PipelineConfig, K,
             correlation_px: float | None = None, independent_px: float | None = None
             ) -> tuple[PixelGrid, PipelineConfig] | None:
    """``pixel_grid`` of an image of ``shape`` (rows, columns) whose intrinsics are ``K``
    (a capture's rough ones; before any capture, the camera's own: ``weldcorr plan``, the
    service's warm-up): the larger of the pixel count's step and ``prior_step`` (of
    ``correlation_px`` / ``independent_px`` where given: plan's sensor model)."""
    height, width = int(shape[0]), int(shape[1])
    budget = cfg.filters.budget.pixels
    k_corr = prior_step(cfg, correlation_px, independent_px)
    k = 1
    if budget > 0 and height * width > budget:
        rows, cols = processed_shape((height, width), T_bc, box, cfg, K)
        k = decimation_step((rows, cols), budget)
        if k > 1:
            log.info("pixels: %d x %d over the budget of %d, every %d-th row and column "
                     "kept", cols, rows, budget, k)
    if k_corr > k:
        log.info("pixels: noise correlated over %.2f px, every %d-th row and column kept",
                 cfg.sensor.correlation_px if correlation_px is None else correlation_px,
                 k_corr)
        k = k_corr
    if k == 1:
        return None
    grid = PixelGrid(k, height, width)
    return grid, on_grid(cfg, grid, _snapped(K, cfg, (height, width)))


def _snapped(K, cfg: PipelineConfig, shape: tuple[int, int]
             ) -> tuple[float, float, float, float] | None:
    """The image's (fx, fy, cx, cy) as ``part_model.intrinsics_for`` gives them from a fit
    (``K``: ``observe_crop.rough_intrinsics``): the configured ones where they agree within
    ``INTRINSICS_STEP_PX``, else rounded to that step; None where ``K`` is not of the image's
    ``shape`` (rows, columns: no fit, and the configured camera is another one)."""
    if (K.height, K.width) != tuple(shape):
        return None
    cam = cfg.model.camera
    ref = (cam.fx, cam.fy, cam.cx, cam.cy)
    est = (K.fx, K.fy, K.cx, K.cy)
    if (cam.width, cam.height) == (K.width, K.height) and all(
            abs(a - b) <= INTRINSICS_STEP_PX for a, b in zip(est, ref, strict=True)):
        return ref
    step = INTRINSICS_STEP_PX
    return tuple(round(v / step) * step for v in est)


def on_grid(cfg: PipelineConfig, grid: PixelGrid,
            intrinsics: tuple[float, float, float, float] | None) -> PipelineConfig:
    """The config in the grid's pixels: the image's ``intrinsics`` (fx, fy, cx, cy; None: the
    configured camera unchanged) scaled to the grid as the configured camera (a fit to the
    grid's pixels then snaps to them: the same intrinsics, whatever k), the sensor prior's
    lengths in the grid's pixels."""
    cam, k = cfg.model.camera, float(grid.step)
    if intrinsics is not None:
        rows, cols = grid.shape
        fx, fy, cx, cy = grid.scale(*intrinsics)
        cam = cam.model_copy(update={"width": cols, "height": rows, "fx": fx, "fy": fy,
                                     "cx": cx, "cy": cy})
    s = cfg.sensor
    sensor = s.model_copy(update={"correlation_px": s.correlation_px / k,
                                  "independent_px": s.independent_px / k})
    return cfg.model_copy(update={"model": cfg.model.model_copy(update={"camera": cam}),
                                  "sensor": sensor})


def strides() -> Iterator[tuple[int, int]]:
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
    for kr, kc in strides():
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

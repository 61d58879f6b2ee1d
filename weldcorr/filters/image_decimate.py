"""Image decimation: every k-th row and column of an organized frame (``[filters.budget]
pixels``).

A megapixel camera's pixels lie far closer together than anything after the per-pixel stages
uses (the scene goes onto a voxel grid of a millimetre or more and within the point budgets),
so where the image area the per-pixel stages process holds more pixels than the budget, only
every k-th row and column is kept (the smallest k that fits), before any of them runs; where
the camera's noise is correlated over several pixels (active stereo), k is also at least
``correlation_step`` (``[filters.budget] correlation_factor``). The
kept pixels form the grid of a camera of its own: pixel (i, j) of the grid is pixel
(k i, k j) of the image, and with pixel centres at integer coordinates (u = fx x / z + cx,
``cad.camera.Intrinsics``) its intrinsics are fx / k, fy / k, cx / k, cy / k.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PixelGrid:
    """Every ``step``-th row and column (from row 0, column 0) of an image of ``height`` x
    ``width`` pixels."""

    step: int
    height: int
    width: int

    def __post_init__(self) -> None:
        if self.step < 1 or self.height < 1 or self.width < 1:
            raise ValueError(f"pixel grid needs step, height and width >= 1: {self}")

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the grid."""
        return -(-self.height // self.step), -(-self.width // self.step)

    def of(self, frame: np.ndarray) -> np.ndarray:
        """The grid's pixels of an organized (H, W, ...) array (a contiguous copy)."""
        a = np.asarray(frame)
        if a.shape[:2] != (self.height, self.width):
            raise ValueError(f"frame of {a.shape[1]} x {a.shape[0]} pixels, grid of a "
                             f"{self.width} x {self.height} image")
        return np.ascontiguousarray(a[::self.step, ::self.step])

    def frames(self, frames: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The grid's pixels of each frame."""
        return [self.of(f) for f in frames]

    def to_image(self, pixels: np.ndarray) -> np.ndarray:
        """Flat pixel indices of the grid -> flat pixel indices of the image."""
        rows, cols = np.divmod(np.asarray(pixels, dtype=np.intp), self.shape[1])
        return rows * self.step * self.width + cols * self.step

    def scale(self, fx: float, fy: float, cx: float, cy: float
              ) -> tuple[float, float, float, float]:
        """The image's (fx, fy, cx, cy) -> the grid's (pixel centres at integer coordinates)."""
        k = float(self.step)
        return fx / k, fy / k, cx / k, cy / k

    def intrinsics(self, K):
        """``cad.camera.Intrinsics`` of the image -> those of the grid."""
        from cad.camera import Intrinsics

        rows, cols = self.shape
        return Intrinsics(cols, rows, *self.scale(K.fx, K.fy, K.cx, K.cy), K.min_range_m,
                          K.max_range_m)


def correlation_step(correlation_px: float, factor: float, independent_px: float = 1.0) -> int:
    """The grid step the camera's noise correlation allows (``[filters.budget]
    correlation_factor``): floor(``factor`` x ``correlation_px``), the correlation length
    (1/e, image pixels) known before the capture (the sensor prior); 1 where the factor is 0
    or the pixels count as independent (a length at or below ``independent_px``: time of
    flight). Neighbours inside one correlated patch add little information, so keeping one
    pixel per patch loses little."""
    if not (factor > 0 and math.isfinite(correlation_px)) or correlation_px <= independent_px:
        return 1
    return max(1, math.floor(factor * correlation_px + 1e-9))


def decimation_step(shape: tuple[int, int], budget: int) -> int:
    """The smallest k whose every k-th row and column of a ``shape`` (rows, columns) area
    holds at most ``budget`` pixels (0: no budget, 1)."""
    rows, cols = int(shape[0]), int(shape[1])
    if budget <= 0 or rows * cols <= budget:
        return 1
    k = max(int(math.sqrt(rows * cols / budget)), 2)
    while -(-rows // k) * -(-cols // k) > budget:
        k += 1
    return k

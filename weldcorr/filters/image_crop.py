"""Image-space crop: the rectangle of an organized frame where the part's region can appear.

The region of interest (the part's nominal box plus the search margin, base frame) projected
into the image with the calibration and the intrinsics: the bounding rectangle of its eight
corners, plus a pad of pixels for the lookups that read beside a pixel (the jump-edge test,
the ray step's neighbours) and for the lateral noise of the points. Every per-pixel stage runs
on that sub-image only, so their cost follows the part, not the camera's pixel count. A point
of the box can only lie on a pixel of the rectangle (the box is convex and in front of the
camera), so the crop keeps every pixel the box crop keeps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImageCrop:
    """Rows ``r0:r1`` and columns ``c0:c1`` of an image of ``height`` x ``width`` pixels."""

    r0: int
    r1: int
    c0: int
    c1: int
    height: int
    width: int

    def __post_init__(self) -> None:
        if not (0 <= self.r0 < self.r1 <= self.height and 0 <= self.c0 < self.c1 <= self.width):
            raise ValueError(f"image crop outside its {self.width} x {self.height} image: {self}")

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the crop."""
        return self.r1 - self.r0, self.c1 - self.c0

    @property
    def share(self) -> float:
        """The crop's share of the image's pixels."""
        return (self.r1 - self.r0) * (self.c1 - self.c0) / (self.height * self.width)

    @property
    def whole(self) -> bool:
        """Whether the crop is the whole image."""
        return self.shape == (self.height, self.width)

    def of(self, frame: np.ndarray) -> np.ndarray:
        """The crop of an organized (H, W, ...) array (a view)."""
        return np.asarray(frame)[self.r0:self.r1, self.c0:self.c1]

    def frames(self, frames: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The crop of each frame (views)."""
        return [self.of(f) for f in frames]

    def principal_point(self, cx: float, cy: float) -> tuple[float, float]:
        """The principal point (cx, cy) of the whole image in the crop's pixel coordinates."""
        return cx - self.c0, cy - self.r0

    def to_image(self, pixels: np.ndarray) -> np.ndarray:
        """Flat pixel indices of the crop -> flat pixel indices of the whole image."""
        rows, cols = np.divmod(np.asarray(pixels, dtype=np.intp), self.c1 - self.c0)
        return (rows + self.r0) * self.width + cols + self.c0

    def contains(self, pixels: np.ndarray) -> np.ndarray:
        """Which flat pixel indices of the whole image lie in the crop."""
        rows, cols = np.divmod(np.asarray(pixels, dtype=np.intp), self.width)
        return (rows >= self.r0) & (rows < self.r1) & (cols >= self.c0) & (cols < self.c1)

    def paste(self, sub: np.ndarray) -> np.ndarray:
        """A whole-image (H, W, 3) array, NaN outside the crop, ``sub`` inside it."""
        out = np.full((self.height, self.width, 3), np.nan, dtype=np.asarray(sub).dtype)
        out[self.r0:self.r1, self.c0:self.c1] = sub
        return out


def box_crop(lo: np.ndarray, hi: np.ndarray, T_base_camera: np.ndarray, intrinsics,
             shape: tuple[int, int], pad_px: int, min_depth_m: float = 0.01
             ) -> ImageCrop | None:
    """The crop of an (H, W) image (``shape``) that holds the projection of the base-frame box
    lo..hi, grown by ``pad_px`` pixels and clipped to the image. None where the box does not
    project (a corner behind or at the camera) or the intrinsics are not of this image size.
    ``intrinsics``: ``cad.camera.Intrinsics`` (pixels)."""
    H, W = int(shape[0]), int(shape[1])
    if (int(intrinsics.width), int(intrinsics.height)) != (W, H):
        return None
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])], dtype=np.float64)
    T_cb = np.linalg.inv(np.asarray(T_base_camera, dtype=np.float64))
    cam = corners @ T_cb[:3, :3].T + T_cb[:3, 3]
    if not np.isfinite(cam).all() or cam[:, 2].min() < min_depth_m:
        return None
    u = intrinsics.fx * cam[:, 0] / cam[:, 2] + intrinsics.cx
    v = intrinsics.fy * cam[:, 1] / cam[:, 2] + intrinsics.cy
    c0 = int(np.clip(np.floor(u.min()) - pad_px, 0, W))
    c1 = int(np.clip(np.ceil(u.max()) + 1 + pad_px, 0, W))
    r0 = int(np.clip(np.floor(v.min()) - pad_px, 0, H))
    r1 = int(np.clip(np.ceil(v.max()) + 1 + pad_px, 0, H))
    if c1 <= c0 or r1 <= r0:  # the box projects off the image: nothing of it can be seen
        c0, c1, r0, r1 = 0, 1, 0, 1
    return ImageCrop(r0, r1, c0, c1, H, W)

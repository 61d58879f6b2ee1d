"""Image decimation: every k-th row and column is the image of a camera of its own, whose
intrinsics are the image's divided by k (pixel centres at integer coordinates)."""

from __future__ import annotations

import numpy as np
import pytest

from cad.camera import Intrinsics
from weldcorr import frames as fr
from weldcorr.config.pipeline import BudgetConfig
from weldcorr.filters.image_decimate import PixelGrid, correlation_step, decimation_step


def _tilted_plane(K: Intrinsics, depth_m: float = 0.7) -> np.ndarray:
    """An organized frame (H, W, 3) of a plane tilted 30 degrees about the camera's x axis,
    ``depth_m`` in front of it: each pixel's ray (u - cx) / fx, (v - cy) / fy, 1 cut with it."""
    v, u = np.mgrid[0:K.height, 0:K.width].astype(np.float64)
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], axis=-1)
    n = np.array([0.0, np.sin(np.radians(30.0)), np.cos(np.radians(30.0))])
    t = depth_m * n[2] / (d @ n)
    return (d * t[..., None]).astype(np.float32)


def test_decimation_step_is_the_smallest_that_fits() -> None:
    assert decimation_step((424, 512), 450_000) == 1  # Kinect v2: within
    assert decimation_step((480, 848), 450_000) == 1  # D435 848 x 480
    assert decimation_step((720, 1280), 450_000) == 2  # 640 x 360
    assert decimation_step((1200, 1944), 450_000) == 3  # 972 x 600 does not fit
    assert decimation_step((2048, 2448), 450_000) == 4  # 816 x 683 does not fit
    assert decimation_step((2048, 2448), 0) == 1  # no budget
    for rows, cols, budget in ((1200, 1944, 100_000), (101, 99, 1000), (7, 5, 1)):
        k = decimation_step((rows, cols), budget)
        kept = [-(-rows // s) * -(-cols // s) for s in (k - 1, k)]
        assert kept[1] <= budget < kept[0]


def test_the_grid_is_a_camera_with_scaled_intrinsics() -> None:
    K = Intrinsics(1944, 1200, 1731.2, 1730.4, 975.3, 601.7, 0.3, 2.0)
    frame = _tilted_plane(K)
    for k in (2, 3, 4):
        grid = PixelGrid(k, K.height, K.width)
        sub = grid.of(frame)
        Kg = grid.intrinsics(K)
        assert sub.shape[:2] == grid.shape == (Kg.height, Kg.width)
        assert sub.flags.c_contiguous
        # each kept point lies on the ray of its pixel of the grid: it projects onto it
        u, v, inside = Kg.project(sub.reshape(-1, 3).astype(np.float64))
        rows, cols = np.divmod(np.arange(sub.shape[0] * sub.shape[1]), sub.shape[1])
        assert inside.all()
        np.testing.assert_allclose(u, cols, atol=1e-3)
        np.testing.assert_allclose(v, rows, atol=1e-3)
        # the intrinsics fitted to the grid's points are the scaled ones
        est = fr.estimate_intrinsics(sub)
        np.testing.assert_allclose(est, (Kg.fx, Kg.fy, Kg.cx, Kg.cy), atol=1e-2)
        assert (Kg.min_range_m, Kg.max_range_m) == (K.min_range_m, K.max_range_m)


def test_grid_pixels_map_to_the_image_pixels() -> None:
    rng = np.random.default_rng(0)
    frame = rng.normal(size=(37, 53, 3)).astype(np.float32)
    grid = PixelGrid(4, 37, 53)
    sub = grid.of(frame)
    idx = np.arange(sub.shape[0] * sub.shape[1])
    np.testing.assert_array_equal(frame.reshape(-1, 3)[grid.to_image(idx)],
                                  sub.reshape(-1, 3)[idx])
    assert [f.shape for f in grid.frames([frame, frame])] == [sub.shape, sub.shape]


def test_grid_refuses_bad_steps_and_other_frames() -> None:
    with pytest.raises(ValueError):
        PixelGrid(0, 10, 10)
    with pytest.raises(ValueError, match="grid of a"):
        PixelGrid(2, 10, 10).of(np.zeros((10, 12, 3)))


def test_the_correlation_step_is_one_pixel_per_correlated_patch() -> None:
    # camera-check's correlation lengths on the simulated plates (docs/cameras.md)
    assert correlation_step(3.04, 1.0) == 3  # D415
    assert correlation_step(2.88, 1.0) == 2  # D435
    assert correlation_step(2.88, 1.5) == 4
    assert correlation_step(2.0, 1.5) == 3  # exactly on a step: that step
    assert correlation_step(3.04, 0.0) == 1  # the knob off
    assert correlation_step(0.0, 1.5) == 1  # no prior
    # time of flight: at or below the independent length, the pixels are independent
    assert correlation_step(0.40, 4.0) == 1
    assert correlation_step(1.0, 4.0, independent_px=1.0) == 1
    assert correlation_step(1.2, 4.0, independent_px=1.5) == 1
    assert correlation_step(1.2, 4.0, independent_px=1.0) == 4
    # the default: the D415 every 3rd row and column over camera-check's spread of lengths
    # (plates at 0.5-0.9 m), the D435 every 2nd, structured light (1.36 px on the plate) and
    # time of flight untouched
    factor = BudgetConfig().correlation_factor
    assert [correlation_step(c, factor) for c in (3.08, 3.64, 3.80)] == [3, 3, 3]
    assert [correlation_step(c, factor) for c in (2.88, 1.36, 0.40)] == [2, 1, 1]
    assert correlation_step(float("nan"), 1.0) == 1
    assert correlation_step(float("inf"), 1.0) == 1

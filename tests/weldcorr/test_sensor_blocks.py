"""The inflation of voxel means (``block_inflation``, ``SensorModel.for_voxels``)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from weldcorr.sensor import SensorModel, block_inflation, inflation_factor


def test_one_pixel_blocks_are_the_pixel_rule() -> None:
    for length in (0.5, 1.0, 1.5, 2.0, 3.6):
        assert block_inflation(length, 1.0) == pytest.approx(inflation_factor(length))
    assert block_inflation(0.9, 3.0) == 1.0  # at or below independent_px
    assert block_inflation(float("nan"), 3.0) == 1.0


def test_larger_blocks_share_less_correlation() -> None:
    ks = [block_inflation(3.0, b) for b in (1.0, 2.0, 3.0, 5.0, 8.0)]
    assert all(a > b for a, b in zip(ks, ks[1:], strict=False))
    assert ks[-1] > 1.0
    # voxel means do not count as independent just because they lie a correlation apart
    assert block_inflation(1.5, 2.7) > inflation_factor(1.5 / 2.7) == 1.0


def test_block_inflation_matches_correlated_noise() -> None:
    """Mean of a field's 3 x 3 block means: its spread over many draws against the spread
    of one block mean / blocks x the inflation (Gaussian-correlated noise, 1/e length 2 px)."""
    rng = np.random.default_rng(7)
    side, block, s = 96, 3, 1.0  # Gaussian kernel sigma 1 px: autocorrelation 1/e at 2 px
    means, one = [], []
    for _ in range(300):
        f = ndimage.gaussian_filter(rng.standard_normal((side, side)), s, mode="wrap")
        b = f.reshape(side // block, block, side // block, block).mean(axis=(1, 3))
        means.append(b.mean())
        one.append(b.ravel())
    var_one = float(np.var(np.concatenate(one)))
    n_blocks = (side // block) ** 2
    predicted = var_one / n_blocks * block_inflation(2.0 * s, block, independent_px=0.0)
    independent = var_one / n_blocks
    measured = float(np.var(means))
    assert measured > 2 * independent  # the blocks are not independent
    assert measured == pytest.approx(predicted, rel=0.25)


def test_for_voxels_keeps_the_measured_figures() -> None:
    m = SensorModel(1e-4, 1.4, inflation_factor(1.4), 5000, 1)
    v = m.for_voxels(2.7)
    assert v.spacing_px == 2.7 and v.correlation_px == 1.4 and v.noise_m == 1e-4
    assert 1.0 < v.inflation < m.inflation
    assert m.for_voxels(0.5).inflation == pytest.approx(m.inflation)  # below one pixel: 1

"""The per-pixel median's fast path gives the same bits as the plain formula it replaces.

``frames._median_flat`` finds the frame that holds each pixel's median depth with one bit per
frame and a table of lowest set bits; the reference below is the median as first written
(a masked assignment per frame). Results were measured on these values, so every comparison
is exact, NaN patterns included.
"""

from __future__ import annotations

import numpy as np
import pytest

from weldcorr import frames as fr


def _median_flat_reference(flat, min_valid):
    """``frames._median_flat`` as first written."""
    F, N = len(flat), flat[0].shape[0]
    valid = np.stack([fr.return_mask(p) for p in flat])
    if F == 1:
        out = flat[0].copy()
        out[~valid[0]] = np.nan
        return out
    zk = np.stack([p[:, 2] for p in flat])
    zk[~valid] = np.inf
    s = np.sort(zk, axis=0)
    n = valid.sum(axis=0)
    cols = np.arange(N)
    z_lo = s[np.clip((n - 1) // 2, 0, F - 1), cols]
    z_hi = s[np.clip(n // 2, 0, F - 1), cols]
    i_lo = np.zeros(N, dtype=np.intp)
    i_hi = np.zeros(N, dtype=np.intp)
    for i in reversed(range(1, F)):
        i_lo[zk[i] == z_lo] = i
        i_hi[zk[i] == z_hi] = i
    every = np.concatenate(flat)
    out = np.take(every, i_lo * N + cols, axis=0)
    even = np.flatnonzero(i_hi != i_lo)
    out[even] = 0.5 * (out[even] + np.take(every, i_hi[even] * N + even, axis=0))
    out[n < max(1, min_valid)] = np.nan
    return out


def _frames(n_frames: int, n: int, seed: int) -> list[np.ndarray]:
    """Noisy frames with the cases the median must get right: no returns (NaN, inf, the
    all-zero point), equal depths in several frames (ties, from rounding to a coarse grid)
    and pixels without any return."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(-0.3, 0.3, (n, 3)).astype(np.float32)
    base[:, 2] += 1.0
    out = []
    for _ in range(n_frames):
        f = base + rng.normal(0.0, 0.002, (n, 3)).astype(np.float32)
        tie = rng.random(n) < 0.3  # depths on a 1 mm grid: many equal across frames
        f[tie, 2] = np.round(f[tie, 2], 3)
        f[rng.random(n) < 0.05] = np.nan
        f[rng.random(n) < 0.03] = 0.0
        f[rng.random(n) < 0.02, 0] = np.inf
        out.append(f)
    out[0][:20] = np.nan  # no frame has a return on these pixels
    for f in out:
        f[:10] = np.nan
    return out


def _same(a, b) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("n_frames", [1, 2, 3, 5, 9, 15, 17, 20])
@pytest.mark.parametrize("min_valid", [1, 3])
def test_median_flat_is_the_reference_bit_for_bit(n_frames, min_valid) -> None:
    flat = _frames(n_frames, 4000, seed=n_frames)
    got = fr._median_flat(flat, min_valid)
    assert _same(got, _median_flat_reference(flat, min_valid))
    assert np.isnan(got[:10]).all()
    if min_valid <= n_frames:  # else every pixel has too few returns (one frame: none asked)
        assert np.isfinite(got[20:]).any()


def test_first_equal_is_the_first_row_after_the_first() -> None:
    rng = np.random.default_rng(7)
    for F in (2, 5, 9, 10, 17, 18):
        zk = rng.integers(0, 3, (F, 500)).astype(np.float32)
        z = rng.integers(0, 3, 500).astype(np.float32)
        expected = np.zeros(500, dtype=np.intp)
        for col in range(500):
            rows = [i for i in range(1, F) if zk[i, col] == z[col]]
            expected[col] = rows[0] if rows else 0
        assert _same(fr._first_equal(zk, z), expected)


def test_median_organized_of_real_sized_frames_is_the_reference() -> None:
    frames = [f.reshape(60, 80, 3) for f in _frames(5, 4800, seed=3)]
    flat = [np.asarray(f, dtype=np.float32).reshape(-1, 3) for f in frames]
    got = fr.median_organized(frames, 3)
    assert _same(got.reshape(-1, 3), _median_flat_reference(flat, 3))
    pixels = np.arange(0, 4800, 7)
    assert _same(fr.median_at(frames, pixels, 3),
                 _median_flat_reference([p[pixels] for p in flat], 3))


def test_medians_at_are_median_at_of_each_min_valid() -> None:
    frames = [f.reshape(60, 80, 3) for f in _frames(5, 4800, seed=4)]
    pixels = np.arange(3, 4800, 5)
    both = fr.medians_at(frames, pixels, (3, 1))
    assert len(both) == 2
    for got, min_valid in zip(both, (3, 1), strict=True):
        assert _same(got, fr.median_at(frames, pixels, min_valid))
    assert np.isnan(both[0]).sum() > np.isnan(both[1]).sum()  # the two differ


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n_frames", [1, 2, 5])
def test_combined_with_its_returns_is_combine_frames_and_returns_per_pixel(dtype, n_frames):
    frames = [f.reshape(60, 80, 3).astype(dtype) for f in _frames(n_frames, 4800, seed=6)]
    if dtype == np.float64:
        frames[0][0, 30] = (1e-50, 0.0, 0.0)  # a return in float64, the all-zero point in float32
    combined, returns = fr.combine_frames_counted(frames, 3)
    assert _same(combined, fr.combine_frames(frames, 3))
    assert np.array_equal(returns, fr.returns_per_pixel(frames))
    unorganized = [f.reshape(-1, 3) for f in frames]
    combined, returns = fr.combine_frames_counted(unorganized, 2, 0.01)
    assert returns is None and _same(combined, fr.combine_frames(unorganized, 2, 0.01))

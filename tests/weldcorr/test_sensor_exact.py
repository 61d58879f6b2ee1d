"""The sensor model's local plane fit gives the same bits as the plain formula it replaces
(the window sums stacked over the whole image, then masked)."""

from __future__ import annotations

import numpy as np

from weldcorr import sensor


def _local_plane_reference(z, valid, w, min_share=0.8):
    h, wd = z.shape
    v, u = np.mgrid[0:h, 0:wd].astype(float)
    u -= wd / 2
    v -= h / 2
    m = valid.astype(float)
    zz = np.where(valid, z, 0.0)
    zc = zz - (zz.sum() / max(m.sum(), 1.0))
    zc *= m
    S = {k: sensor._box(x, w) for k, x in (
        ("1", m), ("u", u * m), ("v", v * m), ("uu", u * u * m), ("uv", u * v * m),
        ("vv", v * v * m), ("z", zc), ("uz", u * zc), ("vz", v * zc), ("zz", zc * zc))}
    enough = valid & (S["1"] >= min_share)
    A = np.stack([np.stack([S["1"], S["u"], S["v"]], -1), np.stack([S["u"], S["uu"], S["uv"]], -1),
                  np.stack([S["v"], S["uv"], S["vv"]], -1)], -2)[enough]
    b = np.stack([S["z"], S["uz"], S["vz"]], -1)[enough]
    beta = np.linalg.solve(A, b[..., None])[..., 0]
    n = S["1"][enough] * w * w
    rss = (S["zz"][enough] - np.einsum("ij,ij->i", beta, b)) * w * w
    res = np.full(z.shape, np.nan)
    rms = np.full(z.shape, np.nan)
    fit = beta[:, 0] + beta[:, 1] * u[enough] + beta[:, 2] * v[enough]
    res[enough] = zc[enough] - fit
    rms[enough] = np.sqrt(np.maximum(rss, 0.0) / np.maximum(n - 3, 1.0))
    return res, rms


def test_local_plane_matches_the_reference():
    rng = np.random.default_rng(8)
    h, w = 90, 120
    v, u = np.mgrid[0:h, 0:w]
    z = 0.8 + 1e-4 * u - 2e-4 * v + 0.01 * np.sin(u / 9.0) + rng.normal(0.0, 5e-4, (h, w))
    valid = rng.random((h, w)) > 0.1
    valid[30:45, 50:80] = False  # a hole: windows with too few returns are not fitted
    res, rms = sensor._local_plane(z, valid, 7)
    ref_res, ref_rms = _local_plane_reference(z, valid, 7)
    assert np.isfinite(res).sum() > 0.5 * h * w and np.isnan(res).any()
    assert res.tobytes() == ref_res.tobytes() and rms.tobytes() == ref_rms.tobytes()

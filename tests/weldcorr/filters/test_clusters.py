"""Euclidean clustering keeps what touches the nominal part, drops separate clutter."""

from __future__ import annotations

import numpy as np

from weldcorr.filters.clusters import keep_touching_clusters


def _blob(rng, centre, n=2000, size=0.02):
    return np.asarray(centre) + rng.uniform(-size, size, (n, 3))


def test_clutter_clusters_are_dropped():
    rng = np.random.default_rng(0)
    part = _blob(rng, [0, 0, 0.02])
    clutter = _blob(rng, [0.15, 0, 0.02])
    speck = _blob(rng, [0, 0.1, 0.02], n=5, size=0.001)
    pts = np.vstack([part, clutter, speck])
    out = keep_touching_clusters(pts, np.array([-0.03, -0.03, 0]), np.array([0.03, 0.03, 0.05]),
                                 eps_m=0.008, min_points=4, min_cluster_points=30)
    assert len(out) == len(part)
    assert np.all(np.abs(out[:, 0]) < 0.03)


def test_cluster_reaching_out_of_the_box_is_kept_whole():
    rng = np.random.default_rng(1)
    bar = np.column_stack([np.linspace(0, 0.2, 400), rng.normal(scale=1e-3, size=(400, 2))])
    out = keep_touching_clusters(bar, np.array([-0.01, -0.01, -0.01]),
                                 np.array([0.01, 0.01, 0.01]), eps_m=0.005, min_points=3)
    assert len(out) == len(bar)

"""Which directions the ray step moves: weak per unit weight and per pair, not either alone."""

from __future__ import annotations

import numpy as np
import trimesh

from weldcorr.config.registration import RaysConfig
from weldcorr.registration.rays import information_along_rays, refine_along_rays
from weldcorr.registration.surface import MeshSurface
from weldcorr.registration.uncertainty import from_information

VIEW = np.array([0.31, 0.6, 0.6])  # the slab's top and +y side at 45-60 deg, its +x end at 76


def _slab_scene(n_end: int, end_sigma_m: float, seed: int = 4):
    """A 200 x 200 x 30 mm slab: 20000 points on its top, 4000 on its +y side (0.1 mm noise
    along their normals) and ``n_end`` on its +x end with ``end_sigma_m``: only the end holds
    x."""
    slab = trimesh.creation.box(extents=(0.2, 0.2, 0.03))
    slab.apply_translation((0.0, 0.0, -0.015))
    rng = np.random.default_rng(seed)
    top = np.column_stack([rng.uniform(-0.09, 0.09, (20000, 2)),
                           rng.normal(0.0, 0.0001, 20000)])
    y_side = np.column_stack([rng.uniform(-0.09, 0.09, 4000), rng.normal(0.1, 0.0001, 4000),
                              rng.uniform(-0.028, -0.002, 4000)])
    x_end = np.column_stack([rng.normal(0.1, end_sigma_m, n_end),
                             rng.uniform(-0.09, 0.09, n_end),
                             rng.uniform(-0.028, -0.002, n_end)])
    return slab, np.vstack([top, y_side, x_end])


def _start(shift_x_m: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = shift_x_m
    return T


def test_many_noisy_pairs_hold_a_direction_the_step_then_fits():
    """300 points on the end with 1 mm noise (ten times the rest's): per unit weight x holds
    about 1.2e-4 of the information (below ``min_information``, 3e-4), per pair 1.2e-2.
    Started 2 mm off along x, the step fits x (its standard error is about 0.06 mm); the
    uncertainty it reports still leaves x unheld (judged per unit weight)."""
    slab, pts = _slab_scene(300, 0.001)
    surface, cfg = MeshSurface.of(slab), RaysConfig()
    T, _, _ = refine_along_rays(surface, pts, VIEW, _start(0.002), cfg)
    assert abs(T[0, 3]) < 0.3e-3, T[0, 3]
    H = information_along_rays(surface, pts, VIEW, T, cfg)
    assert from_information(H, surface.centre, slab.vertices).vertex_rms_mm == np.inf


def test_a_handful_of_precise_points_still_do_not_move_the_step():
    """3 points on the end (1.2e-4 of the pairs and of the weight): x keeps the start's
    value, as it did when only the weight was counted."""
    slab, pts = _slab_scene(3, 0.0001)
    T, _, _ = refine_along_rays(MeshSurface.of(slab), pts, VIEW, _start(0.002), RaysConfig())
    assert abs(T[0, 3] - 0.002) < 2e-5, T[0, 3]

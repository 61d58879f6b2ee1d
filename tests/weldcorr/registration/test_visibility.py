"""Point z-buffer: samples hidden behind nearer surfaces (the part's own, or a clamp in front of
the fitted part), or facing away, are dropped."""

from __future__ import annotations

import numpy as np

from weldcorr.registration.visibility import facing_mask, hidden_mask, visible_mask


def _plate(z: float, half: float, n: int, rng) -> np.ndarray:
    return np.column_stack([rng.uniform(-half, half, (n, 2)), np.full(n, z)])


def test_lower_plate_under_upper_plate_is_hidden():
    rng = np.random.default_rng(0)
    upper = _plate(0.10, 0.05, 3000, rng)
    lower = _plate(0.0, 0.15, 6000, rng)
    pts = np.vstack([upper, lower])
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    mask = visible_mask(pts, normals, np.array([0.0, 0.0, 1.0]))
    assert mask[: len(upper)].all()
    low = mask[len(upper):]
    under = np.all(np.abs(lower[:, :2]) < 0.04, axis=1)  # well inside the upper plate's shadow
    outside = np.any(np.abs(lower[:, :2]) > 0.07, axis=1)
    assert not low[under].any()
    assert low[outside].mean() > 0.99


def test_points_facing_away_are_not_visible():
    pts = np.zeros((4, 3))
    normals = np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0.0, 0.6, 0.8]])
    mask = facing_mask(pts, normals, np.array([0.0, 0.0, 1.0]), max_incidence_deg=75.0)
    assert mask.tolist() == [True, False, False, True]


def test_points_behind_an_occluder_are_hidden_and_the_rest_are_not():
    rng = np.random.default_rng(1)
    face = _plate(0.0, 0.10, 4000, rng)  # a part's face, 1 m below the camera
    g = np.linspace(-0.03, 0.03, 41)  # a clamp's top, 1.5 mm pitch, 5 cm in front of one patch
    clamp = np.column_stack([np.repeat(g, len(g)) + 0.05, np.tile(g, len(g)),
                             np.full(len(g) ** 2, 0.05)])
    viewpoint = np.array([0.0, 0.0, 1.0])
    hidden = hidden_mask(face, clamp, viewpoint, 0.004, 0.01)
    # the clamp's shadow on the face (seen from the camera: its footprint scaled by 1/0.95)
    shadow = np.all(np.abs(face[:, :2] - [0.05 / 0.95, 0.0]) < 0.03 / 0.95 - 0.004, axis=1)
    clear = np.any(np.abs(face[:, :2] - [0.05 / 0.95, 0.0]) > 0.03 / 0.95 + 0.004, axis=1)
    assert hidden[shadow].all()
    assert not hidden[clear].any()
    # a surface does not hide itself, nor does an occluder less than the margin in front
    assert not hidden_mask(face, face, viewpoint, 0.004, 0.01).any()
    assert not hidden_mask(face, clamp - [0.0, 0.0, 0.045], viewpoint, 0.004, 0.01).any()
    assert not hidden_mask(face, np.empty((0, 3)), viewpoint, 0.004, 0.01).any()

"""ROI crop around the model's nominal box."""

from __future__ import annotations

import numpy as np

from weldcorr.filters.roi import crop_box, roi_bounds


def test_roi_bounds_grow_by_margin():
    lo, hi = roi_bounds(np.array([[0.0, 0.0, 0.0], [0.1, 0.2, 0.05]]), 0.01)
    np.testing.assert_allclose(lo, [-0.01, -0.01, -0.01])
    np.testing.assert_allclose(hi, [0.11, 0.21, 0.06])


def test_crop_keeps_inside_and_boundary_drops_outside_and_nan():
    pts = np.array([
        [0.0, 0.0, 0.0], [0.1, 0.1, 0.1], [0.05, 0.05, 0.05],
        [0.11, 0.0, 0.0], [0.0, -0.01, 0.0], [np.nan, 0.0, 0.0],
    ])
    out = crop_box(pts, np.zeros(3), np.full(3, 0.1))
    np.testing.assert_array_equal(out, pts[:3])


def test_camera_box_precrop_keeps_every_point_of_the_base_crop():
    from weldcorr.filters.roi import camera_box
    from weldcorr.kuka import matrix_from_kuka

    T_base_camera = matrix_from_kuka(800, 100, 1200, 30, 160, 10)
    rng = np.random.default_rng(0)
    cam = rng.uniform([-0.6, -0.6, 0.5], [0.6, 0.6, 2.0], (20000, 3))
    base = cam @ T_base_camera[:3, :3].T + T_base_camera[:3, 3]
    lo, hi = np.array([0.7, 0.0, -0.05]), np.array([0.95, 0.2, 0.15])
    exact = crop_box(base, lo, hi)
    assert len(exact) > 50
    pre = crop_box(cam, *camera_box(lo, hi, T_base_camera))
    pre_base = pre @ T_base_camera[:3, :3].T + T_base_camera[:3, 3]
    assert len(pre) < len(cam) / 4
    np.testing.assert_allclose(np.sort(crop_box(pre_base, lo, hi), axis=0), np.sort(exact, axis=0))

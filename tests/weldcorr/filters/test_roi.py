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

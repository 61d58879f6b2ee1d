"""The per-pixel stages' fast paths give the same bits as the plain formulas they replace:
the transform into the base frame, the jump-edge rule, the support plane's inlier test and the
sensor model's central window. Results were measured on these values, so "close" is not
enough: every comparison is exact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cad.camera import default_camera_pose
from cad.scene import load_scene, write_scene
from weldcorr import frames as fr
from weldcorr.config.sensor import SensorConfig
from weldcorr.filters.edges import jump_edge_mask
from weldcorr.filters.plane import _near, _settle
from weldcorr.filters.roi import box_mask, camera_box, roi_bounds
from weldcorr.observe_crop import in_base
from weldcorr.part_model import PartModel
from weldcorr.rigid import transform_points
from weldcorr.sensor import measure


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    T = default_camera_pose((0.8, 0.0, 0.05), 0.7, 40.0, 130.0)
    C = np.eye(4)
    C[:3, 3] = (0.01, 0.02, 0.0)
    folder = tmp_path_factory.mktemp("exact") / "d435"
    return load_scene(write_scene(folder, part="flange", C=C, n_frames=2, seed=5,
                                  camera="d435", T_base_camera=T))


def _box(scene):
    lo, hi = PartModel.load(scene.model_path, units="mm").bounds()
    return roi_bounds(np.stack([lo, hi]), 0.05)


def _in_base_reference(frame, box, T, candidates=None):
    """The region's points the plain way: camera box, returns, transform, base box."""
    pts = np.asarray(frame).reshape(-1, 3)
    idx = np.arange(len(pts)) if candidates is None else np.asarray(candidates, dtype=np.intp)
    if box is not None and T is not None:
        idx = idx[box_mask(pts[idx], *camera_box(*box, T))]
    idx = idx[fr.return_mask(pts[idx])]
    out = pts[idx].astype(np.float64)
    if T is not None:
        out = transform_points(T, out)
    if box is not None:
        inside = box_mask(out, *box)
        out, idx = out[inside], idx[inside]
    return out, idx


def test_in_base_is_the_plain_transform_bit_for_bit(scene) -> None:
    frame = np.array(scene.frames[0], dtype=np.float32)
    frame[5, 5] = 0.0  # the all-zero point and an infinite one: no return
    frame[6, 6, 0] = np.inf
    T = np.asarray(scene.T_base_camera, dtype=np.float64)
    box = _box(scene)
    candidates = np.arange(0, frame.shape[0] * frame.shape[1], 3)
    for args in ((frame, box, T), (frame, box, T, candidates), (frame, None, T),
                 (frame, box, None), (frame.reshape(-1, 3), box, T)):
        got, want = in_base(*args), _in_base_reference(*args)
        assert got[0].dtype == want[0].dtype == np.float64
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    assert len(in_base(frame, box, T)[1]) > 1000  # the part's region is in view


def _jump_edges_reference(frame, abs_m, rel, veil_angle_deg, min_support):
    """The module docstring's rule, pair by pair direction, with plain expressions."""
    P = np.asarray(frame, dtype=np.float32)
    H, W = P.shape[:2]
    r2 = (P * P).sum(axis=2, dtype=np.float32)
    r = np.sqrt(r2)
    ok = np.isfinite(r) & (r2 > 0)
    edge = np.zeros((H, W), bool)
    support = np.zeros((H, W), np.int8)
    cot = np.float32(1.0 / math.tan(math.radians(veil_angle_deg)))
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ra, rb = slice(0, H - dy), slice(dy, H)
        ca, cb = (slice(0, W - dx), slice(dx, W)) if dx >= 0 else (slice(-dx, W), slice(0, W + dx))
        a, b = P[ra, ca], P[rb, cb]
        both = ok[ra, ca] & ok[rb, cb]
        sub = both[::8, ::8]
        pa, pb = a[::8, ::8][sub].astype(np.float64), b[::8, ::8][sub].astype(np.float64)
        cross = np.cross(pa, pb)
        alpha = float(np.median(np.sqrt((cross**2).sum(1) / ((pa**2).sum(1) * (pb**2).sum(1)))))
        with np.errstate(invalid="ignore"):
            dr = np.abs(r[rb, cb] - r[ra, ca])
            near = np.minimum(r[ra, ca], r[rb, cb])
            lim = np.maximum(near * np.float32(rel), np.float32(abs_m))
            lim = np.minimum(lim, near * np.float32(alpha * cot))
            bad = (dr > lim) & both
        edge[ra, ca] |= bad
        edge[rb, cb] |= bad
        support[ra, ca] += both & ~bad
        support[rb, cb] += both & ~bad
    return edge & (support < min_support) & ok


@pytest.mark.parametrize(("abs_m", "rel", "veil_deg", "min_support"),
                         [(0.01, 0.02, 10.0, 4), (0.002, 0.01, 8.0, 3)])
def test_jump_edges_follow_the_rule_bit_for_bit(scene, abs_m, rel, veil_deg,
                                                min_support) -> None:
    frame = scene.frames[0]
    got = jump_edge_mask(frame, abs_m, rel, veil_deg, 8, 0, min_support)
    want = _jump_edges_reference(frame, abs_m, rel, veil_deg, min_support)
    assert want.any()  # the part's silhouette has edges
    np.testing.assert_array_equal(got, want)


def test_plane_inlier_test_is_the_plain_formula(scene) -> None:
    pts, _ = in_base(scene.frames[0], _box(scene), np.asarray(scene.T_base_camera, float))
    n = np.array([0.01, -0.02, 1.0])
    n /= np.linalg.norm(n)
    d = -float(np.median(pts @ n))
    np.testing.assert_array_equal(_near(pts, n, d, 0.002), np.abs(pts @ n + d) <= 0.002)
    n2, d2, count = _settle(pts, n, d, 0.002)
    assert count == int(np.count_nonzero(np.abs(pts @ n2 + d2) <= 0.002)) > 100


def test_sensor_model_on_the_window_cut_first_is_the_same(scene) -> None:
    from weldcorr.sensor import central_window

    Z = np.stack([np.asarray(f)[..., 2] for f in scene.frames]).astype(np.float64)
    usable = np.isfinite(Z).all(axis=0)
    cfg = SensorConfig(max_pixels=20_000)
    assert np.count_nonzero(usable) > cfg.max_pixels  # the window cuts
    rows, cols = central_window(usable, cfg.max_pixels)
    whole = measure(Z, usable, cfg)
    cut = measure(Z[:, rows, cols], usable[rows, cols], cfg, windowed=True)
    assert whole is not None
    assert whole == cut

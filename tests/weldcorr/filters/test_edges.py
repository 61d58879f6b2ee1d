"""Jump-edge filter: flying pixels between a box and a plane go, both surfaces stay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from weldcorr.config.pipeline import PipelineConfig
from weldcorr.filters.edges import jump_edge_mask, remove_jump_edges

F, H, W = 365.5, 120, 160  # Kinect-like focal length, a small image


def _rays() -> np.ndarray:
    """Unit viewing rays (H, W, 3) of a centred pinhole camera."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    d = np.stack([(u - (W - 1) / 2) / F, (v - (H - 1) / 2) / F, np.ones((H, W))], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _plane_frame(n: np.ndarray, dist_m: float) -> np.ndarray:
    """Points of the plane n·p = dist_m seen along each pixel's ray (camera coordinates)."""
    rays = _rays()
    t = dist_m / (rays @ n)
    return rays * t[..., None]


def box_scene(seed: int = 0, veil: str = "random"):
    """A box front face at z = 1.0 m before a plane at z = 1.2 m, mixed pixels on its border.

    Returns the frame and masks of the mixed pixels, the box interior and the plane interior
    (interiors: at least 2 pixels from the border ring).
    """
    rng = np.random.default_rng(seed)
    rays = _rays()
    z_face = np.full((H, W), 1.2)
    box = np.zeros((H, W), dtype=bool)
    box[30:90, 40:120] = True
    z_face[box] = 1.0
    ring = np.zeros((H, W), dtype=bool)  # the one-pixel border just outside the box
    ring[29:91, 39:121] = True
    ring &= ~box
    # random: every mixed pixel its own share of near and far; smooth: one share all along
    mix = rng.uniform(0.15, 0.85, (H, W)) if veil == "random" else np.full((H, W), 0.5)
    z_face[ring] = 1.0 + mix[ring] * 0.2
    r = z_face / rays[..., 2] + rng.normal(0.0, 0.0005, (H, W))  # 0.5 mm range noise
    frame = (rays * r[..., None]).astype(np.float32)
    inner = np.zeros((H, W), dtype=bool)
    inner[32:88, 42:118] = True
    far = ~np.zeros((H, W), dtype=bool)
    far[27:93, 37:123] = False
    far[:2], far[-2:], far[:, :2], far[:, -2:] = False, False, False, False
    return frame, ring, inner, far


@pytest.mark.parametrize("min_support", [0, 4])
@pytest.mark.parametrize("veil", ["random", "smooth"])
def test_mixed_pixels_go_and_both_surfaces_stay(min_support, veil):
    frame, ring, inner, far = box_scene(veil=veil)
    mask = jump_edge_mask(frame, min_support=min_support)
    assert mask[ring].all()  # every mixed pixel found
    assert not mask[inner].any()  # the box face keeps its interior ...
    assert not mask[far].any()  # ... and so does the plane behind it
    out, n = remove_jump_edges(frame, min_support=min_support)
    assert n == int(mask.sum()) and np.isnan(out[mask]).all()
    np.testing.assert_array_equal(out[~mask], frame[~mask])
    if min_support:  # the true edge pixels of both surfaces are kept too, but for the
        # box's 4 convex corners (3 smooth neighbours, like a veil pixel next to a veil corner)
        assert n == int(ring.sum()) + 4
    else:  # the classic rule also takes the box's and the plane's edge pixels
        assert n > 2 * int(ring.sum())


def test_support_three_keeps_a_smooth_veil_next_to_its_corners():
    frame, ring, _, _ = box_scene(veil="smooth")
    kept = ring & ~jump_edge_mask(frame, min_support=3)
    assert kept.sum() == 8  # two per corner: why the default is 4


def test_each_test_alone_finds_the_veil_and_dilation_grows_it():
    frame, ring, inner, _ = box_scene(1)
    jump = jump_edge_mask(frame, abs_m=0.02, rel=0.0, veil_angle_deg=0.0)
    veil = jump_edge_mask(frame, abs_m=0.0, veil_angle_deg=10.0)
    assert jump[ring].all() and veil[ring].all()
    assert not jump_edge_mask(frame, abs_m=0.0, rel=0.0, veil_angle_deg=0.0).any()  # both off
    grown = jump_edge_mask(frame, dilation=1)
    assert grown.sum() > jump_edge_mask(frame).sum() and grown[ring].all()
    assert not grown[inner].any()  # inner starts 2 pixels inside the border


@pytest.mark.parametrize("incidence_deg", [0.0, 40.0, 60.0, 65.0])
def test_tilted_plane_keeps_its_points(incidence_deg):
    a = math.radians(incidence_deg)  # at the image centre; 1.1 m away there
    frame = _plane_frame(np.array([0.0, math.sin(a), math.cos(a)]), 1.1 * math.cos(a))
    frame += np.random.default_rng(2).normal(0.0, 0.0007, frame.shape)  # ~ a 5-frame median
    for min_support in (0, 4):
        removed = jump_edge_mask(frame, min_support=min_support).mean()
        assert removed < 0.01, (incidence_deg, min_support, removed)


def test_plane_seen_at_a_grazing_angle_is_a_veil():
    a = math.radians(80.0)  # at the image centre; the image spans about +-9 deg around it
    n = np.array([0.0, math.sin(a), math.cos(a)])
    frame = _plane_frame(n, 1.1 * math.cos(a))
    frame[(frame[..., 2] <= 0) | (np.linalg.norm(frame, axis=-1) > 5.0)] = np.nan
    incidence = np.degrees(np.arccos(np.abs(_rays() @ n)))
    steep, moderate = incidence > 84.0, incidence < 76.0
    assert steep.sum() > 1000 and moderate.sum() > 1000
    veil = jump_edge_mask(frame, abs_m=0.0, rel=0.0, veil_angle_deg=10.0)
    assert veil[steep & np.isfinite(frame[..., 2])].all() and not veil[moderate].any()
    jump = jump_edge_mask(frame, abs_m=0.01, rel=0.02, veil_angle_deg=0.0)  # 2 % ~ 8 deg here
    assert jump[steep & np.isfinite(frame[..., 2])].mean() > 0.9 and not jump[moderate].any()


def test_nan_holes_are_not_edges():
    frame = _plane_frame(np.array([0.0, 0.0, 1.0]), 1.0).astype(np.float32)
    holes = np.random.default_rng(3).random((H, W)) < 0.2
    frame[holes] = np.nan
    frame[:10] = np.nan  # a band without returns
    mask = jump_edge_mask(frame)
    assert not mask.any()
    out, n = remove_jump_edges(frame)
    assert n == 0 and np.array_equal(np.isnan(out), np.isnan(frame))
    assert not jump_edge_mask(np.full((H, W, 3), np.nan, np.float32)).any()


def test_unorganized_input_passes_through():
    pts = np.random.default_rng(4).normal(size=(500, 3))
    out, n = remove_jump_edges(pts)
    assert out is pts and n == 0
    with pytest.raises(ValueError):
        jump_edge_mask(pts)
    with pytest.raises(ValueError):
        jump_edge_mask(np.zeros((4, 4, 3)), connectivity=6)


def test_four_connectivity():
    frame, ring, inner, far = box_scene(5)
    mask = jump_edge_mask(frame, connectivity=4, min_support=3)  # a straight edge's pixel: 3
    assert mask[ring].all() and not mask[inner].any() and not mask[far].any()
    assert mask.sum() < jump_edge_mask(frame, connectivity=4).sum()


def test_config_defaults_and_validation():
    e = PipelineConfig().filters.edges
    assert e.enabled is True and e.min_support == 4 and e.connectivity == 8
    cfg = PipelineConfig.model_validate({"filters": {"edges": {"enabled": False, "dilation": 1}}})
    assert not cfg.filters.edges.enabled and cfg.filters.edges.dilation == 1
    for bad in ({"connectivity": 6}, {"veil_angle_deg": 90.0}, {"abs_m": -0.01}, {"typo": 1}):
        with pytest.raises(ValueError):
            PipelineConfig.model_validate({"filters": {"edges": bad}})

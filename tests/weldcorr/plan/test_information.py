"""weldcorr.plan.information on meshes whose information can be counted by hand."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import trimesh

from cad.camera import look_at
from cad.camera_presets import camera_preset
from weldcorr.config.pipeline import BudgetConfig, FiltersConfig
from weldcorr.plan.information import (
    covariance_of,
    part_in_view,
    pixel_information,
    ray_stride,
)
from weldcorr.plan.inputs import Limits, SensorSpec, preset_sensor
from weldcorr.sensor import inflation_factor

INDEPENDENT = SensorSpec(1.0, 0.0, 0.0, "preset")
#: every pixel of the image, whatever its count (``[filters.budget] pixels = 0``)
ALL_PIXELS = Limits(filters=FiltersConfig(budget=BudgetConfig(pixels=0)))


def _slab(size=0.2, thick=0.01) -> trimesh.Trimesh:
    m = trimesh.creation.box((size, size, thick))
    m.apply_translation((0.8, 0.0, thick / 2))
    return m


def _above(height=0.7) -> np.ndarray:
    """A camera straight above the slab (looking down, a small tilt to keep look_at defined)."""
    return look_at(np.array([0.8, 0.0, 0.01 + height]), np.array([0.8, 1e-4, 0.01]))


def test_square_plate_counts_each_pixel_once_with_its_noise():
    preset = camera_preset("kinect_v2")
    mesh = _slab()
    info = pixel_information(mesh, np.eye(4), _above(), preset, INDEPENDENT, 5, Limits())
    assert info.stride == 1 and info.in_view
    # the top face: every pixel measures z with sigma(0.7 m) / sqrt(5 returns), all on axis
    sigma = float(preset.noise.sigma_m(np.array(0.7), np.array(0.0)))
    p = 1.0 - preset.noise.dropout_rate
    seen = 1 - (1 - p) ** 5
    expected_each = seen / (sigma**2 / (5 * p / seen))
    top = info.J[:, 5] > 0.99  # normal along base z
    assert top.sum() > 3000
    # the top face's information about a translation along z: the pixels times their weight
    Hzz_top = float(np.sum(info.weight[top]))
    assert math.isclose(Hzz_top / top.sum(), expected_each, rel_tol=0.05)
    # the slab's pixels see nothing of a sideways shift but through its thin sides
    cov = info.covariance()
    assert np.sqrt(cov[5, 5]) < np.sqrt(cov[3, 3])


def test_stride_over_a_large_image_keeps_the_information():
    preset = camera_preset("zivid2plus_m60")
    mesh = _slab()
    T = _above(0.6)
    full = pixel_information(mesh, np.eye(4), T, preset, INDEPENDENT, 1, ALL_PIXELS,
                             max_rays=10**7)
    coarse = pixel_information(mesh, np.eye(4), T, preset, INDEPENDENT, 1, ALL_PIXELS,
                               max_rays=20_000)
    assert full.stride == 1 and coarse.stride >= 3
    assert math.isclose(coarse.H[5, 5], full.H[5, 5], rel_tol=0.05)
    assert math.isclose(coarse.pixels, full.pixels, rel_tol=0.05)


def test_correlation_and_static_share_count_as_the_pipeline_counts_them():
    preset = camera_preset("d415")
    mesh = _slab()
    T = _above(0.7)
    spec = preset_sensor(preset)
    assert spec.correlation_px == 4.0 and spec.static_share == 0.5  # 1/e of a 2 px kernel
    every = replace(ALL_PIXELS, ray_budget=0)  # the fit keeps every pixel
    corr = pixel_information(mesh, np.eye(4), T, preset, spec, 5, every)
    assert math.isclose(corr.inflation, inflation_factor(4.0)) and corr.ray_keep == 1.0
    white = pixel_information(mesh, np.eye(4), T, preset, replace(spec, correlation_px=0.0),
                              5, every)
    assert white.inflation == 1.0
    assert np.allclose(corr.covariance()[5, 5], white.covariance()[5, 5] * corr.inflation)
    # over the point budget the fit keeps every 2nd pixel of every 2nd row (80,000 pixels
    # here): a quarter of the information, the correlation counted in 2-pixel spacings
    budget = pixel_information(mesh, np.eye(4), T, preset, spec, 5,
                               replace(ALL_PIXELS, ray_budget=32000))
    assert corr.pixels > 4 * 20_000 and budget.ray_keep == 4.0
    assert np.allclose(budget.H, corr.H / 4)
    assert math.isclose(budget.inflation, inflation_factor(2.0, 0.5))
    # the static half of the variance does not average: 50 frames give little over 5
    no_floor = replace(ALL_PIXELS, frame_floor=0.0, ray_budget=0)
    five = pixel_information(mesh, np.eye(4), T, preset, spec, 5, no_floor).H[5, 5]
    fifty = pixel_information(mesh, np.eye(4), T, preset, spec, 50, no_floor).H[5, 5]
    assert math.isclose(fifty / five, (0.5 + 0.5 / 5) / (0.5 + 0.5 / 50), rel_tol=0.05)


def test_second_view_shadows_cost_pixels_behind_a_step():
    preset = camera_preset("d435")
    block = trimesh.creation.box((0.06, 0.06, 0.15))
    block.apply_translation((0.8, 0.0, 0.085))
    mesh = trimesh.util.concatenate([_slab(0.3), block])
    T = look_at(np.array([0.8, 0.0, 0.75]), np.array([0.8, 1e-4, 0.0]))
    stereo = pixel_information(mesh, np.eye(4), T, preset, INDEPENDENT, 5, Limits())
    no_second = replace(preset, noise=replace(preset.noise, second_view_m=None, projector_m=None))
    mono = pixel_information(mesh, np.eye(4), T, no_second, INDEPENDENT, 5, Limits())
    # the second imager 50 mm aside: a shadow about 0.05 * 0.15 / 0.6 m = 12 mm wide along
    # the block's 60 mm side, 1.7 mm pixels there: about 250 pixels lost, and the projector's
    assert 150 < mono.pixels - stereo.pixels < 1500


def test_pixels_beside_a_depth_step_are_left_out_as_the_ray_fit_leaves_them():
    preset = camera_preset("kinect_v2")
    block = trimesh.creation.box((0.06, 0.06, 0.10))  # 10 cm above the plane it rests on
    block.apply_translation((0.8, 0.0, 0.05))
    T = _above(0.6)
    keep = pixel_information(block, np.eye(4), T, preset, INDEPENDENT, 5, Limits(step_m=0.0))
    fit = pixel_information(block, np.eye(4), T, preset, INDEPENDENT, 5, Limits())
    # the top face's outer ring of pixels sees the floor 10 cm down beside it: a 60 mm square
    # at 1.6-1.7 mm per pixel has about 36 x 4 pixels on its border, and nothing else steps
    top = keep.J[:, 5] > 0.99
    lost = int(top.sum()) - int(np.count_nonzero(fit.J[:, 5] > 0.99))
    assert 100 < lost < 250
    assert fit.pixels < keep.pixels and fit.H[5, 5] < keep.H[5, 5]
    # a plate 2 mm thick on the floor (a step under step_m beside it): no pixel is lost
    slab = _slab(0.06, 0.002)
    flat = pixel_information(slab, np.eye(4), _above(0.69), preset, INDEPENDENT, 5, Limits())
    full = pixel_information(slab, np.eye(4), _above(0.69), preset, INDEPENDENT, 5,
                             Limits(step_m=0.0))
    assert flat.pixels == full.pixels > 900


def test_a_part_beyond_the_image_is_not_in_view():
    preset = camera_preset("zivid2_m70")
    mesh = _slab(0.6)  # wider than the view at 0.3 m
    T = _above(0.3)
    assert not part_in_view(mesh.vertices, T, preset.intrinsics)
    assert part_in_view(mesh.vertices, _above(1.1), preset.intrinsics)


def test_ray_stride_follows_the_pipelines_order():
    assert ray_stride(30_000, 32_000) == 1.0 and ray_stride(10**6, 0) == 1.0
    assert ray_stride(60_000, 32_000) == 2.0  # every 2nd column
    assert ray_stride(100_000, 32_000) == 4.0  # 2 x 2
    assert ray_stride(150_000, 32_000) == 6.0  # 2 x 3
    assert ray_stride(250_000, 32_000) == 9.0  # 3 x 3


def test_covariance_of_a_free_direction_is_infinite():
    H = np.diag([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
    cov = covariance_of(H)
    assert np.isinf(cov[2, 2]) and cov[0, 0] == 1.0 and np.isinf(cov[0, 2])

"""weldcorr plan and the pipeline's pixel budget (``[filters.budget] pixels``): plan casts the
pixels of the grid the pipeline's per-pixel stages process, decided as ``observe`` decides it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from cad.camera import default_camera_pose, look_at
from cad.camera_presets import camera_preset
from cad.scene import load_scene, write_scene
from weldcorr.config.pipeline import BudgetConfig, FiltersConfig, PipelineConfig
from weldcorr.filters.roi import roi_bounds
from weldcorr.observe import PartRegion
from weldcorr.observe_budget import pixel_grid
from weldcorr.part_model import PartModel
from weldcorr.plan.information import pixel_grid_at, pixel_information
from weldcorr.plan.inputs import (
    Limits,
    SensorSpec,
    Tolerance,
    load_part,
    load_preset,
    mounting_from_placement,
    preset_sensor,
)
from weldcorr.plan.prediction import Plan, predict_pose
from weldcorr.sensor import inflation_factor


def _limits(pixels: int, **fields) -> Limits:
    return Limits(filters=FiltersConfig(budget=BudgetConfig(pixels=pixels)), **fields)


def _pose(preset: str, pixels: int, part: str = "bracket"):
    p = load_preset(preset)
    plan = Plan(load_part(part), p, preset_sensor(p), mounting_from_placement(0.7, 40.0, 40.0),
                Tolerance(0, 0), 1, p.frames, 0, _limits(pixels))
    return predict_pose(plan, np.eye(4))


def test_a_megapixel_camera_is_held_less_tightly_on_the_pipelines_grid():
    on_grid, info = _pose("zivid2_m70", 450_000)
    every, info_all = _pose("zivid2_m70", 0)
    assert info.grid_step == 3 and info_all.grid_step == 1
    # a ninth of the pixels (every pixel, the ray fit's budget keeps one of 6 of them instead)
    assert on_grid.sigma_mm > 1.1 * every.sigma_mm
    assert on_grid.sigma_deg > 1.1 * every.sigma_deg
    assert on_grid.acceptable == every.acceptable  # both far inside the gate limits
    # the pixels reported are the image's: each grid pixel stands for k x k of them
    assert math.isclose(on_grid.pixels, every.pixels, rel_tol=0.1)


def test_a_camera_within_the_budget_is_predicted_as_before():
    on_grid, info = _pose("kinect_v2", 450_000)
    every, _ = _pose("kinect_v2", 0)
    assert info.grid_step == 1
    assert (on_grid.sigma_mm, on_grid.sigma_deg, on_grid.pixels) == (
        every.sigma_mm, every.sigma_deg, every.pixels)


def test_the_grid_carries_its_pixels_information_and_counts_the_correlation_in_them():
    preset = camera_preset("d415")  # 1280 x 720: every 2nd row and column over 450,000
    mesh = trimesh.creation.box((0.2, 0.2, 0.01))
    mesh.apply_translation((0.8, 0.0, 0.005))
    T = look_at(np.array([0.8, 0.0, 0.71]), np.array([0.8, 1e-4, 0.01]))
    white = SensorSpec(1.0, 0.0, 0.0, "preset")
    full = pixel_information(mesh, np.eye(4), T, preset, white, 5, _limits(0, ray_budget=0))
    grid = pixel_information(mesh, np.eye(4), T, preset, white, 5,
                             _limits(450_000, ray_budget=0))
    assert (full.grid_step, grid.grid_step) == (1, 2)
    # independent pixels: a quarter of them, a quarter of the information
    assert math.isclose(grid.H[5, 5], full.H[5, 5] / 4, rel_tol=0.05)
    assert math.isclose(grid.pixels, full.pixels, rel_tol=0.05)
    spec = preset_sensor(preset)  # correlated over 4 image pixels: 2 of the grid's
    corr = pixel_information(mesh, np.eye(4), T, preset, spec, 5, _limits(450_000, ray_budget=0))
    assert math.isclose(corr.inflation, inflation_factor(spec.correlation_px / 2, 0.5))
    # the ray fit's point budget on top, in the grid's pixels (as observe strides them)
    strided = pixel_information(mesh, np.eye(4), T, preset, spec, 5,
                                _limits(450_000, ray_budget=grid.pixels // 4 // 3))
    assert strided.ray_keep > 1
    assert np.allclose(strided.H, corr.H / strided.ray_keep)
    assert math.isclose(strided.inflation, inflation_factor(
        spec.correlation_px / 2 / math.sqrt(strided.ray_keep),
        0.5 / math.sqrt(strided.ray_keep)))


@pytest.mark.parametrize("distance", [0.55, 0.95])
def test_plan_decides_the_grid_the_pipeline_decides_for_a_capture(tmp_path, distance):
    """A rendered structured-light capture: the step ``observe`` takes on its frames is the
    one plan takes from the preset's intrinsics, near (the crop) and far."""
    T = default_camera_pose((0.8, 0.0, 0.05), distance, 35.0, 200.0)
    scene = load_scene(write_scene(tmp_path / "s", part="tframe", n_frames=1, seed=3,
                                   camera="zivid2_m70", T_base_camera=T))
    part = PartModel.load(scene.model_path, units="mm")
    cfg = PipelineConfig()
    region = PartRegion.of(part)
    box = roi_bounds(np.stack([region.lo, region.hi]), cfg.filters.roi.margin_m)
    decided = pixel_grid(scene.frames, scene.T_base_camera, box, cfg)
    planned = pixel_grid_at(part.vertices, scene.T_base_camera,
                            camera_preset("zivid2_m70").intrinsics, cfg.filters)
    assert decided is not None and planned is not None
    assert planned == decided[0]
    # no budget: neither decimates
    off = cfg.filters.model_copy(update={"budget": BudgetConfig(pixels=0)})
    assert pixel_grid_at(part.vertices, scene.T_base_camera,
                         camera_preset("zivid2_m70").intrinsics, off) is None
    assert replace(planned, step=1).shape == (1200, 1944)


def test_plan_takes_the_correlation_step_the_pipeline_takes(tmp_path):
    """``[filters.budget] correlation_factor``: a rendered D435 capture (848 x 480, within
    the pixel budget) is observed on every 2nd row and column with a camera-check prior of
    2.88 px, and plan, given that measured correlation, casts the same grid; from the preset
    alone (a cell without a measured prior) and on time of flight, every pixel."""
    T = default_camera_pose((0.8, 0.0, 0.05), 1.1, 35.0, 200.0)
    scene = load_scene(write_scene(tmp_path / "s", part="tframe", n_frames=1, seed=3,
                                   camera="d435", T_base_camera=T))
    part = PartModel.load(scene.model_path, units="mm")
    budget = BudgetConfig(correlation_factor=1.0)
    cfg = PipelineConfig.model_validate({"filters": {"budget": budget.model_dump()},
                                         "sensor": {"correlation_px": 2.88}})
    region = PartRegion.of(part)
    box = roi_bounds(np.stack([region.lo, region.hi]), cfg.filters.roi.margin_m)
    decided = pixel_grid(scene.frames, scene.T_base_camera, box, cfg)
    preset = camera_preset("d435")
    measured = SensorSpec(1.0, 2.88, 0.44, "measured")
    planned = pixel_grid_at(part.vertices, scene.T_base_camera, preset.intrinsics,
                            cfg.filters, measured)
    assert decided is not None and planned is not None
    assert planned == decided[0] and planned.step == 2
    # without the knob, or without a sensor model: every pixel, as before
    off = FiltersConfig(budget=BudgetConfig(correlation_factor=0.0))
    assert pixel_grid_at(part.vertices, scene.T_base_camera, preset.intrinsics, off,
                         measured) is None
    assert pixel_grid_at(part.vertices, scene.T_base_camera, preset.intrinsics,
                         FiltersConfig(), measured).step == 2  # the default factor, 1.0
    assert pixel_grid_at(part.vertices, scene.T_base_camera, preset.intrinsics,
                         cfg.filters) is None
    limits = Limits(filters=cfg.filters)
    mesh = load_part("tframe").mesh
    assert pixel_information(mesh, np.eye(4), scene.T_base_camera, preset, measured, 1,
                             limits).grid_step == 2
    own = pixel_information(mesh, np.eye(4), scene.T_base_camera, preset,
                            preset_sensor(preset), 1, limits)
    assert own.grid_step == 1
    tof = camera_preset("kinect_v2")
    assert pixel_information(mesh, np.eye(4), scene.T_base_camera, tof, preset_sensor(tof),
                             1, limits).grid_step == 1

"""The pixel budget of ``observe`` (``[filters.budget] pixels``): a megapixel capture is
processed on every k-th row and column, as the capture of a camera of that grid; a capture
within the budget is not touched."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from cad.camera import Intrinsics, default_camera_pose
from cad.camera_presets import PRESETS
from cad.scene import load_scene, write_scene
from weldcorr.config.pipeline import BudgetConfig, PipelineConfig
from weldcorr.filters.image_decimate import PixelGrid
from weldcorr.observe import PartRegion, StageTimer, observe
from weldcorr.observe_budget import pixel_grid
from weldcorr.part_model import INTRINSICS_STEP_PX, PartModel, intrinsics_for
from weldcorr.pipeline import run_alignment


def _cfg(pixels: int | None = None, **filters) -> PipelineConfig:
    budget = {} if pixels is None else {"budget": {"pixels": pixels}}
    return PipelineConfig.model_validate({"filters": {**filters, **budget}})


def _scene(folder, preset: str, part: str, frames: int):
    T = default_camera_pose((0.8, 0.0, 0.05), 0.75, 35.0, 200.0)
    C = np.eye(4)
    C[:3, 3] = (0.02, -0.015, 0.0)
    C[:3, :3] = np.array([[np.cos(0.05), -np.sin(0.05), 0], [np.sin(0.05), np.cos(0.05), 0],
                          [0, 0, 1]])
    return load_scene(write_scene(folder, part=part, C=C, n_frames=frames, seed=3,
                                  camera=preset, T_base_camera=T))


@pytest.fixture(scope="module")
def zivid(tmp_path_factory):
    scene = _scene(tmp_path_factory.mktemp("zivid") / "s", "zivid2_m70", "tframe", 1)
    return scene, PartModel.load(scene.model_path, units="mm")


def test_the_budget_is_validated_and_leaves_sub_megapixel_cameras_alone() -> None:
    with pytest.raises(ValidationError):
        BudgetConfig(pixels=-1)
    assert BudgetConfig(pixels=0).pixels == 0
    default = BudgetConfig().pixels
    for name in ("kinect_v2", "azure_kinect_nfov", "d435"):
        K = PRESETS[name].intrinsics
        assert K.width * K.height <= default, name


def _plane_frame(K: Intrinsics) -> np.ndarray:
    """An organized frame of a plane 0.7 m in front of the camera, tilted 30 degrees."""
    v, u = np.mgrid[0:K.height, 0:K.width].astype(np.float64)
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], axis=-1)
    n = np.array([0.0, 0.5, np.sqrt(0.75)])
    return (d * (0.7 * n[2] / (d @ n))[..., None]).astype(np.float32)


def test_the_config_follows_the_grid() -> None:
    K = Intrinsics(1944, 1200, 1731.2, 1730.4, 975.3, 601.7, 0.3, 2.0)
    frame = _plane_frame(K)
    cam = {"width": K.width, "height": K.height, "fx": K.fx, "fy": K.fy, "cx": K.cx,
           "cy": K.cy}
    fitted = PipelineConfig.model_validate({"sensor": {"correlation_px": 3.0},
                                            "filters": {"budget": {"correlation_factor": 0}}})
    configured = PipelineConfig.model_validate(
        {"model": {"camera": {**cam, "from_frames": False}}})
    assert pixel_grid([frame], None, None, _cfg(0)) is None
    assert pixel_grid([frame[:600, :700]], None, None, fitted) is None  # within the budget
    correlated = PipelineConfig.model_validate({"sensor": {"correlation_px": 3.0}})
    assert pixel_grid([frame[:600, :700]], None, None, correlated)[0].step == 3  # the default
    grid, cfg = pixel_grid([frame, frame], None, None, fitted)
    assert grid == PixelGrid(3, 1200, 1944)
    c = cfg.model.camera  # the fit to the image, on a step of INTRINSICS_STEP_PX, scaled
    assert (c.width, c.height) == (648, 400)
    step = INTRINSICS_STEP_PX
    assert c.fx == pytest.approx(round(K.fx / step) * step / 3)
    assert c.cy == pytest.approx(round(K.cy / step) * step / 3)
    assert cfg.sensor.correlation_px == pytest.approx(1.0)
    assert cfg.sensor.independent_px == pytest.approx(1 / 3)
    # the fit to the grid's pixels snaps to them: the same intrinsics for every capture
    Kg = intrinsics_for(c, grid.of(frame))
    assert (Kg.fx, Kg.fy, Kg.cx, Kg.cy) == (c.fx, c.fy, c.cx, c.cy)
    _, cfg = pixel_grid([frame], None, None, configured)  # configured: scaled exactly
    c = cfg.model.camera
    assert (c.fx, c.fy, c.cx, c.cy) == pytest.approx((K.fx / 3, K.fy / 3, K.cx / 3, K.cy / 3))


def _assert_same_observation(a, b) -> None:
    np.testing.assert_array_equal(a.points, b.points)
    for name in ("points", "returns", "neighbours", "neighbour_rays"):
        np.testing.assert_array_equal(getattr(a.ray_points, name),
                                      getattr(b.ray_points, name))
    np.testing.assert_array_equal(a.frame, b.frame)
    assert a.intrinsics == b.intrinsics and a.sensor == b.sensor


def test_a_capture_within_the_budget_is_bit_identical(tmp_path) -> None:
    """Kinect v2 at 512 x 424: the default budget gives the observation of no budget, and so
    does the correlation rule with a time-of-flight prior (camera-check measures 0.40 px; at
    most ``independent_px``, 1 px) or none. The support plane is off (Open3D's RANSAC draws in
    thread order)."""
    scene = _scene(tmp_path / "k", "kinect_v2", "bracket", 2)
    region = PartRegion.of(PartModel.load(scene.model_path, units="mm"))
    timer = StageTimer()
    flt = {"plane": {"enabled": False}}
    a = observe(scene.frames, scene.T_base_camera, region, _cfg(None, **flt), timer)
    b = observe(scene.frames, scene.T_base_camera, region, _cfg(0, **flt))
    assert "decimate" not in timer.ms
    assert len(a.points) > 1000
    _assert_same_observation(a, b)
    tof = {"filters": {**flt, "budget": {"correlation_factor": 4.0}}}
    for prior in ({}, {"sensor": {"correlation_px": 0.40}}, {"sensor": {"correlation_px": 0.95}}):
        timer = StageTimer()
        c = observe(scene.frames, scene.T_base_camera, region,
                    PipelineConfig.model_validate({**tof, **prior}), timer)
        assert "decimate" not in timer.ms
        _assert_same_observation(a, c)


def test_correlated_noise_sets_a_coarser_grid() -> None:
    """The grid step is at least floor(correlation_factor x the prior's correlation length),
    within the pixel budget too (D435 848 x 480), and the larger of that and the pixel
    count's (D415 1280 x 720: 2)."""
    def grid(K: Intrinsics, corr: float, factor: float):
        cfg = PipelineConfig.model_validate({"sensor": {"correlation_px": corr}, "filters": {
            "budget": {"correlation_factor": factor}}})
        return pixel_grid([_plane_frame(K)], None, None, cfg)

    d435, d415 = PRESETS["d435"].intrinsics, PRESETS["d415"].intrinsics
    assert grid(d435, 2.88, 0.0) is None  # the knob off: within the budget
    assert grid(d435, 0.9, 4.0) is None  # independent pixels
    g, cfg = grid(d435, 2.88, 1.0)
    assert g == PixelGrid(2, d435.height, d435.width)
    assert cfg.sensor.correlation_px == pytest.approx(1.44)  # in the grid's pixels
    assert (cfg.model.camera.width, cfg.model.camera.height) == (424, 240)
    assert grid(d415, 3.04, 0.0)[0].step == 2  # the pixel count's
    assert grid(d415, 3.04, 0.5)[0].step == 2  # the larger of the two
    assert grid(d415, 3.04, 1.0)[0].step == 3
    assert grid(d415, 3.04, 1.5)[0].step == 4
    no_budget = PipelineConfig.model_validate({"sensor": {"correlation_px": 3.04}, "filters": {
        "budget": {"pixels": 0, "correlation_factor": 1.0}}})
    assert pixel_grid([_plane_frame(d415)], None, None, no_budget)[0].step == 3
    with pytest.raises(ValidationError):
        BudgetConfig(correlation_factor=-0.5)


def test_a_megapixel_capture_is_observed_on_a_consistent_grid(zivid) -> None:
    scene, part = zivid
    region = PartRegion.of(part)
    H, W = np.shape(scene.frames[0])[:2]
    budget = H * W // 7  # every 3rd row and column: 648 x 400
    timer = StageTimer()
    obs = observe(scene.frames, scene.T_base_camera, region, _cfg(budget), timer)
    full = observe(scene.frames, scene.T_base_camera, region, _cfg(0))
    grid = PixelGrid(3, H, W)
    assert "decimate" in timer.ms
    frame = np.asarray(obs.frame)
    assert frame.shape[:2] == grid.shape == (obs.intrinsics.height, obs.intrinsics.width)
    # the intrinsics are the grid's: the full image's divided by 3
    K, Kg = full.intrinsics, obs.intrinsics
    for a, b in ((Kg.fx, K.fx / 3), (Kg.fy, K.fy / 3), (Kg.cx, K.cx / 3), (Kg.cy, K.cy / 3)):
        assert abs(a - b) <= INTRINSICS_STEP_PX
    # the frame is the full image's every 3rd pixel, and its points lie on its pixels' rays
    every3 = np.asarray(full.frame)[::3, ::3]  # (the edge test and the crop judge on each
    seen = np.isfinite(frame[..., 2])  # grid's own neighbours: compare where both kept)
    both = seen & np.isfinite(every3[..., 2])
    assert seen.sum() > 1000 and both.sum() > 0.9 * seen.sum()
    np.testing.assert_array_equal(frame[both], every3[both])
    rows, cols = np.nonzero(seen)
    u, v, _ = Kg.project(frame[seen].astype(np.float64))
    assert np.abs(u - cols).max() < 0.6 and np.abs(v - rows).max() < 0.6
    # the image's intrinsics (fitted, on a step of INTRINSICS_STEP_PX) scaled, not refitted
    for value in (Kg.fx, Kg.fy, Kg.cx, Kg.cy):
        assert abs(value * 3 / INTRINSICS_STEP_PX - round(value * 3 / INTRINSICS_STEP_PX)) \
            < 1e-9, Kg
    # the sensor model in the grid's pixels: every ray point weighed, the prior's lengths /3
    assert obs.sensor is not None and obs.sensor.spacing_px == 1.0
    assert obs.sensor.independent_px == pytest.approx(full.sensor.independent_px / 3)
    # the ray points' budget still strides the grid's pixels on top
    tight = PipelineConfig.model_validate(
        {"filters": {"budget": {"pixels": budget, "ray_points": len(obs.ray_points) // 4}}})
    strided = observe(scene.frames, scene.T_base_camera, region, tight)
    assert len(strided.ray_points) <= len(obs.ray_points) // 4
    assert strided.sensor.spacing_px >= 2.0
    assert strided.sensor.inflation <= obs.sensor.inflation


def test_a_decimated_megapixel_scene_aligns(zivid) -> None:
    scene, part = zivid
    res = run_alignment(part, scene.frames, scene.T_base_camera, _cfg())
    assert "decimate" in res.timings_ms
    assert res.accepted, [r.as_json() for r in res.reasons]
    V = np.asarray(part.vertices)
    err = np.linalg.norm(V @ (res.correction[:3, :3] - scene.C_true[:3, :3]).T
                         + res.correction[:3, 3] - scene.C_true[:3, 3], axis=1)
    assert err.mean() < 0.3e-3 and err.max() < 1.0e-3, err

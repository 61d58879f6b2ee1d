"""Point budgets of ``observe``: the registration gets at most so many points, and the sensor
model counts them as far apart as they are."""

from __future__ import annotations

import numpy as np
import pytest

from cad.camera import default_camera_pose
from cad.scene import load_scene, write_scene
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.observe import PartRegion, observe
from weldcorr.part_model import PartModel


def _cfg(scene_points: int, ray_points: int) -> PipelineConfig:
    return PipelineConfig.model_validate(
        {"filters": {"budget": {"scene_points": scene_points, "ray_points": ray_points}}})


@pytest.fixture(scope="module")
def d435(tmp_path_factory):
    T = default_camera_pose((0.8, 0.0, 0.05), 0.65, 35.0, 120.0)
    scene = load_scene(write_scene(tmp_path_factory.mktemp("d435") / "s", part="flange",
                                   n_frames=3, seed=4, camera="d435", T_base_camera=T))
    return scene, PartRegion.of(PartModel.load(scene.model_path, units="mm"))


def test_budgets_bound_the_points_and_space_the_sensor_model(d435) -> None:
    scene, region = d435
    free = observe(scene.frames, scene.T_base_camera, region, _cfg(0, 0))
    n_scene, n_rays = len(free.points), len(free.ray_points)
    assert n_scene > 4000 and n_rays > 4000
    tight = observe(scene.frames, scene.T_base_camera, region, _cfg(n_scene // 3, n_rays // 3))
    assert n_scene // 5 < len(tight.points) <= n_scene // 3
    assert n_rays // 10 < len(tight.ray_points) <= n_rays // 3
    k = tight.sensor.spacing_px  # sqrt(rows x columns) of the stride: 1 x 2, 2 x 2, 2 x 3, ...
    assert k >= np.sqrt(2) and any(np.isclose(k * k, a * b) for a in range(1, 5)
                                   for b in (a, a + 1))
    assert free.sensor.spacing_px == 1.0
    assert tight.inflation < free.inflation  # points k pixels apart share less of their noise
    assert tight.sensor.correlation_px == free.sensor.correlation_px
    # the kept ray points are a subset of the full set (the same pixels' means)
    full = {tuple(p) for p in np.round(free.ray_points.points, 9)}
    assert all(tuple(p) in full for p in np.round(tight.ray_points.points, 9))


def test_a_budget_above_the_count_changes_nothing(d435) -> None:
    scene, region = d435
    free = observe(scene.frames, scene.T_base_camera, region, _cfg(0, 0))
    roomy = observe(scene.frames, scene.T_base_camera, region,
                    _cfg(2 * len(free.points), len(free.ray_points)))
    np.testing.assert_array_equal(roomy.points, free.points)
    np.testing.assert_array_equal(roomy.ray_points.points, free.ray_points.points)
    assert roomy.sensor == free.sensor
    # the scene budget counts the voxel grid's points (before outliers and MLS)
    below = observe(scene.frames, scene.T_base_camera, region, _cfg(len(free.points), 0))
    assert len(below.points) < len(free.points)


def test_a_scene_budget_without_rays_spaces_the_voxels(d435) -> None:
    scene, region = d435
    cfg = PipelineConfig.model_validate({"frames": {"measured": "median"},
                                         "filters": {"budget": {"scene_points": 3000}}})
    obs = observe(scene.frames, scene.T_base_camera, region, cfg)
    assert len(obs.points) <= 3000 and obs.rays is not None
    assert len(obs.ray_points) <= 3000  # the points before MLS, on the coarser grid
    base = observe(scene.frames, scene.T_base_camera, region, cfg.model_copy(update={
        "filters": cfg.filters.model_copy(update={"budget": cfg.filters.budget.model_copy(
            update={"scene_points": 0})})}))
    assert obs.sensor.spacing_px > base.sensor.spacing_px

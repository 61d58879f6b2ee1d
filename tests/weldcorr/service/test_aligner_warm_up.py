"""The aligner's warm-up samples each model under the key the first alignment looks up: with a
megapixel camera that is the pixel budget's grid (``[filters.budget] pixels``), not the
configured image."""

from __future__ import annotations

import numpy as np
import pytest

from cad.camera import default_camera_pose
from cad.camera_presets import camera_preset
from cad.parts import sample_part_path
from cad.scene import load_scene, write_scene
from tests.weldcorr.service.conftest import FAST_PIPELINE
from weldcorr.config.cell import load_cell_config
from weldcorr.part_model import PartModel
from weldcorr.service.aligner import ThreadAligner

PART = "tframe"


def _aligner(tmp_path, preset: str, pixels: int | None = None) -> ThreadAligner:
    K = camera_preset(preset).intrinsics
    camera = {"width": K.width, "height": K.height, "fx": K.fx, "fy": K.fy, "cx": K.cx,
              "cy": K.cy, "min_range_m": K.min_range_m, "max_range_m": K.max_range_m}
    budget = {} if pixels is None else {"budget": {"pixels": pixels}}
    pipeline = {**FAST_PIPELINE, "model": {**FAST_PIPELINE["model"], "camera": camera},
                "filters": {**FAST_PIPELINE["filters"], **budget}}
    cfg = load_cell_config(None, data_dir=str(tmp_path / "data"),
                           parts={PART: {"model": f"sample:{PART}", "pipeline": pipeline}})
    return ThreadAligner(cfg, {PART: PartModel.load(sample_part_path(PART), units="mm")})


def _capture(tmp_path, preset: str):
    T = default_camera_pose((0.8, 0.0, 0.05), 0.7, 35.0, 200.0)
    C = np.eye(4)
    C[:3, 3] = (0.01, -0.01, 0.0)
    return load_scene(write_scene(tmp_path / "scene", part=PART, C=C, n_frames=1, seed=5,
                                  camera=preset, T_base_camera=T))


@pytest.mark.parametrize("pixels", [None, 0])
def test_the_first_megapixel_alignment_finds_the_warmed_samples(tmp_path, pixels):
    """Zivid 2 M70 class, 1944 x 1200: with the default budget the pipeline runs on every
    k-th row and column and its intrinsics (the sample cache's key) are the grid's; with no
    budget, the image's. Either way the warm-up sampled exactly what the alignment uses."""
    scene = _capture(tmp_path, "zivid2_m70")
    aligner = _aligner(tmp_path, "zivid2_m70", pixels)
    assert aligner.cached_samples() == {PART: 0}
    aligner.warm_up(scene.T_base_camera)
    assert aligner.cached_samples() == {PART: 1}
    result = aligner.run(PART, scene.frames, scene.T_base_camera, retry=False)
    assert ("decimate" in result.timings_ms) == (pixels is None)  # the budget did bite
    assert aligner.cached_samples() == {PART: 1}  # the warm-up's key was hit: no new set


def test_a_camera_within_the_budget_warms_the_configured_image(tmp_path):
    scene = _capture(tmp_path, "kinect_v2")
    aligner = _aligner(tmp_path, "kinect_v2")
    aligner.warm_up(scene.T_base_camera)
    result = aligner.run(PART, scene.frames, scene.T_base_camera, retry=False)
    assert "decimate" not in result.timings_ms
    assert aligner.cached_samples() == {PART: 1}

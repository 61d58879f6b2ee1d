"""The image crop of ``observe``: the same observation as on the whole image, on fewer pixels."""

from __future__ import annotations

import numpy as np
import pytest

from cad.camera import Intrinsics, default_camera_pose
from cad.scene import load_scene, write_scene
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.filters.image_crop import ImageCrop, box_crop
from weldcorr.observe import PartRegion, StageTimer, observe
from weldcorr.part_model import PartModel


def _same(a, b) -> None:
    """Two arrays equal where either is finite (NaN rows compare equal)."""
    if a is None or b is None:
        assert a is None and b is None
        return
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _observations(scene, margin_m: float):
    """The observation with and without the crop. The support plane is off: Open3D's RANSAC
    draws in thread order, so on a loaded machine two runs of it on the same points can keep
    a few points more or less (the crop's own stages run before it). Every pixel: the pixel
    budget would decimate the whole image and the crop by different steps."""
    part = PartModel.load(scene.model_path, units="mm")
    flt = {"roi": {"margin_m": margin_m}, "plane": {"enabled": False},
           "budget": {"pixels": 0}}
    cfg = PipelineConfig.model_validate({"filters": flt})
    whole = PipelineConfig.model_validate(
        {"filters": {**flt, "roi": {"margin_m": margin_m, "image_crop": False}}})
    timer = StageTimer()
    cropped = observe(scene.frames, scene.T_base_camera, PartRegion.of(part), cfg, timer)
    full = observe(scene.frames, scene.T_base_camera, PartRegion.of(part), whole)
    return cropped, full, timer


# the search margin the view leaves pixels out with (a crop of most of the image is skipped)
@pytest.mark.parametrize(("preset", "part", "frames", "margin_m"),
                         [("kinect_v2", "bracket", 5, 0.05), ("d435", "flange", 3, 0.08),
                          ("zivid2_m70", "tframe", 1, 0.0)])
def test_crop_gives_the_same_observation(tmp_path, preset: str, part: str, frames: int,
                                         margin_m: float) -> None:
    T = default_camera_pose((0.8, 0.0, 0.05), 0.75, 35.0, 200.0)
    C = np.eye(4)
    C[:3, 3] = (0.02, -0.015, 0.0)
    scene = load_scene(write_scene(tmp_path / preset, part=part, C=C, n_frames=frames, seed=3,
                                   camera=preset, T_base_camera=T))
    cropped, full, timer = _observations(scene, margin_m)
    assert "crop" in timer.ms  # timed where it crops
    frame = np.asarray(cropped.frame)
    assert frame.shape == np.shape(scene.frames[0])
    assert np.isnan(frame[..., 2]).mean() > np.isnan(np.asarray(full.frame)[..., 2]).mean(), \
        "the crop must leave out part of the image"
    assert len(cropped.points) > 500, (len(cropped.points), len(full.points))
    _same(cropped.points, full.points)
    for name in ("points", "returns", "neighbours", "neighbour_rays"):
        _same(getattr(cropped.ray_points, name), getattr(full.ray_points, name))
    assert cropped.intrinsics == full.intrinsics
    assert (cropped.sensor is None) == (full.sensor is None)
    if full.sensor is not None:
        assert cropped.sensor == full.sensor
    seen = np.isfinite(frame[..., 2])  # inside the crop the frame is the whole image's
    _same(frame[seen], np.asarray(full.frame)[seen])


def test_box_behind_the_camera_or_other_size_uses_the_whole_image() -> None:
    K = Intrinsics.kinect_v2()
    T = np.eye(4)  # camera at the base origin looking along +z
    lo, hi = np.array([-0.1, -0.1, 0.5]), np.array([0.1, 0.1, 0.7])
    crop = box_crop(lo, hi, T, K, (K.height, K.width), 4)
    assert crop is not None and not crop.whole
    u = K.fx * np.array([-0.1, 0.1]) / 0.5 + K.cx  # the nearest face spans the widest
    assert crop.c0 <= np.floor(u[0]) - 4 and crop.c1 >= np.ceil(u[1]) + 4
    assert box_crop(lo - [0, 0, 0.6], hi, T, K, (K.height, K.width), 4) is None  # behind
    assert box_crop(lo, hi, T, K, (100, 100), 4) is None  # intrinsics of another image
    far = box_crop(lo + [5.0, 0, 0], hi + [5.0, 0, 0], T, K, (K.height, K.width), 4)
    assert far is not None and far.shape == (1, 1)  # off the image: nothing to see


def test_image_crop_indices() -> None:
    c = ImageCrop(10, 20, 5, 9, 30, 40)
    assert c.shape == (10, 4) and not c.whole
    assert c.to_image(np.array([0, 5])).tolist() == [10 * 40 + 5, 11 * 40 + 6]
    assert c.contains(np.array([10 * 40 + 5, 9 * 40 + 5, 19 * 40 + 8, 19 * 40 + 9])).tolist() \
        == [True, False, True, False]
    sub = np.ones((10, 4, 3), dtype=np.float32)
    full = c.paste(sub)
    assert full.shape == (30, 40, 3) and np.isfinite(full).sum() == sub.size
    with pytest.raises(ValueError):
        ImageCrop(0, 31, 0, 1, 30, 40)


def test_unorganized_frames_are_not_cropped(tmp_path) -> None:
    scene = load_scene(write_scene(tmp_path / "s", part="bracket", n_frames=3, seed=1))
    part = PartModel.load(scene.model_path, units="mm")
    flat = [np.asarray(f).reshape(-1, 3) for f in scene.frames]
    obs = observe(flat, scene.T_base_camera, PartRegion.of(part), PipelineConfig())
    assert obs.frame is not None and np.ndim(obs.frame) == 2 and len(obs.points) > 500

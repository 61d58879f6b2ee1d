"""The sensor model measured from frames: correlation length, static share, noise, inflation.

Frames are a tilted plane plus the simulator's own correlated noise fields
(``cad.triangulation_noise``), whose autocorrelation falls to 1/e at twice their kernel sigma.
"""

from __future__ import annotations

import numpy as np
import pytest

from cad.triangulation_noise import correlated_field, mixed_field
from weldcorr.config.sensor import SensorConfig
from weldcorr.errors import InputError
from weldcorr.observation import Observation
from weldcorr.registration.uncertainty import from_information
from weldcorr.sensor import SensorModel, inflation_factor, measure

H, W = 160, 200


def _frames(kernel_px: float, static_share: float, n: int = 5, sigma_m: float = 0.001,
            seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W]
    plane = 0.8 + 0.0004 * u - 0.0003 * v
    static = correlated_field(rng, (H, W), kernel_px)
    return np.stack([plane + sigma_m * mixed_field(static, rng, (H, W), kernel_px, static_share)
                     for _ in range(n)])


def test_independent_pixels_count_once() -> None:
    m = measure(_frames(0.0, 0.0), np.ones((H, W), bool), SensorConfig())
    assert m is not None and m.correlation_px <= 1.0
    assert m.inflation == 1.0
    assert m.noise_m == pytest.approx(0.001, rel=0.05)
    assert m.static_share is not None and m.static_share < 0.05


@pytest.mark.parametrize("kernel_px", [1.5, 2.0])
def test_correlation_length_and_static_share_measured(kernel_px: float) -> None:
    m = measure(_frames(kernel_px, 0.5), np.ones((H, W), bool), SensorConfig())
    assert m is not None
    assert m.correlation_px == pytest.approx(2 * kernel_px, rel=0.1)
    assert m.static_share == pytest.approx(0.5, abs=0.08)
    assert m.noise_m == pytest.approx(0.001, rel=0.1)
    assert m.temporal_m == pytest.approx(0.001 * np.sqrt(0.5), rel=0.1)
    # the correlated patch: about pi L^2 pixels
    assert 0.6 * np.pi * m.correlation_px**2 < m.inflation < 1.2 * np.pi * m.correlation_px**2


def test_one_frame_has_no_static_share_and_holes_are_tolerated() -> None:
    Z = _frames(1.5, 0.0, n=1)
    usable = np.random.default_rng(1).random((H, W)) > 0.03  # scattered missing pixels
    m = measure(Z, usable, SensorConfig())
    assert m is not None and m.frames == 1
    assert m.static_share is None and m.temporal_m is None
    assert m.correlation_px == pytest.approx(3.0, rel=0.15)


def test_too_few_pixels_gives_none() -> None:
    usable = np.zeros((H, W), bool)
    usable[:20, :20] = True
    assert measure(_frames(0.0, 0.0), usable, SensorConfig()) is None


def test_inflation_rule() -> None:
    assert inflation_factor(0.0) == 1.0
    assert inflation_factor(1.0) == 1.0
    assert 1.0 < inflation_factor(1.1) < 2.0  # grows from 1, no jump
    assert inflation_factor(4.0) == pytest.approx(np.pi * 16 - np.pi * 1, rel=0.05)
    assert inflation_factor(3.0, independent_px=3.0) == 1.0


def test_prior_and_validation() -> None:
    assert SensorModel.prior(SensorConfig()) is None
    p = SensorModel.prior(SensorConfig(correlation_px=3.0, noise_mm=0.5, static_share=0.5))
    assert p is not None and p.source == "prior" and p.inflation > 10
    with pytest.raises(InputError):
        SensorModel(0.001, 2.0, 0.5, 100, 5)  # inflation below 1
    with pytest.raises(InputError):
        SensorModel(0.001, 2.0, 3.0, 100, 5, static_share=1.5)
    with pytest.raises(InputError):
        Observation(np.zeros((3, 3)), sensor="d415")
    assert Observation(np.zeros((3, 3)), sensor=p).inflation == p.inflation
    assert Observation(np.zeros((3, 3))).inflation == 1.0


def test_uncertainty_grows_with_the_inflation() -> None:
    Hm = np.diag([4e6, 5e6, 6e6, 1e8, 2e8, 3e8])
    V = np.random.default_rng(2).normal(size=(50, 3)) * 0.05
    plain = from_information(Hm, np.zeros(3), V)
    inflated = from_information(Hm, np.zeros(3), V, inflation=25.0)
    assert inflated.vertex_rms_mm == pytest.approx(5 * plain.vertex_rms_mm)
    assert inflated.rotation_deg == pytest.approx(5 * plain.rotation_deg)
    assert not np.isfinite(from_information(Hm, np.zeros(3), V, inflation=0.5).vertex_rms_mm)


def test_a_voxel_grid_spaces_the_correlation_out() -> None:
    m = measure(_frames(2.0, 0.5), np.ones((H, W), bool), SensorConfig())
    assert m is not None and m.inflation > 20
    assert m.for_spacing(1.0).inflation == pytest.approx(m.inflation)
    # points one correlation length apart still share exp(-1) with each neighbour
    one = m.for_spacing(m.correlation_px)
    assert one.inflation == pytest.approx(inflation_factor(1.0, 0.0), rel=0.1)
    coarse = m.for_spacing(3 * m.correlation_px)  # exp(-9): independent
    assert coarse.inflation == pytest.approx(1.0, abs=0.01)
    assert coarse.correlation_px == m.correlation_px
    assert 1.0 < m.for_spacing(2.0).inflation < m.inflation


@pytest.mark.parametrize(("preset", "correlated"), [("d435", True), ("kinect_v2", False)])
def test_observe_measures_the_capture(tmp_path, preset: str, correlated: bool) -> None:
    from cad.camera import default_camera_pose
    from cad.scene import load_scene, write_scene
    from weldcorr.config.pipeline import PipelineConfig
    from weldcorr.observe import PartRegion, observe
    from weldcorr.part_model import PartModel

    T = default_camera_pose((0.8, 0.0, 0.05), 0.7, 35.0, 40.0)
    scene = load_scene(write_scene(tmp_path / preset, part="tframe", n_frames=3, seed=2,
                                   camera=preset, T_base_camera=T))
    part = PartModel.load(scene.model_path, units="mm")
    obs = observe(scene.frames, scene.T_base_camera, PartRegion.of(part), PipelineConfig())
    assert obs.sensor is not None and obs.sensor.source == "measured"
    assert obs.sensor.frames == 3
    if correlated:
        # per pixel (the point budget may space the fitted points out: less per point)
        assert obs.sensor.correlation_px > 2.0 and obs.sensor.for_spacing(1.0).inflation > 10
        assert obs.inflation == pytest.approx(obs.sensor.for_spacing(
            obs.sensor.spacing_px).inflation)
    else:
        assert obs.sensor.correlation_px <= 1.0 and obs.inflation == 1.0
    off = PipelineConfig.model_validate({"sensor": {"measure": False}})
    assert observe(scene.frames, scene.T_base_camera, PartRegion.of(part), off).sensor is None

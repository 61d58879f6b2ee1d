"""Two ±150 mm scenes that once gave accepted wrong corrections (found outside the benchmark's
seeds): a local fit 8.5 degrees / 29 mm off with fitness 0.72, and one 1 degree / 3.4 mm off that
the refinements could correct but a 2 mm guard refused. Both must now end at the true pose.

They are rendered by the camera revision they were found with (``camera_model=1``) from the
camera they were found with (azimuth 200 deg, 30 deg from vertical, 1.1 m: the benchmark's until
2026-12-18): the same seeds under the current camera give other frames, on which the old settings
happen to succeed.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.weldcorr.registration.synthetic import vertex_errors
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.pipeline import PartModel, run_alignment

#: The true correction of both scenes (yaw 20.3 deg, a ±150 mm displacement), base frame.
C_TRUE = np.array([[0.9380314278477154, -0.3465501989178137, 0.0, -0.06864877126597499],
                   [0.3465501989178137, 0.9380314278477154, 0.0, -0.23729217532328364],
                   [0.0, 0.0, 1.0, -0.0004783029204538708],
                   [0.0, 0.0, 0.0, 1.0]])


def _found_with() -> np.ndarray:
    """T_base_camera of the camera these scenes were found with."""
    from cad.camera import default_camera_pose

    return default_camera_pose(azimuth_deg=200.0, tilt_deg=30.0, distance_m=1.1)


def _config() -> PipelineConfig:
    return PipelineConfig.model_validate({"filters": {"roi": {"margin_m": 0.22}}})


@pytest.mark.parametrize("seed", [5001, 5002])
def test_formerly_accepted_wrong_scenes_end_at_the_true_pose(tmp_path, seed):
    from cad.scene import load_scene, write_scene

    scene = load_scene(write_scene(tmp_path / "s", part="bracket", C=C_TRUE, n_frames=5,
                                   seed=seed, camera_model=1, T_base_camera=_found_with()))
    part = PartModel.load(scene.model_path)
    result = run_alignment(part, scene.frames, scene.T_base_camera, _config())
    err = vertex_errors(part.vertices, C_TRUE, result.correction)
    assert err.max() < 0.5e-3, err.max()
    assert result.free_space < 0.05
    # from 1.1 m the pixels hold a bracket's rotation only to about 0.04-0.05 deg (1 sigma): the
    # default limit (0.04 deg) may refuse the right pose as uncertain, and for nothing else
    assert result.accepted or all(r.code == "uncertain" for r in result.reasons), \
        result.reasons
    # under the limit these scenes were written for (0.08 deg) the same pose is accepted
    loose = _config().model_copy(update={"gates": _config().gates.model_copy(
        update={"max_uncertainty_deg": 0.08})})
    again = run_alignment(part, scene.frames, scene.T_base_camera, loose)
    assert again.accepted, again.reasons
    # the same pose, to a micrometre (under the default limit the global search may refine it
    # once more, from its own start)
    np.testing.assert_allclose(again.correction, result.correction, rtol=0, atol=1e-6)


def test_the_free_space_gate_refuses_the_wrong_local_fit(tmp_path):
    """Without the global search the 8.5 degree local fit is all there is: it must be refused,
    and the reason must say the camera sees through the part."""
    from cad.scene import load_scene, write_scene

    scene = load_scene(write_scene(tmp_path / "s", part="bracket", C=C_TRUE, n_frames=5,
                                   seed=5002, camera_model=1, T_base_camera=_found_with()))
    cfg = _config().model_copy(update={"registration": _config().registration.model_copy(
        update={"global_init": _config().registration.global_init.model_copy(
            update={"mode": "never"})})})
    result = run_alignment(PartModel.load(scene.model_path), scene.frames,
                           scene.T_base_camera, cfg)
    assert not result.accepted
    assert any(r.code == "see_through" for r in result.reasons), result.reasons
    assert result.free_space > 0.05


#: A local (±50 mm) scene seen from azimuth 260 deg, 50 deg from vertical (not the benchmark's
#: camera): the clamp hides the faces that hold the bracket along its length.
C_CLAMPED = np.array([[0.9922657848949307, 0.12413143085797104, 0.0, -0.03040845819122802],
                      [-0.12413143085797104, 0.9922657848949307, 0.0, 0.08961644333108976],
                      [0.0, 0.0, 1.0, -0.0011861790372954015],
                      [0.0, 0.0, 0.0, 1.0]])


def test_a_fit_slid_along_the_part_is_refused(tmp_path):
    """Before the fitness-peak gate this scene was accepted 7.1 mm off along the bracket's
    length (fitness 0.80, every other gate passed). It must be refused, or found; since
    weakly held directions are fitted down to 0.0003 it ends 6.9 mm off, at a peak of fitness,
    and the uncertainty gate refuses it (the length stays unheld)."""
    from cad.camera import default_camera_pose
    from cad.scene import load_scene, write_scene

    scene = load_scene(write_scene(tmp_path / "s", part="bracket", C=C_CLAMPED, n_frames=5,
                                   seed=1004, T_base_camera=default_camera_pose(
                                       azimuth_deg=260.0, tilt_deg=50.0)))
    part = PartModel.load(scene.model_path)
    V = part.vertices

    def run(config: PipelineConfig):
        result = run_alignment(part, scene.frames, scene.T_base_camera, config)
        err = vertex_errors(V, C_CLAMPED, result.correction)
        return result, float(err.max())

    result, err = run(PipelineConfig())
    assert not result.accepted or err < 1e-3, (err, result.reasons)
    # the mesh and ray steps leave the length (held below min_information) where the ICP put
    # it, so the pixels are not counted as holding that direction
    assert "unheld" in [r.code for r in result.reasons], result.reasons
    # with the limit at 0.001 the fit slides farther along the length, to a pose that is no
    # peak of fitness: the probes name it
    loose = {"surface": {"min_information": 0.001}, "rays": {"min_information": 0.001}}
    slid, err_slid = run(PipelineConfig.model_validate({"registration": loose}))
    assert not slid.accepted and err_slid > 2e-3, (err_slid, slid.reasons)
    assert "not_a_peak" in [r.code for r in slid.reasons], slid.reasons
    assert slid.peak.gain > 0.0
    # without the probes the uncertainty gate refuses it too
    alone, err_alone = run(PipelineConfig.model_validate({"registration": {
        **loose, "peak": {"steps_m": []}}}))
    assert not alone.accepted and err_alone > 2e-3, (err_alone, alone.reasons)
    assert "unheld" in [r.code for r in alone.reasons], alone.reasons
    # the gates are what refuse it: without the probes, the ray step (and with it the
    # uncertainty) and the free-space gate, the wrong fit along the length is accepted
    bare = PipelineConfig.model_validate({
        "registration": {"peak": {"steps_m": []}, "rays": {"enabled": False}},
        "gates": {"max_free_space": 1.0}})
    unguarded, err_unguarded = run(bare)
    assert unguarded.accepted and err_unguarded > 2e-3, (err_unguarded, unguarded.reasons)


#: A ±150 mm scene from the benchmark's camera (seed-1 global bracket 018): a clamp stands in
#: front of a patch of the part.
C_SHADOWED = np.array([[0.7337792054322958, 0.6793880170235185, 0.0, 0.33139139431301545],
                       [-0.6793880170235185, 0.7337792054322958, 0.0, 0.520325485702446],
                       [0.0, 0.0, 1.0, 0.00035800824833619226],
                       [0.0, 0.0, 0.0, 1.0]])


def test_a_clamps_shadow_does_not_flatten_the_peak_of_a_held_fit(tmp_path):
    """The fit is right (0.04 mm), yet counted with the samples in the clamp's shadow a 4 mm
    probe along the length leaves fitness unchanged: the probe slides shadowed samples out
    into the light as fast as it slides others off the part's edges. The probes leave out the
    samples a scene point stands in front of, and then every probe lowers fitness."""
    from cad.scene import load_scene, write_scene

    scene = load_scene(write_scene(tmp_path / "s", part="bracket", C=C_SHADOWED, n_frames=5,
                                   seed=1018))
    part = PartModel.load(scene.model_path)

    def run(config: PipelineConfig):
        result = run_alignment(part, scene.frames, scene.T_base_camera, config)
        return result, float(vertex_errors(part.vertices, C_SHADOWED, result.correction).max())

    wide = {"filters": {"roi": {"margin_m": 0.22}}, "gates": {"max_translation_mm": 220.0}}
    result, err = run(PipelineConfig.model_validate(wide))
    assert result.accepted and err < 0.3e-3, (err, result.reasons)
    assert result.peak.hidden > 20 and result.peak.gain < -0.005, result.peak
    # the fitness gate judges the samples no scene point hides (gates.max_hidden_share)
    assert result.peak.hidden / (result.peak.hidden + result.peak.probed) < 0.25
    counted = PipelineConfig.model_validate({**wide, "registration": {
        "peak": {"hidden_margin_m": 0.0}}})
    flat, err_flat = run(counted)
    assert flat.peak.hidden == 0 and flat.peak.gain > -0.001, flat.peak
    assert not flat.accepted and any(r.code == "not_a_peak" for r in flat.reasons)
    assert err_flat < 0.3e-3  # the same right fit, refused only by the probes


#: A ±150 mm scene from the benchmark's camera (seed-12 global bracket 020): the bracket's
#: gusset, a strip two pixels wide at 67 deg, is the only surface that holds the part's weakest
#: direction, and its pixels border a depth step whose far side returned no light.
C_GUSSET = np.array([[0.9549702772020335, -0.2967014824038989, 0.0, -0.09075907122529178],
                     [0.2967014824038989, 0.9549702772020335, 0.0, -0.1811381932946477],
                     [0.0, 0.0, 1.0, -0.0007594372865936349],
                     [0.0, 0.0, 0.0, 1.0]])


def test_pixels_beside_a_step_the_camera_did_not_see_stay_out_of_the_ray_fit(tmp_path):
    """Judged by the measured neighbours alone, the gusset's pixels beside the step look clean:
    the far neighbour either returned nothing or, its ray jittered by a fraction of a pixel,
    met the gusset in one frame. Their returns mix in the far side, 0.4 mm behind on average,
    and the fit was accepted 0.33 mm (mean) off. The ray fit also asks the part, at the pose
    it has found, where each neighbour's ray ends, and leaves those pixels out."""
    from cad.scene import load_scene, write_scene

    scene = load_scene(write_scene(tmp_path / "s", part="bracket", C=C_GUSSET, n_frames=5,
                                   seed=12020))
    part = PartModel.load(scene.model_path)
    wide = {"filters": {"roi": {"margin_m": 0.22}}, "gates": {"max_translation_mm": 220.0}}
    result = run_alignment(part, scene.frames, scene.T_base_camera,
                           PipelineConfig.model_validate(wide))
    err = vertex_errors(part.vertices, C_GUSSET, result.correction)
    assert result.accepted, result.reasons
    assert err.mean() < 0.3e-3 and err.max() < 1e-3, (err.mean(), err.max())


"""End-to-end pose pipeline on a simulated scene (cad.scene) and on real Kinect data."""

from __future__ import annotations

import json
import math

import numpy as np
import open3d as o3d
import pytest

from tests.weldcorr.registration.synthetic import vertex_errors
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.errors import InputError
from weldcorr.frames import read_frame
from weldcorr.kuka import kuka_from_matrix, matrix_from_kuka
from weldcorr.pipeline import AlignmentResult, PartModel, run_alignment

STAGES = ("median", "edges", "model", "to_base", "plane", "mean", "voxel", "outliers", "mls",
          "registration", "gates", "total")


def vertex_errors_mm(part: PartModel, C_est: np.ndarray, C_true: np.ndarray) -> np.ndarray:
    return vertex_errors(part.vertices, C_true, C_est) * 1e3


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from cad.scene import displacement, load_scene, write_scene

    C = displacement(0.03, -0.02, 0.0, math.radians(8.0), (0.8, 0.0, 0.0))
    path = write_scene(tmp_path_factory.mktemp("scene") / "s", part="bracket", C=C,
                       n_frames=5, seed=5, noise="kinect_v2")
    return load_scene(path)


@pytest.fixture(scope="module")
def aligned(scene):
    part = PartModel.load(scene.model_path)
    stages: list[str] = []
    result = run_alignment(part, scene.frames, scene.T_base_camera, PipelineConfig(),
                           progress=stages.append)
    return part, result, stages


def test_synthetic_scene_is_found_accurately(scene, aligned):
    part, result, stages = aligned
    assert result.accepted, result.reasons
    err = vertex_errors_mm(part, result.correction, scene.C_true)
    assert err.mean() < 1.0 and err.max() < 2.0  # smoke; the 0.3 mm target lives in bench/
    assert result.kuka == kuka_from_matrix(result.correction)
    assert result.fitness > 0.7 and 0 < result.rmse_m < 0.003
    assert len(result.constraint) == 6
    assert set(STAGES) <= set(result.timings_ms)
    assert stages[:3] == ["median", "edges", "to_base"]  # observe, then sample, align, judge
    assert stages.index("clusters" if "clusters" in stages else "mls") < stages.index("model")
    assert stages[-3:] == ["model", "registration", "gates"]


def test_to_json_is_the_align_contract(aligned):
    _, result, _ = aligned
    data = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert set(data) == {"accepted", "reasons", "correction", "quality", "timings_ms"}
    assert data["accepted"] is True and data["reasons"] == []
    assert set(data["correction"]) == {"matrix", "kuka"}
    np.testing.assert_allclose(data["correction"]["matrix"], result.correction)
    assert set(data["correction"]["kuka"]) == set("xyzabc")
    np.testing.assert_allclose(
        matrix_from_kuka(*(data["correction"]["kuka"][k] for k in "xyzabc")),
        result.correction, atol=1e-9)
    assert set(data["quality"]) == {"fitness", "rmse_mm", "constraint", "free_space", "peak",
                                    "uncertainty"}
    assert data["quality"]["rmse_mm"] == pytest.approx(result.rmse_m * 1e3)
    assert 0.0 <= data["quality"]["free_space"] < 0.05  # checked: organized, calibrated, mesh
    peak = data["quality"]["peak"]  # every probe along the weakest directions lowers fitness
    assert set(peak) == {"gain", "step_mm", "direction", "hidden", "probed",
                         "significance"} and peak["gain"] < 0.0
    assert isinstance(peak["hidden"], int) and peak["hidden"] >= 0
    assert peak["probed"] > 0 and peak["significance"] >= 2.0  # every probe's drop significant
    assert abs(peak["step_mm"]) in (4.0, 8.0)
    u = data["quality"]["uncertainty"]  # from the fit along the camera's rays
    assert set(u) == {"rotation_deg", "vertex_rms_mm", "vertex_max_mm"}
    assert 0.0 < u["vertex_rms_mm"] <= u["vertex_max_mm"] < 0.2 and 0.0 < u["rotation_deg"] < 0.08
    assert all(isinstance(v, float) for v in data["timings_ms"].values())


def test_model_samples_cached_per_calibration(scene):
    part = PartModel.load(scene.model_path)
    cfg = PipelineConfig().model
    a = part.samples(cfg, scene.T_base_camera)
    assert part.samples(cfg, scene.T_base_camera) is a
    moved = scene.T_base_camera.copy()
    moved[0, 3] += 0.05
    b = part.samples(cfg, moved)
    assert b is not a and len(b[0]) == cfg.samples
    whole = part.samples(cfg, None)  # no calibration: the whole surface
    assert np.ptp(whole[0][:, 2]) > np.ptp(a[0][:, 2]) * 0.9


def test_missing_part_is_rejected_with_reasons(tmp_path):
    from cad.scene import load_scene, write_scene

    sc = load_scene(write_scene(tmp_path / "m", part="bracket", n_frames=2, seed=3,
                                noise="kinect_v2", missing_part=True, distractors=0,
                                clamp=False))
    result = run_alignment(PartModel.load(sc.model_path), sc.frames, sc.T_base_camera)
    assert not result.accepted and result.reasons
    data = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert data["accepted"] is False and data["reasons"]


def test_empty_scene_after_filters_is_rejected_without_registration():
    part = PartModel(path=None, units="m", cloud=np.random.default_rng(0).uniform(0, 0.1, (500, 3)))
    far = np.full((200, 3), 5.0) + np.random.default_rng(1).normal(size=(200, 3)) * 0.01
    result = run_alignment(part, [far], None)
    assert not result.accepted
    assert "points after filtering" in result.reasons[0].message
    assert result.reasons[0].code == "part_missing"
    assert "registration" not in result.timings_ms
    assert result.to_json()["correction"] == {"matrix": None, "kuka": None}
    assert isinstance(result, AlignmentResult)


def test_calibration_that_puts_the_part_out_of_view_is_refused_not_an_error(scene):
    """Organized frames with a wrong calibration (identity: the camera at the base origin)
    leave no pixel in the part's region: the ray step gets no pixel and the result is a
    refusal with its reason (before the fix, a reshape of zero neighbours raised)."""
    part = PartModel.load(scene.model_path)
    result = run_alignment(part, scene.frames[:2], np.eye(4))
    assert not result.accepted
    assert "points after filtering" in result.reasons[0].message
    assert result.reasons[0].code == "part_missing"
    assert result.to_json()["correction"] == {"matrix": None, "kuka": None}


@pytest.mark.parametrize(("name", "content", "words"), [
    ("m.stl", "solid x\nendsolid x\n", "model"),
    ("m.step", "ISO-10303", "not a readable STEP file"),
    ("m.dwg", "AC1032", "unsupported format"),
    ("m.npy", None, "has 3 points"),
])
def test_bad_models(tmp_path, name, content, words):
    path = tmp_path / name
    if content is None:
        np.save(path, np.eye(3))
    else:
        path.write_text(content)
    with pytest.raises(InputError) as exc:
        PartModel.load(path)
    assert words in str(exc.value)


def test_point_cloud_model_with_wrong_units_is_refused(real_data):
    with pytest.raises(InputError, match="model-units"):
        PartModel.load(real_data / "pcl_correspondence_grouping" / "milk.pcd", units="mm")


def test_real_kinect_milk_carton_from_displaced_pose(real_data, tmp_path):
    """milk.pcd is an untransformed crop of the scene: the truth is the identity."""
    folder = real_data / "pcl_correspondence_grouping"
    milk = np.asarray(o3d.io.read_point_cloud(str(folder / "milk.pcd")).points)
    c = milk.mean(axis=0)
    D = matrix_from_kuka(15, -10, 8, 6, -3, 2)  # displaced about the carton's centre
    D[:3, 3] += c - D[:3, :3] @ c
    np.save(tmp_path / "milk_displaced.npy", milk @ D[:3, :3].T + D[:3, 3])
    part = PartModel.load(tmp_path / "milk_displaced.npy", units="m")
    frame = read_frame(folder / "milk_cartoon_all_small_clorox.pcd")
    # camera frame as base: the carpet is not horizontal here, so the plane stage finds no
    # support; a tighter ROI keeps the dense Kinect v1 crop small
    cfg = PipelineConfig.model_validate({"filters": {"roi": {"margin_m": 0.06}}})
    result = run_alignment(part, [frame], None, cfg)
    assert result.accepted, result.reasons
    err = vertex_errors_mm(part, result.correction, np.linalg.inv(D))
    assert err.mean() < 0.3 and err.max() < 1.0


def test_ply_point_cloud_and_ply_mesh_models(tmp_path, real_data):
    pts = np.random.default_rng(0).uniform(0, 100, (500, 3))  # mm
    o3d.io.write_point_cloud(str(tmp_path / "scan.ply"),
                             o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)))
    scan = PartModel.load(tmp_path / "scan.ply", units="mm")
    assert scan.mesh is None and scan.cloud.shape == (500, 3)
    np.testing.assert_allclose(scan.bounds()[1], pts.max(axis=0) / 1000, rtol=1e-6)
    pn = scan.samples(PipelineConfig().model, None)
    assert pn[0].shape == pn[1].shape and np.allclose(np.linalg.norm(pn[1], axis=1), 1)
    mesh = PartModel.load(real_data / "opencv_surface_matching" / "parasaurolophus_6700.ply")
    assert mesh.mesh is not None and len(mesh.mesh.faces) == 9140


def test_edge_filter_runs_on_calibrated_organized_frames_only(scene, aligned):
    part, result, _ = aligned
    off = PipelineConfig.model_validate({"filters": {"edges": {"enabled": False}}})
    plain = run_alignment(part, scene.frames, scene.T_base_camera, off)
    assert "edges" not in plain.timings_ms and "edges" in result.timings_ms
    assert len(plain.scene_points) > len(result.scene_points)  # some flying pixels went
    err = vertex_errors_mm(part, plain.correction, scene.C_true)
    assert plain.accepted and err.max() < 2.0
    T = np.asarray(scene.T_base_camera)  # frames already in the base frame: no camera origin
    base = [(f.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]).reshape(f.shape) for f in scene.frames]
    stages: list[str] = []
    run_alignment(part, base, None, PipelineConfig(), progress=stages.append)
    assert "edges" not in stages and stages[0] == "median"


def test_ray_refinement_inputs_can_be_chosen(scene, aligned):
    """The ray step fits the mean of consistent frames by default; ``frames.measured`` "median"
    fits the filtered points instead, and ``ray_refine`` off skips the step (and the mean)."""
    part, default, _ = aligned
    median = run_alignment(part, scene.frames, scene.T_base_camera,
                           PipelineConfig.model_validate({"frames": {"measured": "median"}}))
    off = run_alignment(part, scene.frames, scene.T_base_camera,
                        PipelineConfig.model_validate(
                            {"registration": {"rays": {"enabled": False}}}))
    assert "mean" in default.timings_ms and "mean" not in median.timings_ms
    assert "mean" not in off.timings_ms
    assert not np.array_equal(default.correction, median.correction)
    assert not np.array_equal(default.correction, off.correction)
    for result in (median, off):
        assert result.accepted, result.reasons
        assert vertex_errors_mm(part, result.correction, scene.C_true).max() < 2.0


def test_pixels_with_fewer_returns_can_join_only_the_ray_step(scene, aligned):
    """With ``frames.ray_min_frames`` 1 (the default), pixels with 1-2 of 5 returns (grazing
    faces) stay out of the median cloud every other stage uses, but the ray step fits them,
    weighed by their returns: against 3 (only the pixels of that cloud), the same filtered
    cloud, more information (a smaller uncertainty), and still an accurate fit."""
    part, sparse, _ = aligned
    assert PipelineConfig().frames.ray_min_frames == 1
    dense = run_alignment(part, scene.frames, scene.T_base_camera,
                          PipelineConfig.model_validate({"frames": {"ray_min_frames": 3}}))
    np.testing.assert_array_equal(dense.scene_points, sparse.scene_points)
    assert sparse.uncertainty.vertex_rms_mm < dense.uncertainty.vertex_rms_mm
    assert not np.array_equal(dense.correction, sparse.correction)
    for result in (dense, sparse):
        assert result.accepted, result.reasons
        assert vertex_errors_mm(part, result.correction, scene.C_true).max() < 2.0


def test_a_correction_held_more_loosely_than_the_limit_is_refused(scene, aligned):
    part, result, _ = aligned
    u = result.uncertainty
    cfg = PipelineConfig.model_validate({
        "gates": {"max_uncertainty_mm": u.vertex_rms_mm * 0.9},  # just below what the data give
        "registration": {"global_init": {"mode": "never"}}})
    strict = run_alignment(part, scene.frames, scene.T_base_camera, cfg)
    assert not strict.accepted
    assert [r.code for r in strict.reasons] == ["uncertain"]
    assert [r.message for r in strict.reasons] == [
        f"uncertain: the measured points hold the part only to {u.vertex_rms_mm:.3f} mm RMS over "
        f"the part (max {u.vertex_rms_mm * 0.9:g} mm), one standard deviation"]
    np.testing.assert_allclose(strict.correction, result.correction, atol=1e-12)

"""cad.scene: displacements, the scene folder contract, ground truth, hard-scene options."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from cad.camera import (
    CAMERA_MODEL,
    WORK_AREA_CENTER_M,
    Intrinsics,
    NoiseModel,
    default_camera_pose,
)
from cad.errors import SceneError
from cad.mesh import load_mesh
from cad.parts import sample_part_path
from cad.scene import displacement, load_scene, random_displacement, write_scene

SMALL = Intrinsics(256, 212, 182.75, 182.75, 127.5, 105.5, 0.5, 4.5)  # half-size Kinect v2


def _dist(mesh: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    """Unsigned distance (m) of points to a mesh surface (Open3D, fast)."""
    import open3d as o3d

    from cad.raycast import raycasting_scene

    q = o3d.core.Tensor(np.asarray(pts, dtype=np.float32))
    return raycasting_scene([mesh]).compute_distance(q).numpy().astype(np.float64)


def _above(scene, z: float = 0.003) -> np.ndarray:
    pts = _base_points(scene)
    return pts[pts[:, 2] > z]


def _base_points(scene, i=0) -> np.ndarray:
    pts = scene.frames[i].reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)].astype(np.float64)
    return pts @ scene.T_base_camera[:3, :3].T + scene.T_base_camera[:3, 3]


def test_random_displacement_bounds_and_form():
    rng = np.random.default_rng(0)
    centre = np.asarray(WORK_AREA_CENTER_M)
    shifts, yaws = [], []
    for _ in range(200):
        C = random_displacement(rng, 0.05, math.radians(15))
        R = C[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(R[2], [0, 0, 1], atol=1e-12)  # about the vertical only
        moved = C[:3, :3] @ centre + C[:3, 3] - centre  # motion of the rotation centre
        shifts.append(moved)
        yaws.append(math.atan2(R[1, 0], R[0, 0]))
    shifts, yaws = np.array(shifts), np.degrees(yaws)
    assert np.all(np.abs(shifts[:, :2]) <= 0.05) and np.all(np.abs(shifts[:, 2]) <= 0.002)
    assert np.all(np.abs(yaws) <= 15.0)
    assert np.max(np.abs(shifts[:, :2])) > 0.045 and np.max(np.abs(yaws)) > 14.0  # uses range
    a = random_displacement(np.random.default_rng(5), 0.1, 0.5)
    np.testing.assert_array_equal(a, random_displacement(np.random.default_rng(5), 0.1, 0.5))


def test_displacement_rotates_about_the_given_centre():
    C = displacement(0.01, -0.02, 0.0, math.radians(30), (0.8, 0.1, 0.0))
    np.testing.assert_allclose(C[:3, :3] @ [0.8, 0.1, 0.0] + C[:3, 3], [0.81, 0.08, 0.0])


def test_scene_folder_layout_and_ground_truth(tmp_path):
    C = displacement(0.03, -0.02, 0.0, math.radians(10))
    out = write_scene(tmp_path / "s", part="bracket", C=C, n_frames=2, seed=3,
                      noise=NoiseModel.clean(), intrinsics=SMALL, distractors=0, clamp=False)
    names = sorted(p.name for p in out.iterdir())
    assert names == ["calibration.json", "frame_000.npy", "frame_001.npy",
                     "ground_truth.json", "model.stl", "scene.json"]
    meta = json.loads((out / "scene.json").read_text())
    assert meta["part"] == "bracket" and meta["model"] == "model.stl" and meta["units"] == "mm"
    assert meta["frames"] == ["frame_000.npy", "frame_001.npy"] and meta["seed"] == 3
    assert meta["camera_model"] == CAMERA_MODEL
    calib = json.loads((out / "calibration.json").read_text())["matrix"]
    np.testing.assert_allclose(calib, default_camera_pose())
    assert (out / "model.stl").read_bytes() == sample_part_path("bracket").read_bytes()

    scene = load_scene(out)
    np.testing.assert_allclose(scene.C_true, C)
    assert scene.part == "bracket" and scene.model_path == out / "model.stl"
    frame = scene.frames[0]
    assert frame.shape == (SMALL.height, SMALL.width, 3) and frame.dtype == np.float32
    # the part's points lie on C · nominal, not on the nominal model
    pts = _base_points(scene)
    part_pts = pts[pts[:, 2] > 0.002]
    assert len(part_pts) > 300
    nominal = load_mesh(scene.model_path)
    measured = nominal.copy().apply_transform(C)
    d_measured = _dist(measured, part_pts)
    d_nominal = _dist(nominal, part_pts)
    assert np.max(d_measured) < 1e-4
    assert np.median(d_nominal) > 2e-3
    low = pts[pts[:, 2] <= 0.002]  # the table top, its edges, the floor, or the part
    off_part = _dist(measured, low) > 1e-4
    assert np.all(low[off_part, 2] < 1e-5)
    low = low[:, 2]
    assert np.mean(np.abs(low) < 1e-5) > 0.3 and np.mean(np.abs(low + 0.8) < 1e-5) > 0.05


def test_frames_have_independent_noise(tmp_path):
    scene = load_scene(write_scene(tmp_path / "s", part="tframe", n_frames=2, seed=1,
                                   intrinsics=SMALL))
    a, b = scene.frames[0][..., 2], scene.frames[1][..., 2]
    both = np.isfinite(a) & np.isfinite(b)
    diff = (a - b)[both]
    assert np.median(np.abs(diff)) > 2e-4  # noisy, differently
    assert np.median(np.abs(diff)) < 5e-3  # but the same scene
    same = load_scene(write_scene(tmp_path / "t", part="tframe", n_frames=2, seed=1,
                                  intrinsics=SMALL))
    np.testing.assert_array_equal(same.frames[1], scene.frames[1])


def _part_points(scene, C=None) -> np.ndarray:
    """Scene points (base) within 3 mm of where the named part is."""
    mesh = load_mesh(scene.model_path).apply_transform(scene.C_true if C is None else C)
    pts = _above(scene)
    return pts[_dist(mesh, pts) < 0.003]


def test_missing_swapped_and_occluded_parts(tmp_path):
    kw = dict(part="bracket", n_frames=1, seed=2, noise="clean", intrinsics=SMALL,
              distractors=0, clamp=False)
    full = load_scene(write_scene(tmp_path / "full", **kw))
    missing = load_scene(write_scene(tmp_path / "missing", missing_part=True, **kw))
    swapped = load_scene(write_scene(tmp_path / "swap", swap_part="pipe", **kw))
    half = load_scene(write_scene(tmp_path / "half", occlusion=0.5, **kw))
    n_full = len(_part_points(full))
    assert n_full > 300
    assert len(_above(missing)) == 0
    assert missing.meta["missing_part"] and missing.meta["rendered_part"] is None
    assert len(_part_points(swapped)) < 0.5 * n_full
    assert swapped.meta["rendered_part"] == "pipe" and swapped.part == "bracket"
    assert 0.25 * n_full < len(_part_points(half)) < 0.75 * n_full
    np.testing.assert_allclose(half.C_true, np.eye(4))


def test_clutter_clamp_touches_part(tmp_path):
    C = displacement(-0.02, 0.01, 0.0, math.radians(-8))
    kw = dict(part="pipe", C=C, n_frames=1, seed=4, noise="clean", intrinsics=SMALL)
    bare = load_scene(write_scene(tmp_path / "bare", distractors=0, clamp=False, **kw))
    busy = load_scene(write_scene(tmp_path / "busy", distractors=3, clamp=True, **kw))
    above = [len(_above(s)) for s in (bare, busy)]
    assert above[1] > above[0] + 100  # clamp and distractors add points above the table
    # something other than the part reaches down to the part's top: the clamp pad
    part = load_mesh(sample_part_path("pipe")).apply_transform(C)
    pts = _base_points(busy)
    pts = pts[pts[:, 2] > part.bounds[1][2] + 0.001]
    near_top = pts[pts[:, 2] < part.bounds[1][2] + 0.02]
    d = _dist(part, near_top) if len(near_top) else np.array([1.0])
    assert np.min(d) < 0.02
    assert busy.meta["clamp"] and busy.meta["distractors"] == 3


def test_write_scene_from_a_model_file_in_other_units(tmp_path):
    mesh = load_mesh(sample_part_path("tframe"))
    path = tmp_path / "tframe_m.obj"
    mesh.export(path)  # metres, OBJ
    out = write_scene(tmp_path / "s", part=path, units="m", n_frames=1, intrinsics=SMALL)
    scene = load_scene(out)
    assert scene.part == "tframe_m"
    again = load_mesh(scene.model_path, "mm")  # model.stl is always mm
    np.testing.assert_allclose(again.bounds, mesh.bounds, atol=1e-6)


@pytest.mark.parametrize("kw,msg", [
    ({"n_frames": 0}, "n_frames"), ({"occlusion": 1.0}, "occlusion"),
    ({"swap_part": "nope"}, "swap part"), ({"part": "nope"}, "unknown sample part"),
    ({"noise": "fancy"}, "unknown noise preset"), ({"C": np.ones((4, 4))}, "rigid"),
    ({"camera_model": 0}, "camera_model"),
])
def test_write_scene_bad_input(tmp_path, kw, msg):
    with pytest.raises(ValueError, match=msg):
        write_scene(tmp_path / "s", **{"part": "bracket", **kw})
    assert not (tmp_path / "s").exists()  # nothing half written


def test_load_scene_errors(tmp_path):
    with pytest.raises(SceneError, match="no such directory"):
        load_scene(tmp_path / "nope")
    out = write_scene(tmp_path / "s", part="bracket", n_frames=1, intrinsics=SMALL)
    (out / "frame_000.npy").unlink()
    with pytest.raises(SceneError, match="missing frame frame_000.npy"):
        load_scene(out)
    np.save(out / "frame_000.npy", np.zeros((4, 4)))
    with pytest.raises(SceneError, match=r"expected \(H, W, 3\)"):
        load_scene(out)
    np.save(out / "frame_000.npy", np.zeros((4, 4, 3), np.float32))
    (out / "ground_truth.json").write_text('{"matrix": [[1, 0], [0, 1]]}')
    with pytest.raises(SceneError, match="ground_truth.json.*4x4"):
        load_scene(out)
    (out / "ground_truth.json").write_text("not json")
    with pytest.raises(SceneError, match="not valid JSON"):
        load_scene(out)
    (out / "ground_truth.json").unlink()
    with pytest.raises(SceneError, match="missing ground_truth.json"):
        load_scene(out)


@pytest.mark.parametrize("opts", [{}, {"occlusion": 0.5}, {"swap_part": "tframe"}])
def test_scene_meshes_rebuild_what_was_rendered(tmp_path, opts):
    """A clean frame rendered again from the rebuilt meshes is the scene's frame, pixel for
    pixel (same clamp, distractors and occluder from the scene's seed)."""
    from cad.camera import DepthCamera
    from cad.scene import scene_meshes

    C = displacement(0.02, -0.01, 0.0, math.radians(12.0))
    folder = write_scene(tmp_path / "s", part="bracket", C=C, n_frames=1, seed=17,
                         noise="clean", intrinsics=SMALL, **opts)
    scene = load_scene(folder)
    part, others = scene_meshes(scene)
    if "swap_part" in opts:
        assert part is None  # the named part is not in the scene
    else:
        truth = load_mesh(sample_part_path("bracket"), "mm").apply_transform(C)
        np.testing.assert_allclose(part.vertices, truth.vertices, atol=1e-9)
    frame = DepthCamera(SMALL).render(([] if part is None else [part]) + others,
                                      scene.T_base_camera)
    np.testing.assert_array_equal(np.isnan(frame), np.isnan(scene.frames[0]))
    np.testing.assert_allclose(frame, scene.frames[0], atol=1e-6, equal_nan=True)
    moved = scene_meshes(load_scene(write_scene(tmp_path / "t", part="bracket", C=C, n_frames=1,
                                                seed=18, noise="clean", intrinsics=SMALL,
                                                **opts)))[1]
    assert not all(np.array_equal(a.vertices, b.vertices) for a, b in zip(others, moved,
                                                                          strict=True))

"""cad.camera: intrinsics, exact depth of known geometry, and the noise model's statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from cad.camera import (
    DEFAULT_CAMERA_DISTANCE_M,
    WORK_AREA_CENTER_M,
    DepthCamera,
    Intrinsics,
    NoiseModel,
    default_camera_pose,
    look_at,
)


def _plane(size: float = 6.0, z: float = 0.0) -> trimesh.Trimesh:
    plane = trimesh.creation.box(extents=(size, size, 0.01))
    plane.apply_translation((0.0, 0.0, z - 0.005))
    return plane


def _camera_above(height: float, tilt_deg: float = 0.0) -> np.ndarray:
    """Camera at (0, 0, height) looking at the origin, tilted about y by tilt_deg."""
    t = math.radians(tilt_deg)
    eye = np.array([-height * math.tan(t), 0.0, height]) if tilt_deg else np.array([0, 0, height])
    return look_at(eye, np.zeros(3))


def _ranges(frame: np.ndarray) -> np.ndarray:
    return np.linalg.norm(frame.reshape(-1, 3), axis=1)


def test_kinect_v2_intrinsics():
    K = Intrinsics.kinect_v2()
    assert (K.width, K.height, K.fx, K.fy) == (512, 424, 365.5, 365.5)
    assert abs(K.cx - 256) <= 1 and abs(K.cy - 212) <= 1
    assert (K.min_range_m, K.max_range_m) == (0.5, 4.5)
    with pytest.raises(ValueError):
        Intrinsics(0, 10, 1.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        Intrinsics(10, 10, 1.0, 1.0, 0.0, 0.0, 2.0, 1.0)


def test_plane_at_known_distance_is_exact(small_intrinsics):
    K = small_intrinsics
    frame = DepthCamera(K, NoiseModel.clean()).render([_plane()], _camera_above(1.25))
    assert frame.shape == (K.height, K.width, 3) and frame.dtype == np.float32
    assert np.all(np.isfinite(frame))
    np.testing.assert_allclose(frame[..., 2], 1.25, atol=1e-6)
    v, u = np.mgrid[0:K.height, 0:K.width]
    np.testing.assert_allclose(frame[..., 0], (u - K.cx) / K.fx * 1.25, atol=1e-6)
    np.testing.assert_allclose(frame[..., 1], (v - K.cy) / K.fy * 1.25, atol=1e-6)


def test_camera_frame_and_base_frame_agree(box_m, down_camera, small_intrinsics):
    frame = DepthCamera(small_intrinsics).render([box_m, _plane()], down_camera)
    pts = frame.reshape(-1, 3)
    base = pts @ down_camera[:3, :3].T + down_camera[:3, 3]
    top = np.abs(base[:, 2] - 0.05) < 1e-6
    assert top.sum() > 100  # the box top is seen at z = 0.05 m in the base frame
    assert np.all(np.abs(base[top, 0] - 0.8) <= 0.1 + 1e-6)
    assert np.all(np.abs(base[top, 1]) <= 0.05 + 1e-6)
    assert np.all((np.abs(base[:, 2]) < 1e-6) | top)  # everything else is the floor at z = 0


def test_out_of_range_is_nan(small_intrinsics):
    cam = DepthCamera(small_intrinsics, NoiseModel.clean())
    assert np.all(np.isnan(cam.render([_plane(40.0)], _camera_above(5.0))))
    assert np.all(np.isnan(cam.render([_plane()], _camera_above(0.3))))
    assert np.all(np.isnan(cam.render([_plane()], look_at(np.array([0, 0, 1.0]),
                                                          np.array([0, 0, 2.0])))))


def _residuals(noise: NoiseModel, height: float, tilt_deg: float = 0.0, frames: int = 1,
               K: Intrinsics | None = None):
    """Range residuals (frames, pixels) against the clean render, and the clean ranges."""
    K = K or Intrinsics.kinect_v2()
    T = _camera_above(height, tilt_deg)
    clean = _ranges(DepthCamera(K, NoiseModel.clean()).render([_plane()], T))
    cam = DepthCamera(K, noise)
    res = np.stack([_ranges(cam.render([_plane()], T, np.random.default_rng(s))) - clean
                    for s in range(frames)])
    return res, clean, T


def _sigma_only(**kw) -> NoiseModel:
    k = NoiseModel.kinect_v2()
    return NoiseModel(sigma_c0_mm=k.sigma_c0_mm, sigma_c1_mm=k.sigma_c1_mm,
                      sigma_c2_mm=k.sigma_c2_mm, sigma_angle_mm=k.sigma_angle_mm, **kw)


def _incidence(T: np.ndarray, K: Intrinsics) -> np.ndarray:
    rays = K.pixel_rays() @ T[:3, :3].T
    return np.arccos(np.abs(rays[:, 2]))  # plane normal is +z


@pytest.mark.parametrize("height", [1.0, 3.0])
def test_depth_noise_matches_model_with_distance(height):
    noise = _sigma_only()
    K = Intrinsics.kinect_v2()
    res, clean, T = _residuals(noise, height, K=K)
    z = clean * K.pixel_rays()[:, 2]
    sigma = noise.sigma_m(z, _incidence(T, K))
    normalized = res[0] / sigma
    assert abs(normalized.mean()) < 0.01
    assert abs(normalized.std() - 1.0) < 0.01
    # the configured magnitudes: about 1.3 mm at 1 m and 2.7 mm at 3 m on axis
    expected_mm = 1.5 - 0.5 * height + 0.3 * height**2
    centre = _incidence(T, K) < math.radians(5)
    assert abs(res[0, centre].std() * 1e3 - expected_mm) < 0.05 * expected_mm


def test_depth_noise_grows_with_incidence_angle():
    noise = _sigma_only()
    flat, _, _ = _residuals(noise, 1.0, 0.0)
    tilted, clean, T = _residuals(noise, 1.0, 60.0)
    K = Intrinsics.kinect_v2()
    inc = _incidence(T, K)
    z = clean * K.pixel_rays()[:, 2]
    near60 = np.abs(inc - math.radians(60)) < math.radians(2)
    expected = noise.sigma_m(z[near60], inc[near60])
    assert abs(tilted[0, near60].std() / np.sqrt(np.mean(expected**2)) - 1.0) < 0.05
    assert tilted[0, near60].std() > 1.2 * flat[0].std()


def test_grazing_dropouts_follow_the_ramp():
    noise = NoiseModel(grazing_start_deg=60.0, grazing_full_deg=80.0)
    K = Intrinsics.kinect_v2()
    T = _camera_above(1.0, 70.0)
    frame = DepthCamera(K, noise).render([_plane()], T, np.random.default_rng(1))
    missing = np.isnan(frame.reshape(-1, 3)[:, 2])
    clean = DepthCamera(K).render([_plane()], T).reshape(-1, 3)
    hit = np.isfinite(clean[:, 2])
    p = noise.dropout_probability(_incidence(T, K))[hit]
    assert 0.2 < p.mean() < 0.8  # the test sees a real mix
    assert abs(missing[hit].mean() - p.mean()) < 0.01
    steep = _incidence(T, K)[hit] > math.radians(80)
    assert missing[hit][steep].all()


def test_random_dropouts_and_gross_outliers():
    noise = _sigma_only(dropout_rate=0.02, outlier_fraction=0.01, outlier_range_m=0.3)
    res, clean, T = _residuals(noise, 1.0)
    r = res[0]
    missing = np.isnan(r)
    assert abs(missing.mean() - 0.02) < 0.003
    big = np.abs(r[~missing]) > 0.015  # beyond 10 sigma
    expected = 0.01 * (1 - 0.015 / 0.3)
    assert abs(big.mean() - expected) < 0.0015


def test_flying_pixels_at_depth_edges(small_intrinsics):
    K = small_intrinsics
    block = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
    block.apply_translation((0.0, 0.0, 0.15))  # top 0.3 m above the floor
    T = _camera_above(1.2)
    meshes = [block, _plane()]
    clean = DepthCamera(K).render(meshes, T)[..., 2]
    fly = DepthCamera(K, NoiseModel(flying_pixel_prob=1.0, edge_threshold_m=0.05))
    z = fly.render(meshes, T, np.random.default_rng(0))[..., 2]
    between = (z > 0.9 + 0.01) & (z < 1.2 - 0.01)  # neither on the block top nor the floor
    assert between.sum() > 20
    # only next to the block's outline
    edge = np.zeros_like(clean, dtype=bool)
    jump = np.abs(np.diff(clean, axis=0)) > 0.05
    edge[:-1] |= jump
    edge[1:] |= jump
    jump = np.abs(np.diff(clean, axis=1)) > 0.05
    edge[:, :-1] |= jump
    edge[:, 1:] |= jump
    assert np.all(edge[between])
    none = DepthCamera(K, NoiseModel(flying_pixel_prob=0.0)).render(meshes, T)[..., 2]
    assert not np.any((none > 0.91) & (none < 1.19))


def test_no_flying_pixels_on_one_face_seen_at_grazing_incidence(small_intrinsics):
    """A face seen at 74-86 deg: far off, neighbouring ranges differ by more than the edge
    threshold, yet the neighbours lie on the same plane, so nothing is mixed there."""
    K = small_intrinsics
    slab = trimesh.creation.box(extents=(3.0, 1.0, 0.01))
    slab.apply_translation((0.0, 0.0, -0.005))
    T = look_at(np.array([-2.4, 0.0, 0.25]), np.array([0.0, 0.0, 0.0]))
    r = np.linalg.norm(DepthCamera(K).render([slab], T), axis=2)
    padded = np.pad(np.where(np.isfinite(r), r, -np.inf), 1, constant_values=-np.inf)
    far = np.maximum.reduce([padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2],
                             padded[1:-1, 2:]])
    finite_nb = np.isfinite(np.minimum.reduce([padded[:-2, 1:-1], padded[2:, 1:-1],
                                               padded[1:-1, :-2], padded[1:-1, 2:]]))
    inner = np.isfinite(r) & finite_nb  # every 4-neighbour on the slab too
    old_rule = inner & (far - r > 0.02)  # a neighbour farther by more than the threshold
    assert old_rule.sum() > 50
    fly = DepthCamera(K, NoiseModel(flying_pixel_prob=1.0, edge_threshold_m=0.02))
    mixed = np.linalg.norm(fly.render([slab], T, np.random.default_rng(0)), axis=2)
    assert np.array_equal(np.isfinite(mixed), np.isfinite(r))
    assert not np.any(np.abs(mixed - r)[inner] > 1e-4)


def test_flying_pixels_leave_every_other_draw_alone(small_intrinsics):
    """Camera model 2 draws flying pixels from their own stream: switched off, the frame differs
    only at the mixed pixels; camera model 1 (earlier scenes) shared the frame's stream."""
    K = small_intrinsics
    block = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
    block.apply_translation((0.0, 0.0, 0.15))
    meshes, T = [block, _plane()], _camera_above(1.2, tilt_deg=20.0)
    noise = NoiseModel.kinect_v2()
    on = DepthCamera(K, noise).render(meshes, T, np.random.default_rng(3))
    off = DepthCamera(K, NoiseModel(**{**noise.__dict__, "flying_pixel_prob": 0.0})).render(
        meshes, T, np.random.default_rng(3))
    same = np.all((on == off) | (np.isnan(on) & np.isnan(off)), axis=2)
    assert 0.0 < 1.0 - same.mean() < 0.05  # a few mixed pixels, all else bit for bit
    old_on = DepthCamera(K, noise, camera_model=1).render(meshes, T, np.random.default_rng(3))
    assert not np.array_equal(old_on, on, equal_nan=True)
    with pytest.raises(ValueError, match="camera_model"):
        DepthCamera(K, noise, camera_model=7)


def test_noise_is_independent_per_frame():
    res, _, _ = _residuals(_sigma_only(), 1.0, frames=2)
    corr = np.corrcoef(res[0], res[1])[0, 1]
    assert abs(corr) < 0.02
    again, _, _ = _residuals(_sigma_only(), 1.0, frames=1)
    np.testing.assert_array_equal(again[0], res[0])  # same seed, same frame


def test_depth_quantization(small_intrinsics):
    noise = _sigma_only(depth_quantization_m=0.001)
    z = DepthCamera(small_intrinsics, noise).render([_plane()], _camera_above(1.0),
                                                    np.random.default_rng(0))[..., 2]
    mm = z.astype(np.float64) * 1e3
    np.testing.assert_allclose(mm, np.round(mm), atol=1e-3)
    assert len(np.unique(np.round(mm))) > 3


def test_presets():
    clean, kin = NoiseModel.clean(), NoiseModel.kinect_v2()
    assert clean.sigma_m(np.array([1.0]), np.array([0.0]))[0] == 0.0
    s1 = kin.sigma_m(np.array([1.0]), np.array([0.0]))[0]
    assert 1.0e-3 <= s1 <= 1.5e-3
    assert kin.sigma_m(np.array([3.0]), np.array([0.0]))[0] > 2 * s1
    assert kin.sigma_m(np.array([1.0]), np.array([math.radians(70)]))[0] > 1.5 * s1
    assert NoiseModel.named("kinect_v2") == kin
    with pytest.raises(ValueError, match="unknown noise preset"):
        NoiseModel.named("lidar")


def test_default_camera_pose_looks_at_the_work_area():
    T = default_camera_pose()
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(R), 1.0)
    assert T[2, 3] > 0.5 and R[2, 2] < -0.5  # above the table, looking down
    K = Intrinsics.kinect_v2()
    centre = np.asarray(WORK_AREA_CENTER_M) - T[:3, 3]
    u, v, inside = K.project((centre @ R)[None, :])
    assert inside[0] and abs(u[0] - K.cx) < 40 and abs(v[0] - K.cy) < 40
    assert K.min_range_m < np.linalg.norm(centre) < 2.0
    assert math.isclose(np.linalg.norm(centre + (0, 0, 0.05)), DEFAULT_CAMERA_DISTANCE_M)  # target


@pytest.mark.parametrize("part", ["bracket", "tframe"])
def test_default_camera_sees_the_whole_150_mm_work_area(part):
    """Of 500 poses drawn like the ±150 mm / ±45 deg benchmark sets, the part lies whole in the
    image and beyond the Kinect v2's minimum range in at least 99 % (the default distance is
    about as close as that allows: at 0.65 m one bracket pose in ten fails it)."""
    from cad.mesh import load_mesh
    from cad.parts import sample_part_path
    from cad.scene import random_displacement

    K, T = Intrinsics.kinect_v2(), default_camera_pose()
    V = np.asarray(load_mesh(sample_part_path(part)).vertices)
    V = np.c_[V, np.ones(len(V))]
    rng = np.random.default_rng(5)
    seen = 0
    for _ in range(500):
        C = random_displacement(rng, 0.15, math.radians(45))
        P = (np.linalg.inv(T) @ C @ V.T)[:3].T
        _, _, inside = K.project(P)
        r = np.linalg.norm(P, axis=1)
        seen += bool(inside.all() and (r >= K.min_range_m).all() and (r <= K.max_range_m).all())
    assert seen >= 495, seen


def test_lateral_jitter_moves_rays_not_depth():
    K = Intrinsics.kinect_v2()
    sigma_px = 0.5
    frame = DepthCamera(K, NoiseModel(lateral_sigma_px=sigma_px)).render(
        [_plane()], _camera_above(1.0), np.random.default_rng(3))
    np.testing.assert_allclose(frame[..., 2], 1.0, atol=2e-6)  # still on the plane
    v, u = np.mgrid[0:K.height, 0:K.width]
    du = frame[..., 0] / frame[..., 2] * K.fx + K.cx - u  # where each ray really went (px)
    dv = frame[..., 1] / frame[..., 2] * K.fy + K.cy - v
    assert abs(du.std() - sigma_px) < 0.02 and abs(dv.std() - sigma_px) < 0.02
    assert abs(np.corrcoef(du.ravel(), dv.ravel())[0, 1]) < 0.02


def test_kinect_preset_frame_of_a_scene_is_plausible():
    from cad.mesh import load_mesh
    from cad.parts import sample_part_path
    from cad.scene_objects import table_meshes

    part = load_mesh(sample_part_path("tframe"))
    K = Intrinsics.kinect_v2()
    meshes = [*table_meshes(), part]
    T = default_camera_pose()
    clean = DepthCamera(K).render(meshes, T)
    noisy = DepthCamera(K, NoiseModel.kinect_v2()).render(meshes, T, np.random.default_rng(0))
    valid_clean = np.isfinite(clean[..., 2])
    valid = np.isfinite(noisy[..., 2])
    assert valid_clean.mean() > 0.75  # table and floor fill most of the view (rest: nothing)
    assert 0.9 * valid_clean.mean() < valid.mean() < valid_clean.mean()  # some dropouts
    err = np.abs(noisy[..., 2] - clean[..., 2])[valid & valid_clean]
    assert 0.5e-3 < np.median(err) < 2.5e-3  # ~1-2 mm at 1-1.5 m

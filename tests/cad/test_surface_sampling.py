"""cad.sampling: area-weighted sampling, even spacing, visible-surface sampling."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from cad.camera import DepthCamera, Intrinsics, NoiseModel, default_camera_pose, look_at
from cad.sampling import sample_surface, sample_visible, visible_mask


def _face_labels(normals: np.ndarray) -> np.ndarray:
    """Index 0..5 of the box face (+x, -x, +y, -y, +z, -z) each normal belongs to."""
    axis = np.argmax(np.abs(normals), axis=1)
    return axis * 2 + (normals[np.arange(len(normals)), axis] < 0)


def test_box_area_distribution(box_m):
    n = 20000
    pts, nrm = sample_surface(box_m, n, seed=3)
    assert pts.shape == (n, 3) and nrm.shape == (n, 3)
    a = {0: 0.1 * 0.05, 2: 0.2 * 0.05, 4: 0.2 * 0.1}  # area of the faces normal to x, y, z
    expected = np.array([a[0], a[0], a[2], a[2], a[4], a[4]]) / box_m.area
    counts = np.bincount(_face_labels(nrm), minlength=6) / n
    # binomial standard error at n = 20000 is below 0.0035 for every face
    np.testing.assert_allclose(counts, expected, atol=0.012)
    # uniform within the top face: quadrants hold a quarter each
    top = pts[_face_labels(nrm) == 4]
    quad = (top[:, 0] > 0.8).astype(int) * 2 + (top[:, 1] > 0.0)
    np.testing.assert_allclose(np.bincount(quad, minlength=4) / len(top), 0.25, atol=0.03)


def test_points_on_surface_with_unit_outward_normals(box_m):
    pts, nrm = sample_surface(box_m, 2000, seed=1)
    _, dist, _ = trimesh.proximity.closest_point(box_m, pts)
    assert np.max(dist) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-9)
    centre = box_m.bounds.mean(axis=0)
    assert np.all(np.einsum("ij,ij->i", pts - centre, nrm) > 0)  # outward


def test_seeded_and_reproducible(box_m):
    a, _ = sample_surface(box_m, 500, seed=7)
    b, _ = sample_surface(box_m, 500, seed=7)
    c, _ = sample_surface(box_m, 500, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    e1, _ = sample_surface(box_m, 500, seed=7, even=True)
    e2, _ = sample_surface(box_m, 500, seed=7, even=True)
    np.testing.assert_array_equal(e1, e2)


def test_even_spacing_has_no_clumps(box_m):
    n = 3000
    uni, _ = sample_surface(box_m, n, seed=0)
    even, nrm = sample_surface(box_m, n, seed=0, even=True)
    assert even.shape == (n, 3)
    d_uni = cKDTree(uni).query(uni, k=2)[0][:, 1]
    d_even = cKDTree(even).query(even, k=2)[0][:, 1]
    spacing = np.sqrt(box_m.area / n)
    # uniform sampling clumps (many near-duplicates); the even option keeps a minimum gap
    assert np.percentile(d_even, 5) > 2.0 * np.percentile(d_uni, 5)
    assert np.percentile(d_even, 5) > 0.3 * spacing
    _, dist, _ = trimesh.proximity.closest_point(box_m, even)
    assert np.max(dist) < 1e-9


def test_even_spacing_samples_a_thin_feature():
    # A 2 mm thin rib on a plate: uniform sampling's share follows area; even keeps it too.
    plate = trimesh.creation.box(extents=(0.3, 0.3, 0.01))
    rib = trimesh.creation.box(extents=(0.3, 0.002, 0.05))
    rib.apply_translation((0.0, 0.0, 0.03))
    mesh = trimesh.util.concatenate([plate, rib])
    pts, _ = sample_surface(mesh, 2000, seed=0, even=True)
    on_rib = np.abs(pts[:, 1]) <= 0.001 + 1e-9
    on_rib &= pts[:, 2] > 0.0051
    assert on_rib.sum() > 50


def test_visible_box_from_above_keeps_top_drops_bottom(box_m, down_camera):
    K = Intrinsics.kinect_v2()
    pts, nrm = sample_visible(box_m, down_camera, K, 3000, seed=0)
    assert len(pts) == 3000
    assert np.all(pts[:, 2] > 0.05 - 1e-9)  # only the top face (z = 0.05) is seen from above
    np.testing.assert_allclose(nrm, np.tile([0.0, 0.0, 1.0], (len(nrm), 1)), atol=1e-9)
    # the whole top is covered, not a patch of it
    assert np.ptp(pts[:, 0]) > 0.19 and np.ptp(pts[:, 1]) > 0.09


def test_visible_from_an_oblique_camera_sees_two_sides(box_m):
    eye = np.array([0.3, 0.0, 0.8])  # from -x and above
    T = look_at(eye, np.array([0.8, 0.0, 0.0]))
    pts, nrm = sample_visible(box_m, T, Intrinsics.kinect_v2(), 4000, seed=0)
    normals = {tuple(v) for v in np.round(nrm, 6).tolist()}
    assert normals == {(0.0, 0.0, 1.0), (-1.0, 0.0, 0.0)}
    assert np.all(np.einsum("ij,ij->i", nrm, eye - pts) > 0)  # facing the camera


def test_occluded_surface_is_dropped_and_margin_keeps_near_surface(down_camera):
    lower = trimesh.creation.box(extents=(0.3, 0.3, 0.01))
    lower.apply_translation((0.8, 0.0, 0.005))
    upper = trimesh.creation.box(extents=(0.1, 0.3, 0.01))  # covers the middle third
    upper.apply_translation((0.8, 0.0, 0.1))
    mesh = trimesh.util.concatenate([lower, upper])
    pts, _ = sample_visible(mesh, down_camera, Intrinsics.kinect_v2(), 4000, seed=0,
                            margin_m=0.005)
    low = pts[pts[:, 2] < 0.05]
    assert len(low) > 1000
    assert np.all(np.abs(low[:, 0] - 0.8) > 0.05 - 0.003)  # nothing under the upper plate
    # with a margin larger than the gap, the hidden plate counts as visible
    pts2, _ = sample_visible(mesh, down_camera, Intrinsics.kinect_v2(), 4000, seed=0,
                             margin_m=0.2)
    low2 = pts2[pts2[:, 2] < 0.05]
    assert np.any(np.abs(low2[:, 0] - 0.8) < 0.03)


def test_out_of_view_surface_is_not_visible(box_m):
    K = Intrinsics(64, 48, 40.0, 40.0, 31.5, 23.5, 0.5, 4.5)
    T = look_at(np.array([3.0, 0.0, 1.0]), np.array([3.0, 0.0, 0.0]))  # looks 2.2 m away
    pts, nrm = sample_visible(box_m, T, K, 100)
    assert pts.shape == (0, 3) and nrm.shape == (0, 3)


def test_visible_samples_agree_with_rendered_depth():
    from cad.mesh import load_mesh
    from cad.parts import sample_part_path

    mesh = load_mesh(sample_part_path("bracket"))
    T = default_camera_pose()
    K = Intrinsics.kinect_v2()
    pts, nrm = sample_visible(mesh, T, K, 3000, seed=0, margin_m=0.002)
    frame = DepthCamera(K, NoiseModel.clean()).render([mesh], T, np.random.default_rng(0))
    seen = frame.reshape(-1, 3)
    seen = seen[np.isfinite(seen).all(axis=1)] @ T[:3, :3].T + T[:3, 3]
    d, _ = cKDTree(seen).query(pts)
    view = T[:3, 3] - pts
    cos = np.einsum("ij,ij->i", nrm, view / np.linalg.norm(view, axis=1, keepdims=True))
    assert np.all(cos > np.cos(np.radians(80.0)) - 1e-9)  # nothing seen edge-on
    # every visible sample has rendered surface next to it (pixel footprint ~2-3 mm at 0.8 m,
    # stretched by 1/cos on oblique faces)
    assert np.max(d[cos > 0.5]) < 0.004
    assert np.percentile(d, 99) < 0.012
    # and hidden samples do not: the bottom face is never seen
    all_pts, all_nrm = sample_surface(mesh, 3000, seed=0)
    bottom = all_pts[all_nrm[:, 2] < -0.99]
    keep, _ = visible_mask(mesh, bottom, all_nrm[all_nrm[:, 2] < -0.99], T, K, 0.002)
    assert not keep.any()


def test_bad_n(box_m, down_camera):
    with pytest.raises(ValueError):
        sample_surface(box_m, 0)
    with pytest.raises(ValueError):
        sample_visible(box_m, down_camera, Intrinsics.kinect_v2(), -1)

"""Real scanned models from ../shared/data/real: loading (mm), sampling, visibility, camera."""

from __future__ import annotations

import logging

import numpy as np
import open3d as o3d
import pytest
import trimesh
from scipy.spatial import cKDTree

from cad.camera import DepthCamera, Intrinsics, NoiseModel, look_at
from cad.errors import MeshError
from cad.mesh import load_mesh
from cad.raycast import raycasting_scene
from cad.sampling import sample_surface, sample_visible

PARA = "opencv_surface_matching/parasaurolophus_6700.ply"
PARA_DENSE = "opencv_surface_matching/parasaurolophus_low_normals2.ply"


def _dist(mesh: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    q = o3d.core.Tensor(np.asarray(pts, dtype=np.float32))
    return raycasting_scene([mesh]).compute_distance(q).numpy().astype(np.float64)


@pytest.fixture(scope="module")
def para(real_data):
    return load_mesh(real_data / PARA, units="mm")


def test_parasaurolophus_loads_in_millimetres(real_data, caplog):
    with caplog.at_level(logging.WARNING, logger="cad.mesh"):
        mesh = load_mesh(real_data / PARA, units="mm")
    assert len(mesh.faces) == 9140
    np.testing.assert_allclose(sorted(mesh.extents), [0.103, 0.230, 0.2627], atol=0.002)
    raw = np.loadtxt(real_data / PARA, skiprows=13, max_rows=1)  # first vertex, in mm
    assert np.min(np.linalg.norm(mesh.vertices - raw[:3] * 1e-3, axis=1)) < 1e-7  # float32
    assert any("not watertight" in r.message for r in caplog.records)  # a scan, open


def test_parasaurolophus_in_metres_is_absurd(real_data):
    with pytest.raises(MeshError, match="parasaurolophus_6700.ply.*absurd"):
        load_mesh(real_data / PARA, units="m")


def test_point_cloud_files_are_not_meshes(real_data):
    for rel in ("pcl_alignment_prerejective/chef.pcd", "pcl_misc/bun0.pcd"):
        with pytest.raises(MeshError, match="not a mesh file") as exc:
            load_mesh(real_data / rel)
        assert rel.split("/")[1] in str(exc.value)
    cloud = o3d.io.read_point_cloud(str(real_data / "pcl_alignment_prerejective/chef.pcd"))
    assert len(cloud.points) == 5092  # the file itself is fine: a cloud for the pose core


def test_two_resolutions_share_one_frame(real_data, para):
    dense = load_mesh(real_data / PARA_DENSE, units="mm")
    pts, _ = sample_surface(para, 3000, seed=0)
    d = _dist(dense, pts)
    assert np.median(d) < 0.5e-3 and np.percentile(d, 95) < 2e-3


def test_sampled_normals_agree_with_the_files_normals(real_data, para):
    data = np.loadtxt(real_data / PARA, skiprows=13, max_rows=6700)
    verts, normals = data[:, :3] * 1e-3, data[:, 3:6]
    pts, nrm = sample_surface(para, 3000, seed=1)
    _, idx = cKDTree(verts).query(pts)
    agree = np.einsum("ij,ij->i", nrm, normals[idx]) > 0
    assert agree.mean() > 0.9  # same orientation as the scanner's normals


def test_visible_sampling_of_an_open_scan(para):
    centre = para.bounds.mean(axis=0)
    K = Intrinsics.kinect_v2()
    views = []
    for side in (+1.0, -1.0):  # two cameras facing each other across the model
        T = look_at(centre + np.array([0.0, 0.0, side * 0.8]), centre)
        pts, nrm = sample_visible(para, T, K, 2000, seed=0, margin_m=0.003)
        assert len(pts) == 2000
        assert np.all(np.einsum("ij,ij->i", nrm, T[:3, 3] - pts) > 0)  # normals to camera
        frame = DepthCamera(K, NoiseModel.clean()).render([para], T)
        seen = frame.reshape(-1, 3)
        seen = seen[np.isfinite(seen).all(axis=1)] @ T[:3, :3].T + T[:3, 3]
        assert np.max(_dist(para, seen)) < 1e-5  # the camera renders the real mesh exactly
        assert np.percentile(cKDTree(seen).query(pts)[0], 95) < 0.004
        views.append(pts)
    # the two views see (mostly) different halves of the model
    overlap = cKDTree(views[1]).query(views[0])[0] < 0.001
    assert overlap.mean() < 0.2

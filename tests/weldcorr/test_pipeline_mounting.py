"""A robot on a wall or a tilted fixture: the table's normal is not base z.

The scene is rendered once with the table level; turning the whole world (table, part, camera)
about the base origin leaves the camera's frames as they are and turns the calibration, the
nominal model and the true correction. The pipeline, told the table's normal
(``filters.plane.normal``), must find the part as it does on a level table: the support plane
along that normal, and the global search's planar and yaw starts about it.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.weldcorr.registration.synthetic import vertex_errors
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.pipeline import PartModel, run_alignment
from weldcorr.registration.geometry import rotation_from_vector

#: A bracket turned 42 degrees on its table and slid -140 / -140 mm: on a level table, seen by
#: the default camera, the local ICP does not reach it and the planar search's first start does
#: (0.06 mm; predicted 0.069 mm / 0.026 deg, inside the uncertainty gate). Until 2026-12-18 the
#: default camera stood at azimuth 200, 30 deg from vertical, 1.1 m, and the pose was -40 deg,
#: -130 / 120 mm; from today's camera the local ICP finds that one by itself.
YAW_RAD, SHIFT_M = np.radians(42.0), (-0.14, -0.14)


@pytest.fixture(scope="module")
def level_scene(tmp_path_factory):
    from cad.scene import WORK_AREA_CENTER_M, displacement, load_scene, write_scene

    C = displacement(SHIFT_M[0], SHIFT_M[1], 0.0, YAW_RAD, WORK_AREA_CENTER_M)
    folder = write_scene(tmp_path_factory.mktemp("level") / "s", part="bracket", C=C,
                         n_frames=5, seed=4246)
    return load_scene(folder)


def _turned(scene, W: np.ndarray, folder):
    """The scene's world turned by ``W`` (4x4, about the base origin): model, calibration and
    truth in the new base frame; the frames are the camera's and stay."""
    import trimesh

    mesh = trimesh.load(scene.model_path, force="mesh")  # millimetres
    mesh.apply_transform(np.diag([1e3, 1e3, 1e3, 1.0]) @ W @ np.diag([1e-3, 1e-3, 1e-3, 1.0]))
    path = folder / "turned.stl"
    mesh.export(path)
    return PartModel.load(path), W @ scene.T_base_camera, W @ scene.C_true @ np.linalg.inv(W)


def _config(normal) -> PipelineConfig:
    return PipelineConfig.model_validate({"filters": {"roi": {"margin_m": 0.22},
                                                      "plane": {"normal": list(normal)}}})


@pytest.mark.parametrize(("axis", "angle_deg"), [((1.0, 0.0, 0.0), 90.0),   # on a wall
                                                 ((0.0, 1.0, 0.0), 180.0),  # on the ceiling
                                                 ((1.0, 1.0, 0.0), 25.0)])  # a tilted fixture
def test_the_part_is_found_on_a_table_that_is_not_level(level_scene, tmp_path, axis, angle_deg):
    """As on the level table: by the global search's planar start, within 0.5 mm."""
    W = np.eye(4)
    W[:3, :3] = rotation_from_vector(np.radians(angle_deg) * np.asarray(axis)
                                     / np.linalg.norm(axis))
    part, T_bc, C_true = _turned(level_scene, W, tmp_path)
    result = run_alignment(part, level_scene.frames, T_bc, _config(W[:3, 2]))
    err = vertex_errors(part.vertices, C_true, result.correction) * 1e3  # mm
    assert result.accepted, result.reasons
    assert result.method == "planar+native"
    assert err.max() < 0.5, err.max()
    # the support plane found is the table; the preview draws it level
    assert float(result.table_normal @ W[:3, 2]) > np.cos(np.radians(0.5))
    assert result.preview_png()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_wrong_table_normal_is_refused_not_accepted_wrong(level_scene, tmp_path):
    """On the wall, but configured as level: no support plane is found along base z, and what
    the search finds is refused."""
    W = np.eye(4)
    W[:3, :3] = rotation_from_vector(np.radians(90.0) * np.array([1.0, 0.0, 0.0]))
    part, T_bc, C_true = _turned(level_scene, W, tmp_path)
    result = run_alignment(part, level_scene.frames, T_bc, _config((0.0, 0.0, 1.0)))
    assert not result.accepted
    assert result.reasons

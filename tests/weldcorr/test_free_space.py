"""The free-space check: a pose is wrong where the camera sees through the part it places."""

from __future__ import annotations

import math

import numpy as np
import trimesh

from cad.camera import DepthCamera, Intrinsics, NoiseModel, look_at
from cad.sampling import sample_visible
from weldcorr.free_space import free_space_violation

T_BC = look_at(np.array([0.3, -0.4, 1.2]), np.array([0.0, 0.0, 0.05]))
K = Intrinsics.kinect_v2()


def _table_and(*meshes: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    table = trimesh.creation.box((1.5, 1.5, 0.02))
    table.apply_translation((0.0, 0.0, -0.01))
    return [table, *meshes]


def _part() -> trimesh.Trimesh:
    part = trimesh.creation.box((0.2, 0.1, 0.06))
    part.apply_translation((0.0, 0.0, 0.03))
    return part


def _share(part: trimesh.Trimesh, frame: np.ndarray, C: np.ndarray) -> float:
    """Free-space share of the visible samples of ``part`` placed at C, against ``frame``."""
    T_nominal_camera = np.linalg.inv(C) @ T_BC  # the camera seen from the nominal part
    P, N = sample_visible(part, T_nominal_camera, K, 4000, seed=1)
    fs = free_space_violation(P @ C[:3, :3].T + C[:3, 3], N @ C[:3, :3].T, T_BC, K, frame, 0.01)
    assert fs.observed > 500
    return fs.share


def _yaw(deg: float, shift=(0.0, 0.0, 0.0)) -> np.ndarray:
    a = math.radians(deg)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]
    T[:3, 3] = shift
    return T


def test_true_pose_has_no_violation_and_wrong_poses_do():
    part = _part()
    frame = DepthCamera(K, NoiseModel.clean()).render(_table_and(part), T_BC)
    assert _share(part, frame, np.eye(4)) < 0.02
    assert _share(part, frame, _yaw(0.0, (0.03, 0.0, 0.0))) > 0.1  # 30 mm beside it
    assert _share(part, frame, _yaw(10.0)) > 0.05  # turned 10 degrees


def test_an_occluder_in_front_is_no_violation():
    part = _part()
    clamp = trimesh.creation.box((0.05, 0.3, 0.02))
    clamp.apply_translation((0.0, 0.0, 0.09))  # a bar across the top, 3 cm above it
    frame = DepthCamera(K, NoiseModel.clean()).render(_table_and(part, clamp), T_BC)
    assert _share(part, frame, np.eye(4)) < 0.02


def test_no_returns_is_unknown():
    part = _part()
    P, N = sample_visible(part, T_BC, K, 1000, seed=1)
    empty = np.full((K.height, K.width, 3), np.nan, dtype=np.float32)
    fs = free_space_violation(P, N, T_BC, K, empty, 0.01)
    assert math.isnan(fs.share) and fs.observed == 0

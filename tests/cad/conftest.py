"""Fixtures of the cad tests: small known meshes and a camera looking straight down."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cad.camera import Intrinsics, look_at


@pytest.fixture
def box_m() -> trimesh.Trimesh:
    """A 0.2 x 0.1 x 0.05 m box standing on z = 0 at x = 0.8 m (base frame, metres)."""
    box = trimesh.creation.box(extents=(0.2, 0.1, 0.05))
    box.apply_translation((0.8, 0.0, 0.025))
    return box


@pytest.fixture
def down_camera() -> np.ndarray:
    """T_base_camera of a camera 1 m above (0.8, 0, 0) looking straight down."""
    return look_at(np.array([0.8, 0.0, 1.0]), np.array([0.8, 0.0, 0.0]))


@pytest.fixture
def small_intrinsics() -> Intrinsics:
    """A 160 x 120 camera with the Kinect v2 field of view (fast to render)."""
    s = 160 / 512
    return Intrinsics(160, 120, 365.5 * s, 365.5 * s, 79.5, 59.5, 0.5, 4.5)

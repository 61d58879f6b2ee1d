"""``MeshSurface.near_mask`` asks only the points inside the mesh's grown box for their closest
surface point: the mask is bit for bit the one asking every point gives."""

from __future__ import annotations

import numpy as np
import pytest

from weldcorr.registration.surface import MeshSurface

from .synthetic import bracket, yaw_about


def _near_mask_reference(surface, pts, T, max_distance_m):
    R, t = T[:3, :3], T[:3, 3]
    q_nom = (pts - t) @ R
    c, _ = surface.closest(q_nom)
    return np.linalg.norm(q_nom - c, axis=1) < max_distance_m


@pytest.mark.parametrize("max_distance_m", [0.0005, 0.004, 0.03, np.inf])
def test_near_mask_is_the_mask_of_every_point(max_distance_m):
    mesh = bracket()
    surface = MeshSurface.of(mesh)
    rng = np.random.default_rng(9)
    T = yaw_about(np.radians(7.0), mesh.vertices.mean(axis=0), (0.01, -0.02, 0.003))
    on = np.asarray(mesh.sample(6000))
    near = (on @ T[:3, :3].T + T[:3, 3]
            + rng.normal(0.0, 0.003, (6000, 3)))  # on the moved part, give or take
    lo, hi = mesh.bounds
    around = rng.uniform(lo - 0.1, hi + 0.1, (8000, 3))  # much of it far outside the box
    edge = rng.uniform(lo - 0.001, hi + 0.001, (2000, 3))  # at the box's faces
    pts = np.vstack([near, around, edge, [[np.nan, 0.0, 0.0]]])
    got = surface.near_mask(pts, T, max_distance_m)
    ref = _near_mask_reference(surface, pts, T, max_distance_m)
    assert got.dtype == ref.dtype and np.array_equal(got, ref)
    assert got.any() and (np.isinf(max_distance_m) or not got.all())

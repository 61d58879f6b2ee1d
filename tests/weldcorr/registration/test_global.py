"""Global initialization: FPFH + RANSAC finds displacements the local ICP cannot bridge."""

from __future__ import annotations

import numpy as np

from tests.weldcorr.registration.synthetic import (
    CAMERA,
    scene_of,
    vertex_errors,
    visible,
    yaw_about,
)
from weldcorr.config.registration import GlobalInitConfig, RegistrationConfig
from weldcorr.model_view import ModelView
from weldcorr.observation import Observation
from weldcorr.registration import align
from weldcorr.registration.geometry import voxel_downsample

NEVER = GlobalInitConfig(mode="never")


def test_global_init_recovers_large_displacement(part):
    mesh, pts, normals = part
    C = yaw_about(np.radians(40.0), mesh.vertices.mean(axis=0), (-0.13, 0.12, 0.0))
    scene, _ = voxel_downsample(scene_of(mesh, C, 51), 0.002)
    # Without the centroid start the local ICP alone cannot bridge this displacement.
    cfg = RegistrationConfig(local={"centroid_start": False})
    local = align(ModelView(pts, normals), Observation(scene),
                  cfg.model_copy(update={"global_init": NEVER}))
    assert vertex_errors(mesh.vertices, C, local.T).max() > 5e-3
    result = align(ModelView(pts, normals), Observation(scene, viewpoint=CAMERA), cfg)
    err = vertex_errors(mesh.vertices, C, result.T)
    assert result.used_global
    assert result.method.split("+")[0] in ("planar", "ransac", "yaw")  # the start it came from
    assert err.mean() < 0.3e-3 and err.max() < 1.0e-3, (err.mean(), err.max())


def test_accept_callback_triggers_global_search(part):
    mesh, pts, normals = part
    C = yaw_about(np.radians(2.0), mesh.vertices.mean(axis=0), (0.01, 0.0, 0.0))
    scene, _ = voxel_downsample(scene_of(mesh, C, 52), 0.002)
    seen = []

    def never(result):
        seen.append(result.used_global)
        return False

    # judge each start, however long the search takes
    every = RegistrationConfig(global_init={"same_pose_m": 0.0, "max_search_s": 0.0})
    result = align(ModelView(pts, normals), Observation(scene), every, accept=never)
    assert seen[0] is False and True in seen  # local judged first, then global candidates
    assert vertex_errors(mesh.vertices, C, result.T).max() < 1.0e-3  # the better one is kept


def test_starts_that_end_at_a_pose_already_judged_are_not_judged_again(part):
    """The global search's starts mostly meet at the part's pose (here the local ICP's too):
    each pose is refined and judged once, and the result is the one judging every start gives."""
    mesh, pts, normals = part
    C = yaw_about(np.radians(2.0), mesh.vertices.mean(axis=0), (0.01, 0.0, 0.0))
    scene, _ = voxel_downsample(scene_of(mesh, C, 52), 0.002)
    judged = {0.0: [], 0.0005: []}
    results = {}
    for tol, seen in judged.items():
        cfg = RegistrationConfig(global_init={"same_pose_m": tol, "max_search_s": 0.0})
        results[tol] = align(ModelView(pts, normals), Observation(scene, viewpoint=CAMERA), cfg,
                             accept=lambda r, seen=seen: seen.append(r.T) or False)
    assert len(judged[0.0005]) < len(judged[0.0]) - 3, {k: len(v) for k, v in judged.items()}
    for T in judged[0.0005]:  # no pose judged twice
        close = [vertex_errors(mesh.vertices, T, U).max() < 1e-4 for U in judged[0.0005]]
        assert sum(close) == 1
    assert vertex_errors(mesh.vertices, results[0.0].T, results[0.0005].T).max() < 1e-6


def test_resample_hook_gives_samples_visible_at_the_found_pose(part):
    mesh, pts, normals = part
    C = yaw_about(np.radians(40.0), mesh.vertices.mean(axis=0), (-0.13, 0.12, 0.0))
    scene, _ = voxel_downsample(scene_of(mesh, C, 53), 0.002)
    calls = []

    def resample(T):
        calls.append(T)
        moved = mesh.copy()
        moved.apply_transform(T)
        p, n = visible(moved, 8000, seed=2)
        Ti = np.linalg.inv(T)
        return p @ Ti[:3, :3].T + Ti[:3, 3], n @ Ti[:3, :3].T

    cfg = RegistrationConfig(global_init={"mode": "never"})
    result = align(ModelView(pts, normals, resample=resample),
                   Observation(scene, viewpoint=CAMERA), cfg)
    assert calls, "a 40 deg yaw hides nominal samples, so the hook must be used"
    err = vertex_errors(mesh.vertices, C, result.T)
    assert err.mean() < 0.3e-3 and err.max() < 1.0e-3, (err.mean(), err.max())


def test_sub_timings_account_for_the_whole_search(part):
    """``timings_ms`` splits the work: the local fit, the searches that give the starts, the
    ICP and refinements of every start, and the figures of the result kept. Together they are
    the call's time, so a slow refusal shows where its time went."""
    import time

    mesh, pts, normals = part
    C = yaw_about(np.radians(40.0), mesh.vertices.mean(axis=0), (-0.13, 0.12, 0.0))
    scene, _ = voxel_downsample(scene_of(mesh, C, 51), 0.002)
    t0 = time.perf_counter()
    result = align(ModelView(pts, normals), Observation(scene, viewpoint=CAMERA),
                   RegistrationConfig(), accept=lambda r: False)
    wall_ms = (time.perf_counter() - t0) * 1e3
    t = result.timings_ms
    assert set(t) == {"local", "global", "refine", "quality"}, t
    assert t["refine"] > 0 and t["global"] > 0 and t["local"] > 0
    parts = t["local"] + t["global"] + t["refine"] + t["quality"]
    assert parts <= wall_ms and wall_ms - parts < 0.02 * wall_ms + 5.0, (t, wall_ms)

"""Global initialization: FPFH features and RANSAC (Open3D), for displacements ICP cannot bridge.

Both clouds are down-sampled to ``voxel_m``; the model keeps its CAD normals, the scene's normals
are estimated and turned towards the viewer (``viewpoint`` if given, otherwise the model's mean
normal, which for visible-surface samples points at the camera). RANSAC on FPFH matches gives a
rough pose, which the caller refines with the local ICP.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from weldcorr.config.registration import GlobalInitConfig
from weldcorr.registration.backends import _o3d_cloud
from weldcorr.registration.geometry import voxel_downsample

log = logging.getLogger(__name__)


def _features(pc, cfg: GlobalInitConfig):
    import open3d as o3d

    return o3d.pipelines.registration.compute_fpfh_feature(
        pc, o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.fpfh_radius_m, max_nn=100)
    )


def prepare_scene(scene_pts: np.ndarray, cfg: GlobalInitConfig, towards: np.ndarray | None,
                  viewpoint: np.ndarray | None):
    """Down-sampled scene cloud with oriented normals and its FPFH features."""
    import open3d as o3d

    Q, _ = voxel_downsample(scene_pts, cfg.voxel_m)
    pc = _o3d_cloud(Q)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.normal_radius_m,
                                                             max_nn=30))
    if viewpoint is not None:
        pc.orient_normals_towards_camera_location(np.asarray(viewpoint, dtype=float))
    elif towards is not None:
        pc.orient_normals_to_align_with_direction(np.asarray(towards, dtype=float))
    return pc, _features(pc, cfg)


def global_candidates(
    model_pts: np.ndarray,
    model_normals: np.ndarray,
    scene_pts: np.ndarray,
    cfg: GlobalInitConfig,
    viewpoint: np.ndarray | None = None,
    deadline: float | None = None,
) -> list[np.ndarray]:
    """Rough model-to-scene poses (4x4 corrections), one per RANSAC attempt, best first; no
    attempt after the first is begun past ``deadline`` (``time.thread_time``; None: none)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    P, N = voxel_downsample(model_pts, cfg.voxel_m, model_normals)
    if len(P) < 10:
        return []
    mean_n = N.mean(axis=0)
    towards = mean_n / np.linalg.norm(mean_n) if np.linalg.norm(mean_n) > 0.3 else None
    source = _o3d_cloud(P, N)
    f_source = _features(source, cfg)
    target, f_target = prepare_scene(scene_pts, cfg, towards, viewpoint)
    if len(target.points) < 10:
        return []
    found = []
    for attempt in range(cfg.attempts):
        if attempt and deadline is not None and time.thread_time() >= deadline:
            log.info("RANSAC: %d of %d attempts, the search's time is up", attempt, cfg.attempts)
            break
        o3d.utility.random.seed(cfg.seed + attempt)
        # Open3D warns (on stdout) when fewer than a few matches are mutual and it falls back to
        # all of them; that is expected where the part is missing, and the fitness says the rest
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            res = reg.registration_ransac_based_on_feature_matching(
                source, target, f_source, f_target, cfg.mutual_filter, cfg.max_correspondence_m,
                reg.TransformationEstimationPointToPoint(False), 3,
                [reg.CorrespondenceCheckerBasedOnEdgeLength(cfg.edge_length_ratio),
                 reg.CorrespondenceCheckerBasedOnDistance(cfg.max_correspondence_m)],
                reg.RANSACConvergenceCriteria(cfg.ransac_iterations, cfg.ransac_confidence),
            )
        log.debug("RANSAC attempt %d: fitness %.3f rmse %.4f", attempt, res.fitness,
                  res.inlier_rmse)
        found.append((res.fitness, np.asarray(res.transformation).copy()))
    found.sort(key=lambda x: -x[0])
    return [T for fit, T in found if fit > 0.0]


def yaw_starts(centre: np.ndarray, yaws_deg, up=(0.0, 0.0, 1.0)) -> list[np.ndarray]:
    """Corrections turning the part about the vertical ``up`` (base frame) through ``centre``
    (its centroid, metres) by each of ``yaws_deg``: starts for the local ICP (which also tries
    each with the centroids matched) that cover a part turned on its table, where RANSAC on
    FPFH matches of a few planar faces can fail."""
    from weldcorr.registration.geometry import rotation_from_vector

    u = np.asarray(up, dtype=float) / np.linalg.norm(np.asarray(up, dtype=float))
    out = []
    for yaw in yaws_deg:
        T = np.eye(4)
        T[:3, :3] = rotation_from_vector(u * np.radians(float(yaw)))
        T[:3, 3] = centre - T[:3, :3] @ centre
        out.append(T)
    return out

"""Nonlinear ICP: Levenberg-Marquardt on a robust point-to-plane + point-to-point cost.

Coarse to fine.

The model (points and exact CAD normals, nominal pose, base frame) is moved onto the scene. Work
is done in a frame centred on the model's centroid so that rotation and translation steps are
well conditioned; increments are applied on the left (T <- dT . T). Per iteration: transform the
model, find each point's nearest scene point within the level's correspondence distance (k-d
tree), weight the pairs with the robust kernel, and take one LM step on those fixed pairs (the
damping grows until the step lowers the cost). A level ends when the step is below the
convergence thresholds or after its iteration limit.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from weldcorr.config.registration import LevelConfig, LocalConfig, SolverConfig
from weldcorr.neighbours import NearestIndex
from weldcorr.registration import kernels
from weldcorr.registration.geometry import (
    cross_rows,
    row_norms,
    skew,
    transform,
    translation,
    twist_to_matrix,
    vector_norm,
    voxel_downsample,
)

log = logging.getLogger(__name__)

#: Grid cell (metres) of the order the model points are queried in.
SORT_CELL_M = 0.01

# constants of every solver step, formed once (read only)
_EYE3 = np.eye(3)
_EYE3.setflags(write=False)
_DIAG_FLOOR = 1e-12 * np.eye(6)  # keeps the LM damping's diagonal positive
_DIAG_FLOOR.setflags(write=False)


@dataclass(frozen=True)
class LocalFit:
    """Result of a local registration: T maps nominal model points onto the scene.

    ``stopped``: the caller's ``after_level`` ended the fit before its last level."""

    T: np.ndarray
    iterations: int
    converged: bool
    stopped: bool = False


def _residuals(P, N, Q, T, w_p2p):
    """Point-to-plane residuals (N,) and point-to-point residual vectors (N, 3)."""
    p = transform(T, P)
    n = N @ T[:3, :3].T
    e = p - Q
    return p, n, np.einsum("ij,ij->i", n, e), e


def _cost(kind, c, r_pl, e, w_p2p):
    total = kernels.cost(kind, r_pl, c)
    if w_p2p > 0.0:
        total += w_p2p * kernels.cost(kind, row_norms(e), c)
    return total


def _normal_equations(p, n, q, r_pl, e, kind, c, w_p2p, w=None, wp=None):
    """Gauss-Newton H and g for the left increment (omega, v). ``w``, ``wp``: the kernel's
    weights of ``r_pl`` and of the lengths of ``e`` (times ``w_p2p``), where already known."""
    if w is None:
        w = kernels.weights(kind, r_pl, c)
    # d r_pl / d(omega, v), normals rotating with the model: [q x n, n]
    J = np.empty((len(n), 6))
    cross_rows(q, n, out=J[:, :3])
    J[:, 3:] = n
    Jw = J * w[:, None]
    H = J.T @ Jw
    g = Jw.T @ r_pl
    if w_p2p > 0.0:
        # d e / d(omega, v) = [-[p]x, I]; with [p]x^T [p]x = |p|^2 I - p p^T in closed form.
        if wp is None:
            wp = w_p2p * kernels.weights(kind, row_norms(e), c)
        # column sums by einsum: the rows added in order, as ``.sum(axis=0)`` does, faster
        pw = p * wp[:, None]
        sum_s = skew(np.einsum("ij->j", pw))
        H[:3, :3] += _EYE3 * float(np.einsum("ij,ij->", pw, p)) - pw.T @ p
        H[:3, 3:] += sum_s
        H[3:, :3] -= sum_s
        H[3:, 3:] += wp.sum() * _EYE3
        g[:3] += np.einsum("ij->j", cross_rows(pw, e))
        g[3:] += np.einsum("ij->j", wp[:, None] * e)
    return H, g, int(np.count_nonzero(w))


def _run_level(model, tree: NearestIndex, T, level: LevelConfig, cfg: LocalConfig,
               solver: SolverConfig, QN=None, viewpoint=None):
    """Iterate one schedule level from T (centred frame) of the ``model`` samples (P, N) onto
    the scene in ``tree``; returns (T, iterations, converged).

    With a ``viewpoint`` (centred frame), model points turned away from it at the current pose
    take no part: the camera cannot see them, so any partner found for them is wrong.
    """
    P, N = model
    Q = tree.data
    kind, c, w_p2p = solver.kernel, level.kernel_scale_m, cfg.point_to_point_weight
    lam = solver.lm_initial_lambda
    max_cos = max(0.0, float(np.cos(np.radians(cfg.fit_max_incidence_deg))))
    for it in range(1, level.max_iterations + 1):
        p = transform(T, P)
        d, idx = tree.query(p, distance_upper_bound=level.max_correspondence_m)
        ok = np.isfinite(d)
        n_now = N @ T[:3, :3].T if viewpoint is not None or QN is not None else None
        if viewpoint is not None:  # facing the camera, and not seen too obliquely
            ray = viewpoint - p
            ok &= np.einsum("ij,ij->i", n_now, ray) > max_cos * row_norms(ray)
        if QN is not None:  # pairs whose surfaces disagree in direction are not the same surface
            cos = np.abs(np.einsum("ij,ij->i", n_now, QN.take(np.minimum(idx, len(Q) - 1),
                                                              axis=0)))
            ok &= cos >= cfg_cos(solver)
        if np.count_nonzero(ok) < 6:
            log.debug("level voxel=%.4f: only %d pairs", level.voxel_m, np.count_nonzero(ok))
            return T, it, False
        # the pairs by index: ``take`` selects the same rows as a boolean mask, faster
        sel = np.flatnonzero(ok)
        Pk, Nk, q = P.take(sel, axis=0), N.take(sel, axis=0), Q.take(idx.take(sel), axis=0)
        if n_now is None:
            p, n, r_pl, e = _residuals(Pk, Nk, q, T, w_p2p)
        else:  # = _residuals(Pk, Nk, q, T): ``transform`` and ``@ R.T`` do not mix rows
            p, n = p.take(sel, axis=0), n_now.take(sel, axis=0)
            e = p - q
            r_pl = np.einsum("ij,ij->i", n, e)
        # the kernel's weights and cost of the same residuals, computed once (= _cost)
        w, base = kernels.weights_and_cost(kind, r_pl, c)
        wp = None
        if w_p2p > 0.0:
            w_e, cost_e = kernels.weights_and_cost(kind, row_norms(e), c)
            wp = w_p2p * w_e
            base += w_p2p * cost_e
        H, g, used = _normal_equations(p, n, q, r_pl, e, kind, c, w_p2p, w, wp)
        if used < 6:
            return T, it, False
        diag = np.diag(np.diag(H)) + _DIAG_FLOOR
        for _ in range(10):
            try:
                delta = -np.linalg.solve(H + lam * diag, g)
            except np.linalg.LinAlgError:
                lam = max(lam * 10.0, 1e-6)
                continue
            T_new = twist_to_matrix(delta) @ T
            _, _, r_new, e_new = _residuals(Pk, Nk, q, T_new, w_p2p)
            if _cost(kind, c, r_new, e_new, w_p2p) <= base:
                lam = max(lam / 3.0, 1e-9)
                break
            lam = max(lam * 5.0, 1e-6)
        else:
            return T, it, True  # no step lowers the cost: at a minimum for these pairs
        T = T_new
        if (vector_norm(delta[3:]) < solver.translation_epsilon_m
                and vector_norm(delta[:3]) < solver.rotation_epsilon_rad):
            return T, it, True
    return T, level.max_iterations, False


def cfg_cos(cfg: SolverConfig) -> float:
    """Cosine of the largest angle allowed between paired model and scene normals."""
    return float(np.cos(np.radians(cfg.normal_max_angle_deg)))


def scene_normals(Q: np.ndarray, radius: float) -> np.ndarray:
    """Unsigned scene normals (PCA of neighbours within ``radius``, Open3D)."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(Q))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=20))
    return np.asarray(pc.normals)


def _coarse_score(P, tree, T, radius) -> int:
    """Number of model points with a scene point within ``radius`` at pose T (centred frame)."""
    d, _ = tree.query(transform(T, P), distance_upper_bound=radius)
    return int(np.count_nonzero(np.isfinite(d)))


def start_poses(P0: np.ndarray, Q0: np.ndarray, T: np.ndarray, cfg: LocalConfig):
    """Starting poses for the coarse level (centred frame): T, and T shifted centroid on centroid.

    The second start helps when the ROI holds little but the part: the centroids of the visible
    surfaces then agree to a few millimetres whatever the displacement.
    """
    starts = [T]
    if cfg.centroid_start:
        shift = Q0.mean(axis=0) - transform(T, P0).mean(axis=0)
        starts.append(translation(shift) @ T)
    return starts


class ScenePyramid:
    """One scene's levels for the ICP: the scene in the model-centred frame, down-sampled to a
    level's voxel, its k-d tree and (on request) its normals, each computed once.

    ``align`` runs the local ICP from many starts on one scene; they share these. Keyed by
    the model centroid (the frame the ICP works in, metres, base frame) and the level's
    voxel and normal radius (metres), so a fit is the same with and without the pyramid.
    """

    def __init__(self, scene_pts: np.ndarray) -> None:
        self.scene_pts = scene_pts
        self._levels: dict[tuple, tuple[np.ndarray, NearestIndex]] = {}
        self._normals: dict[tuple, np.ndarray] = {}

    def __len__(self) -> int:
        """How many levels (centre and voxel) have been computed."""
        return len(self._levels)

    def level(self, centre: np.ndarray, voxel_m: float) -> tuple[np.ndarray, NearestIndex]:
        """The scene minus ``centre``, down-sampled to ``voxel_m``, and its k-d tree."""
        key = (np.asarray(centre, dtype=float).tobytes(), float(voxel_m))
        if key not in self._levels:
            Q, _ = voxel_downsample(self.scene_pts - centre, voxel_m)
            self._levels[key] = (Q, NearestIndex(Q))
        return self._levels[key]

    def normals(self, centre: np.ndarray, voxel_m: float, radius_m: float) -> np.ndarray:
        """``scene_normals`` of ``level(centre, voxel_m)`` within ``radius_m``."""
        key = (np.asarray(centre, dtype=float).tobytes(), float(voxel_m), float(radius_m))
        if key not in self._normals:
            self._normals[key] = scene_normals(self.level(centre, voxel_m)[0], radius_m)
        return self._normals[key]


def register_native(
    model_pts: np.ndarray,
    model_normals: np.ndarray,
    scene: ScenePyramid | np.ndarray,
    cfg: LocalConfig,
    solver: SolverConfig,
    T_init: np.ndarray,
    viewpoint: np.ndarray | None = None,
    after_level: Callable[[int, np.ndarray], bool] | None = None,
) -> LocalFit:
    """Robust LM ICP of the model onto the scene from ``T_init`` (4x4 correction, base frame).

    ``scene``: the scene points (M, 3), or their ``ScenePyramid`` to reuse across calls.
    ``viewpoint``: the camera centre (base frame), to leave out model points facing away.
    ``after_level(k, T)``: called after each level but the last with its index and pose (4x4
    correction, base frame); if it returns True the fit ends there (``LocalFit.stopped``).

    The coarse level runs from each of ``start_poses``; the finer levels continue from the one
    that leaves the most model points within ``cfg.start_inlier_m`` (at least the level's
    voxel) of the scene.
    """
    pyramid = scene if isinstance(scene, ScenePyramid) else ScenePyramid(scene)
    scene_pts = pyramid.scene_pts
    centre = model_pts.mean(axis=0)
    S, S_inv = translation(-centre), translation(centre)
    P0, Q0 = model_pts - centre, scene_pts - centre
    # queries in space order run faster (the k-d tree's nodes stay in cache); sums are
    # order-independent up to rounding, so the fit does not change
    order = np.lexsort(np.floor((P0 - P0.min(axis=0)) / SORT_CELL_M).T[::-1])
    P0, model_normals = P0[order], model_normals[order]
    T = S @ T_init @ S_inv
    view = None if viewpoint is None else np.asarray(viewpoint, dtype=float) - centre
    total, converged = 0, False
    for k, level in enumerate(cfg.schedule):
        P, N = voxel_downsample(P0, level.voxel_m, model_normals)
        _, tree = pyramid.level(centre, level.voxel_m)
        if k == 0:
            runs = [_run_level((P, N), tree, T_s, level, cfg, solver, None, view)
                    for T_s in start_poses(P0, Q0, T, cfg)]
            radius = max(level.voxel_m, cfg.start_inlier_m)
            # one start needs no score: argmax of one is it
            scores = ([_coarse_score(P, tree, run[0], radius) for run in runs]
                      if len(runs) > 1 else [0])
            T, its, converged = runs[int(np.argmax(scores))]
            its = sum(run[1] for run in runs)
            log.debug("coarse starts scored %s", scores)
        else:
            QN = None
            if solver.normal_max_angle_deg < 90.0:
                QN = pyramid.normals(centre, level.voxel_m,
                                     max(3.0 * level.voxel_m, solver.normal_radius_m))
            T, its, converged = _run_level((P, N), tree, T, level, cfg, solver, QN, view)
        total += its
        log.debug("level voxel=%.4f m: %d iterations, converged=%s", level.voxel_m, its,
                  converged)
        last = k == len(cfg.schedule) - 1
        if after_level is not None and not last and after_level(k, S_inv @ T @ S):
            return LocalFit(S_inv @ T @ S, total, False, stopped=True)
    return LocalFit(S_inv @ T @ S, total, converged)

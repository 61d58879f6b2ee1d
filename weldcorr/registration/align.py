"""``align``: local robust ICP from the nominal pose, then global initialization when needed."""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Iterator

import numpy as np

from weldcorr.config.registration import GlobalInitConfig, RegistrationConfig
from weldcorr.errors import InputError
from weldcorr.neighbours import NearestIndex
from weldcorr.registration.geometry import transform
from weldcorr.registration.global_init import global_candidates, yaw_starts
from weldcorr.registration.native import LocalFit, ScenePyramid, register_native
from weldcorr.registration.peak import fitness_peak
from weldcorr.registration.planar import planar_starts
from weldcorr.registration.quality import constraint_of_fit, fitness_rmse, inlier_share
from weldcorr.registration.rays import information_along_rays, refine_along_rays
from weldcorr.registration.result import Constraint, FitnessPeak, RegistrationResult
from weldcorr.registration.surface import MeshSurface, refine_to_surface
from weldcorr.registration.uncertainty import Uncertainty, from_information
from weldcorr.registration.visibility import hidden_mask, visible_mask

log = logging.getLogger(__name__)

Accept = Callable[[RegistrationResult], bool]
#: Model samples (points, normals; nominal pose, base frame) visible when the part is at C.
Resample = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
#: Without an ``accept`` callback, 'fallback' mode tries the global search below this fitness.
FALLBACK_MIN_FITNESS = 0.6


def _local(model_pts, model_normals, scene_pts, cfg: RegistrationConfig, T_init,
           viewpoint=None, pyramid: ScenePyramid | None = None,
           after_level: Callable[[int, np.ndarray], bool] | None = None) -> LocalFit:
    """The configured backend's local ICP; ``pyramid`` and ``after_level`` serve the native
    one only (see ``register_native``)."""
    if cfg.backend == "native":
        return register_native(model_pts, model_normals, scene_pts, cfg, T_init, viewpoint,
                               pyramid, after_level)
    from weldcorr.registration import backends

    if cfg.backend == "open3d":
        return backends.register_open3d(model_pts, model_normals, scene_pts, cfg, T_init)
    return backends.register_small_gicp(model_pts, model_normals, scene_pts, cfg, T_init)


def _check(name: str, pts: np.ndarray, min_points: int) -> np.ndarray:
    pts = np.asarray(pts, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"{name} must be an (N, 3) array of metres, got shape {pts.shape}")
    if len(pts) < min_points:
        raise InputError(f"{name} has {len(pts)} points; registration needs at least {min_points}")
    return pts


def _validated(model_pts, model_normals, scene_pts):
    P = _check("model points", model_pts, 10)
    N = _check("model normals", model_normals, 10)
    if len(N) != len(P):
        raise InputError(f"{len(P)} model points but {len(N)} normals")
    good = np.isfinite(P).all(axis=1) & np.isfinite(N).all(axis=1)
    good &= np.linalg.norm(N, axis=1) > 1e-9
    P, N = P[good], N[good] / np.linalg.norm(N[good], axis=1, keepdims=True)
    Q = np.asarray(scene_pts, dtype=float)
    if Q.ndim == 3:
        Q = Q.reshape(-1, 3)
    Q = _check("scene points", Q, 0)
    Q = Q[np.isfinite(Q).all(axis=1)]
    return _check("model points (finite)", P, 10), N, Q


def _facing(P, N, T, viewpoint, max_incidence_deg: float = 90.0) -> np.ndarray:
    """Model points the camera at ``viewpoint`` can measure once moved by T: facing it, at an
    incidence below ``max_incidence_deg`` (depth cameras lose grazing surfaces). All without
    a viewpoint."""
    if viewpoint is None:
        return np.ones(len(P), dtype=bool)
    p = P @ T[:3, :3].T + T[:3, 3]
    n = N @ T[:3, :3].T
    ray = np.asarray(viewpoint, dtype=float) - p
    cos = np.einsum("ij,ij->i", n, ray) / np.maximum(np.linalg.norm(ray, axis=1), 1e-12)
    return cos > np.cos(np.radians(max_incidence_deg))


def _counted(P, N, T, viewpoint, max_incidence_deg: float = 90.0) -> np.ndarray:
    """The model points a quality figure counts at pose T: those ``_facing`` the camera, or
    all of them when fewer than 10 do."""
    mask = _facing(P, N, T, viewpoint, max_incidence_deg)
    if np.count_nonzero(mask) < 10:
        mask[:] = True
    return mask


def _refine_visible(fit: LocalFit, P, N, Q, cfg: RegistrationConfig, viewpoint,
                    resample: Resample | None = None):
    """Model samples still visible at the found pose, and the fine levels re-run with them.

    With ``resample`` the samples are drawn afresh for the found pose (exact, from the mesh),
    when more than ``cfg.resample_min_hidden`` of the nominal ones are hidden there, for up to
    ``cfg.resample_rounds`` rounds (ending early once the pose settles); otherwise the point
    z-buffer drops the hidden ones. Returns (fit, P, N); unchanged when nothing is hidden (over
    98 % of the samples kept) and no resampling is due.
    """
    if viewpoint is None or not cfg.visibility_refine or not np.isfinite(fit.T).all():
        return fit, P, N
    moved = P @ fit.T[:3, :3].T + fit.T[:3, 3]
    keep = visible_mask(moved, N @ fit.T[:3, :3].T, viewpoint, cfg.visibility_resolution_rad,
                        cfg.visibility_margin_m)
    hidden = 1.0 - np.count_nonzero(keep) / len(P)
    use_resample = resample is not None and hidden > cfg.resample_min_hidden
    if not use_resample and (hidden <= 0.02 or np.count_nonzero(keep) < 10):
        return fit, P, N
    fine = cfg.model_copy(update={"schedule": cfg.schedule[-2:], "centroid_start": False})
    rounds = cfg.resample_rounds if use_resample else 1
    P2, N2 = P[keep], N[keep]
    for k in range(rounds):
        if use_resample:
            P2, N2, _ = _validated(*resample(fit.T), Q)
            if len(P2) > cfg.max_model_points:
                pick = np.random.default_rng(1).choice(len(P2), cfg.max_model_points,
                                                       replace=False)
                P2, N2 = P2[pick], N2[pick]
        refit = register_native(P2, N2, Q, fine if k == 0 else _finest(fine), fit.T, viewpoint)
        step = _step_size(fit.T, refit.T, P2)
        fit = LocalFit(refit.T, fit.iterations + refit.iterations, refit.converged)
        log.debug("visibility refine round %d (%s): %d samples, %.1f %% hidden, step %.3f mm",
                  k, "resampled" if use_resample else "z-buffer", len(P2), 100 * hidden,
                  step * 1e3)
        if step < cfg.resample_settle_m:
            break
    return fit, P2, N2


def _finest(cfg: RegistrationConfig) -> RegistrationConfig:
    return cfg.model_copy(update={"schedule": cfg.schedule[-1:]})


def _step_size(T_a: np.ndarray, T_b: np.ndarray, P: np.ndarray) -> float:
    """Largest displacement (m) of the points P between poses T_a and T_b."""
    D = T_b @ np.linalg.inv(T_a)
    moved = P @ T_a[:3, :3].T + T_a[:3, 3]
    return float(np.max(np.linalg.norm(moved @ (D[:3, :3] - np.eye(3)).T + D[:3, 3], axis=1)))


def _polish(fit: LocalFit, P, N, Q, cfg: RegistrationConfig, viewpoint, resample, surface,
            measured=None, neighbours=None, returns=None, neighbour_rays=None):
    """Visibility refinement, then (with a mesh) the closest-point mesh step
    (``cfg.surface_refine``) and, with a viewpoint, the ray step (``cfg.ray_refine``, on the
    ``measured`` points, their ``neighbours``, ``returns`` and ``neighbour_rays``, else on Q).
    A mesh step that moves a model sample more than ``cfg.surface_max_change_m`` from the
    ICP's pose is not used.
    Returns (fit, P, N, uncertainty): the uncertainty from the rays' information at the final
    pose where the ray step ran, unknown where it could not be used, else not checked."""
    fit, P, N = _refine_visible(fit, P, N, Q, cfg, viewpoint, resample)
    rays_due = _rays_due(surface, cfg, viewpoint)
    if surface is None or not np.isfinite(fit.T).all():
        return fit, P, N, Uncertainty.unknown() if rays_due else Uncertainty.not_checked()
    icp = fit
    ray_used = False
    steps = []
    if cfg.surface_refine:
        steps.append(("surface", lambda T: refine_to_surface(surface, Q, T, cfg, viewpoint)))
    pts, nb, ns, nd = ((Q, None, None, None) if measured is None
                       else (measured, neighbours, returns, neighbour_rays))
    if cfg.ray_refine and viewpoint is not None:
        steps.append(("ray", lambda T: refine_along_rays(surface, pts, viewpoint, T, cfg, nb,
                                                         ns, nd)))
    for name, step in steps:
        T, its, conv = step(fit.T)
        moved = _step_size(icp.T, T, P)
        if np.isfinite(T).all() and moved <= cfg.surface_max_change_m:
            fit = LocalFit(T, fit.iterations + its, conv)
            ray_used |= name == "ray"
        else:  # a polish that moves the part this far found no better fit: keep the last
            log.info("%s refinement moved the model %.2f mm from the ICP's pose (> %.2f mm): "
                     "not used", name, moved * 1e3, cfg.surface_max_change_m * 1e3)
    if not rays_due:
        return fit, P, N, Uncertainty.not_checked()
    H = None
    if ray_used:
        H = information_along_rays(surface, pts, viewpoint, fit.T, cfg, nb, ns, nd)
    if H is None:
        return fit, P, N, Uncertainty.unknown()
    return fit, P, N, from_information(H, surface.centre, transform(fit.T, surface.vertices))


def _rays_due(surface, cfg: RegistrationConfig, viewpoint) -> bool:
    """Whether a polished fit gets the ray refinement, and with it an uncertainty."""
    return surface is not None and cfg.ray_refine and viewpoint is not None


def _finish(fit: LocalFit, P, N, tree, cfg, method, used_global, timings,
            viewpoint=None, uncertainty: Uncertainty | None = None) -> RegistrationResult:
    t0 = time.perf_counter()
    T, centre = fit.T, P.mean(axis=0)
    if not np.isfinite(T).all():
        return RegistrationResult(T, float("nan"), float("nan"), Constraint.unknown(),
                                  method, fit.iterations, used_global, timings, False, centre,
                                  FitnessPeak.unknown(), Uncertainty.unknown())
    # A surface turned away (or seen too obliquely to return light) cannot count against the fit.
    seen = _counted(P, N, T, viewpoint, cfg.fitness_max_incidence_deg)
    fitness, rmse, seen_inliers, _ = fitness_rmse(P[seen], N[seen], tree, T,
                                                  cfg.fitness_tolerance_m)
    # The constraint counts every matched model point that faces the camera, however obliquely.
    facing = _counted(P, N, T, viewpoint)
    _, _, inliers, _ = fitness_rmse(P[facing], N[facing], tree, T, cfg.fitness_tolerance_m)
    constraint = constraint_of_fit(P[facing], N[facing], T, inliers, cfg.weak_constraint)

    moved = transform(T, P[seen])
    keep = _probed(moved, tree, cfg, viewpoint)
    probed = P[seen][keep]

    def fitness_at(T_probe: np.ndarray) -> float:  # the probed samples' inlier share at a pose
        return inlier_share(probed, tree, T_probe, cfg.fitness_tolerance_m)

    at_fit = float(np.mean(seen_inliers[keep])) if len(probed) else 0.0  # == fitness_at(T)
    peak = fitness_peak(fitness_at, T, at_fit, constraint, moved, cfg.peak_steps_m,
                        cfg.peak_directions)
    peak = dataclasses.replace(peak, hidden=int(np.count_nonzero(~keep)))
    timings = dict(timings, quality=(time.perf_counter() - t0) * 1e3)
    return RegistrationResult(T, fitness, rmse, constraint, method, fit.iterations, used_global,
                              timings, fit.converged, centre, peak,
                              uncertainty or Uncertainty.not_checked())


def _probed(moved, tree, cfg: RegistrationConfig, viewpoint) -> np.ndarray:
    """Which counted model samples (``moved``: at the fit, base frame) the fitness-peak probes
    count: all but those the camera could not measure at the fit because a scene point (a
    clamp, another part) lies in front of them (``cfg.peak_hidden_margin_m``). Such a sample
    turns into an inlier as a probe slides it out of the occluder's shadow, and that gain would
    flatten the peak of a fit the data hold (see weldcorr/registration/peak.py)."""
    keep = np.ones(len(moved), dtype=bool)
    if viewpoint is None or cfg.peak_hidden_margin_m <= 0.0 or not len(tree) or not len(moved):
        return keep
    hidden = hidden_mask(moved, tree.data, viewpoint, cfg.peak_hidden_resolution_rad,
                         cfg.peak_hidden_margin_m)
    if np.count_nonzero(~hidden) < 10:  # nearly all hidden: the figure would mean nothing
        return keep
    return ~hidden


def _fitness_of(T: np.ndarray, P, N, tree, cfg: RegistrationConfig, viewpoint) -> float:
    """The fitness ``_finish`` gives pose T (0 for a non-finite T), without its other figures:
    enough to choose which global candidates to refine."""
    if not np.isfinite(T).all():
        return 0.0
    counted = _counted(P, N, T, viewpoint, cfg.fitness_max_incidence_deg)
    return inlier_share(P[counted], tree, T, cfg.fitness_tolerance_m)


def _better(a: RegistrationResult, b: RegistrationResult, accept: Accept | None) -> bool:
    """True when ``a`` is the better result: accepted first, then fitness, then RMSE."""
    if accept is not None:
        ok_a, ok_b = accept(a), accept(b)
        if ok_a != ok_b:
            return ok_a
    fa, fb = np.nan_to_num(a.fitness, nan=-1.0), np.nan_to_num(b.fitness, nan=-1.0)
    if abs(fa - fb) > 0.01:
        return fa > fb
    return np.nan_to_num(a.rmse_m, nan=np.inf) < np.nan_to_num(b.rmse_m, nan=np.inf)


def _global_starts(P, N, Q, gi: GlobalInitConfig, viewpoint, spent_ms: list[float],
                   up: np.ndarray) -> Iterator[tuple[str, np.ndarray]]:
    """The global search's starts for the local ICP, best bets first, each search run only
    when the starts before it did not do: ("planar" | "ransac" | "yaw", 4x4 correction). Each
    search's time goes onto ``spent_ms``."""
    searches = []
    if gi.planar_search:  # the part slid and turned on its table
        searches.append(("planar", lambda: planar_starts(
            P, Q, gi.planar_starts, gi.planar_yaw_range_deg, gi.planar_yaw_step_deg,
            gi.planar_cell_m, up)))
    searches.append(("ransac", lambda: global_candidates(P, N, Q, gi, viewpoint)))
    searches.append(("yaw", lambda: yaw_starts(P.mean(axis=0), gi.yaw_starts_deg, up)))
    for source, search in searches:
        t0 = time.perf_counter()
        starts = search()
        ms = (time.perf_counter() - t0) * 1e3
        log.info("global search (%s): %d starts in %.0f ms", source, len(starts), ms)
        spent_ms.append(ms)
        for T in starts:
            yield source, T


def align(
    model_pts: np.ndarray,
    model_normals: np.ndarray,
    scene_pts: np.ndarray,
    config: RegistrationConfig | None = None,
    accept: Accept | None = None,
    T_init: np.ndarray | None = None,
    *,
    viewpoint: np.ndarray | None = None,
    resample: Resample | None = None,
    mesh=None,
    measured_pts: np.ndarray | None = None,
    measured_neighbours: np.ndarray | None = None,
    measured_returns: np.ndarray | None = None,
    measured_neighbour_rays: np.ndarray | None = None,
    up: np.ndarray | None = None,
) -> RegistrationResult:
    """Find the correction C (4x4, base frame, metres; measured = C . nominal) of a part.

    ``model_pts``/``model_normals``: (N, 3) samples of the model at its nominal pose, base frame
    (the surfaces visible from the camera); ``scene_pts``: (M, 3) filtered scene, base frame
    (non-finite points are dropped). The local robust ICP runs first from ``T_init`` (identity);
    the FPFH + RANSAC global search runs when ``config.global_init.mode`` is 'always', or is
    'fallback' and ``accept(result)`` is false (without ``accept``: fitness below
    ``FALLBACK_MIN_FITNESS``). The better result is returned. ``viewpoint`` (the camera centre,
    base frame; recommended) orients scene normals for the global search, keeps model points
    facing away from the camera out of the fit, drops samples hidden at the found pose before a
    final refinement, and leaves unmeasurable points out of fitness and RMSE. ``resample(C)``
    (optional) returns model samples visible when the part is at C (for a mesh: the nominal
    samples seen from the camera ``inv(C) @ T_base_camera``); it replaces the z-buffer in that
    refinement and is called when the found pose hides part of the nominal samples (see
    ``cfg.resample_min_hidden``). ``mesh`` (optional; trimesh-like with ``vertices``/``faces``,
    metres, nominal pose, base frame) enables the final scene-to-surface refinement
    (``cfg.surface_refine``) and, with a ``viewpoint``, the refinement along the camera's rays
    (``cfg.ray_refine``) on ``measured_pts`` ((K, 3) base frame: the scene points as measured,
    each on its pixel's ray, before smoothing; default ``scene_pts``) and, optionally,
    ``measured_neighbours`` ((K, k, 3) base frame, NaN = none: what the camera saw beside each,
    ``weldcorr.frames.nearest_neighbours``), so that points beside a depth step stay out of it,
    with ``measured_neighbour_rays`` ((K, k, 3) unit, base frame, NaN = off the image: those
    neighbours' pixel rays, so that the part, where the fit puts it, also says where each ray
    ends; ``weldcorr.frames.neighbour_rays``), and ``measured_returns`` ((K,), at least 1: how
    many frames each averages; it weighs them).
    ``up`` (base frame; default base z) is the normal of the table the part lies on: the global
    search's planar and yaw starts turn the part about it. Raises ``InputError`` for malformed
    input.
    """
    cfg = config or RegistrationConfig()
    T0 = np.eye(4) if T_init is None else np.asarray(T_init, dtype=float)
    if T0.shape != (4, 4) or not np.isfinite(T0).all():
        raise InputError("T_init must be a finite 4x4 matrix")
    P, N, Q = _validated(model_pts, model_normals, scene_pts)
    vertical = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=float)
    if vertical.shape != (3,) or not np.isfinite(vertical).all() or np.linalg.norm(vertical) < 1e-9:
        raise InputError(f"up must be a finite, non-zero 3-vector, got {np.ravel(up).tolist()}")
    vertical = vertical / np.linalg.norm(vertical)
    if len(P) > cfg.max_model_points:
        pick = np.random.default_rng(0).choice(len(P), cfg.max_model_points, replace=False)
        P, N = P[pick], N[pick]
    if len(Q) < 10:
        log.warning("scene has %d finite points: nothing to register", len(Q))
        nan = np.full((4, 4), np.nan)
        return RegistrationResult(nan, 0.0, float("nan"), Constraint.unknown(cfg.weak_constraint),
                                  cfg.backend, 0, False, {}, False, P.mean(axis=0),
                                  FitnessPeak.unknown())
    t0 = time.perf_counter()
    tree = NearestIndex(Q)
    surface = None
    if mesh is not None and (cfg.surface_refine or (cfg.ray_refine and viewpoint is not None)):
        surface = MeshSurface.of(mesh)
    M = MN = MR = MD = None
    if measured_pts is not None:
        M = _check("measured points", measured_pts, 0)
        finite = np.isfinite(M).all(axis=1)
        if measured_returns is not None:
            MR = np.asarray(measured_returns, dtype=float)
            if MR.shape != (len(M),) or not (np.isfinite(MR) & (MR >= 1)).all():
                raise InputError(f"measured_returns must be {len(M)} frame counts of at least "
                                 f"1, got shape {MR.shape}")
            MR = MR[finite]
        if measured_neighbours is not None:
            MN = np.asarray(measured_neighbours, dtype=float)
            if MN.ndim != 3 or MN.shape[0] != len(M) or MN.shape[2] != 3:
                raise InputError(f"measured_neighbours must be (K, k, 3) for {len(M)} measured "
                                 f"points, got shape {MN.shape}")
            if measured_neighbour_rays is not None:
                MD = np.asarray(measured_neighbour_rays, dtype=float)
                if MD.shape != MN.shape:
                    raise InputError(f"measured_neighbour_rays must be {MN.shape} like the "
                                     f"measured neighbours, got shape {MD.shape}")
                MD = MD[finite]
            MN = MN[finite]
        M = M[finite]
    # the scene's ICP levels, shared by the local ICP of every start below (the refinements'
    # ICP centres other model samples, so it gains nothing there)
    pyramid = ScenePyramid(Q)
    trails = _Trails(P, cfg.global_init.same_pose_m)
    local_fit = _local(P, N, Q, cfg, T0, viewpoint, pyramid, trails.recorder())
    trails.keep(local_fit)
    fit, Pv, Nv, unc = _polish(local_fit, P, N, Q, cfg, viewpoint, resample, surface, M, MN, MR,
                               MD)
    t1 = time.perf_counter()
    best = _finish(fit, Pv, Nv, tree, cfg, cfg.backend, False, {"local": (t1 - t0) * 1e3},
                   viewpoint, unc)
    mode = cfg.global_init.mode
    if mode == "never":
        return best
    if mode == "fallback":
        ok = accept(best) if accept is not None else best.fitness >= FALLBACK_MIN_FITNESS
        if ok:
            return best
    best_rough = -1.0
    # an unrefined candidate has no ray information: unknown, where the refinement would run
    rough_uncertainty = Uncertainty.unknown() if _rays_due(surface, cfg, viewpoint) else None
    log.info("local result fitness %.3f; global search (mode %s)", best.fitness, mode)
    spent_ms: list[float] = []  # by the searches so far
    repeats = 0
    for source, T_g in _global_starts(P, N, Q, cfg.global_init, viewpoint, spent_ms,
                                     vertical):
        fit = _local(P, N, Q, cfg, T_g, viewpoint, pyramid, trails.recorder())
        if fit.stopped or trails.seen(fit.T):
            repeats += 1
            log.debug("%s start: the local ICP %s a pose already judged", source,
                      "headed for" if fit.stopped else "ended at")
            continue
        trails.keep(fit)
        rough_fitness = _fitness_of(fit.T, P, N, tree, cfg, viewpoint)
        log.debug("%s start: fitness %.3f after the local ICP", source, rough_fitness)
        # refine the promising candidates, and always the best so far (a model seen from one
        # side, such as a 360-degree scan, never reaches a high fitness)
        polish = rough_fitness >= cfg.global_init.polish_min_fitness or rough_fitness > best_rough
        best_rough = max(best_rough, rough_fitness)
        if polish:
            fit, Pv, Nv, unc = _polish(fit, P, N, Q, cfg, viewpoint, resample, surface, M, MN,
                                       MR, MD)
            cand = _finish(fit, Pv, Nv, tree, cfg, f"{source}+{cfg.backend}", True,
                           best.timings_ms, viewpoint, unc)
        else:  # judged as it is: the rough figures are the candidate's
            cand = _finish(fit, P, N, tree, cfg, f"{source}+{cfg.backend}", True,
                           best.timings_ms, viewpoint, rough_uncertainty)
        if _better(cand, best, accept):
            best = cand
        if accept is not None and accept(best):
            break
    if repeats:
        log.info("global search: %d starts met a pose already judged (not judged again)",
                 repeats)
    # the time since the local result: the searches that gave the starts, the figures of the
    # result kept, and everything else done with the starts (ICP, refinements, judging; the
    # local result's own figures with them), so that the four keys add up to the call's time
    search_ms = sum(spent_ms)
    refine_ms = ((time.perf_counter() - t1) * 1e3 - search_ms
                 - best.timings_ms.get("quality", 0.0))
    return dataclasses.replace(best, timings_ms=dict(best.timings_ms, **{"global": search_ms},
                                                    refine=refine_ms))


class _Trails:
    """The poses the local ICP passed through (after each level) on its way to each pose
    already judged, so that a start heading for one of them is not fitted and judged again.

    Two poses are the same when no model sample P lies more than ``tolerance_m`` (m) apart
    between them; a tolerance of 0 turns the check off. A start whose pose after a level is
    the same as a judged start's after that level goes on through the same finer levels from
    the same place, so its fit is stopped there (``LocalFit.stopped``); one that ends at a
    judged pose (``seen``) is not judged again either.
    """

    def __init__(self, P: np.ndarray, tolerance_m: float) -> None:
        self.P, self.tolerance_m = P, tolerance_m
        self.trails: list[list[np.ndarray]] = []  # one per judged start: its levels' poses
        self._current: list[np.ndarray] = []

    def _same(self, A: np.ndarray, B: np.ndarray) -> bool:
        return (self.tolerance_m > 0 and np.isfinite(A).all() and np.isfinite(B).all()
                and _step_size(A, B, self.P) <= self.tolerance_m)

    def recorder(self) -> Callable[[int, np.ndarray], bool]:
        """``after_level`` for the next start's fit: records its poses and says whether the
        pose after level k is one a judged start had after level k."""
        self._current = current = []

        def after_level(k: int, T: np.ndarray) -> bool:
            current.append(T)
            return any(len(t) > k + 1 and self._same(t[k], T) for t in self.trails)

        return after_level

    def seen(self, T: np.ndarray) -> bool:
        """Whether the final pose T is one already judged."""
        return any(self._same(t[-1], T) for t in self.trails)

    def keep(self, fit: LocalFit) -> None:
        """Record the last start's fit as judged (its levels' poses, then its final pose)."""
        self.trails.append([*self._current, fit.T])

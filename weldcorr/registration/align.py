"""``align``: local robust ICP from the nominal pose, then the global search when needed.

``align(model, observation, cfg, accept)`` fits a ``ModelView`` (the part's samples and mesh)
to an ``Observation`` (what the camera saw): the local ICP from the nominal pose, polished
(visibility, then the mesh refinements: ``polish.py``) and judged (``judge.py``); when the
gates (``accept``) refuse it, the global search's starts (the planar search, FPFH + RANSAC,
turns about the table's normal), each fitted, polished and judged the same way. The better
result is returned.

The search is left out where the local result is refused only for codes of
``global_init.skip_codes`` (the data hold it loosely: another start cannot change what the
camera measured), and stops beginning searches and starts after ``global_init.max_search_s``;
``RegistrationResult.search`` says which (``SearchState``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Collection, Iterator

import numpy as np

from weldcorr.config.registration import RegistrationConfig
from weldcorr.errors import InputError
from weldcorr.model_view import ModelView
from weldcorr.neighbours import NearestIndex
from weldcorr.observation import Observation
from weldcorr.registration.global_init import global_candidates, yaw_starts
from weldcorr.registration.judge import Accept, better, finish, rough_fitness
from weldcorr.registration.native import LocalFit, ScenePyramid, register_native
from weldcorr.registration.planar import planar_starts
from weldcorr.registration.polish import Polished, Problem, polish, step_size
from weldcorr.registration.result import (
    Constraint,
    FitnessPeak,
    GlobalSearch,
    RegistrationResult,
    SearchState,
)
from weldcorr.registration.surface import MeshSurface
from weldcorr.registration.uncertainty import Uncertainty

log = logging.getLogger(__name__)

__all__ = ["Accept", "FALLBACK_MIN_FITNESS", "Refusals", "align"]

#: The refusal codes of a result (``weldcorr.reasons.ReasonCode`` values; empty: accepted).
Refusals = Callable[[RegistrationResult], Collection[str]]

#: Without an ``accept`` callback, 'fallback' mode tries the global search below this fitness.
FALLBACK_MIN_FITNESS = 0.6


def _start(T_init: np.ndarray | None) -> np.ndarray:
    T0 = np.eye(4) if T_init is None else np.asarray(T_init, dtype=float)
    if T0.shape != (4, 4) or not np.isfinite(T0).all():
        raise InputError("T_init must be a finite 4x4 matrix")
    return T0


def _problem(model: ModelView, observation: Observation, cfg: RegistrationConfig) -> Problem:
    """The model samples (at most ``local.max_model_points``, a fixed draw), the scene, and
    the mesh surface where a mesh step will run."""
    P, N = model.points, model.normals
    if len(P) > cfg.local.max_model_points:
        pick = np.random.default_rng(0).choice(len(P), cfg.local.max_model_points,
                                               replace=False)
        P, N = P[pick], N[pick]
    viewpoint = observation.viewpoint
    surface = None
    if model.mesh is not None and (cfg.surface.enabled
                                   or (cfg.rays.enabled and viewpoint is not None)):
        surface = MeshSurface.of(model.mesh)
    return Problem(P, N, observation.points, viewpoint, surface, observation.ray_points,
                   model.resample, cfg, observation.inflation, observation.sensor)


def _nothing(pb: Problem) -> RegistrationResult:
    """The result of a scene with too few points to register: fails every gate."""
    log.warning("scene has %d finite points: nothing to register", len(pb.Q))
    cfg = pb.cfg
    return RegistrationResult(np.full((4, 4), np.nan), 0.0, float("nan"),
                              Constraint.unknown(cfg.quality.weak_constraint),
                              cfg.local.backend, 0, False, {}, False, pb.P.mean(axis=0),
                              FitnessPeak.unknown())


def align(model: ModelView, observation: Observation, config: RegistrationConfig | None = None,
          accept: Accept | None = None, T_init: np.ndarray | None = None,
          refusals: Refusals | None = None) -> RegistrationResult:
    """Find the correction C (4x4, base frame, metres; measured = C . nominal) of a part.

    The local robust ICP runs first from ``T_init`` (identity); the global search runs when
    ``config.global_init.mode`` is 'always', or is 'fallback' and the gates refuse the local
    result: ``refusals(result)`` (its refusal codes; ``accept`` is then "no codes" unless
    given) or ``accept(result)`` is false (without either: fitness below
    ``FALLBACK_MIN_FITNESS``). With ``refusals``, a local result refused only for codes of
    ``global_init.skip_codes`` is returned without a search. The better result is
    returned. With the camera centre (``observation.viewpoint``) model points facing away from
    the camera stay out of the fit, samples hidden at the found pose are dropped before a final
    refinement (or drawn afresh by ``model.resample``), unmeasurable points stay out of fitness
    and RMSE; with a mesh (``model.mesh``) the fit ends with the scene-to-surface refinement
    and, with a viewpoint, the refinement along the camera's rays on ``observation.rays``.
    Raises ``InputError`` for malformed input.
    """
    cfg = config or RegistrationConfig()
    if accept is None and refusals is not None:
        def accept(result: RegistrationResult) -> bool:
            return not refusals(result)
    T0 = _start(T_init)
    pb = _problem(model, observation, cfg)
    if len(pb.Q) < 10:
        return _nothing(pb)
    t0 = time.perf_counter()
    search = _Search(pb, NearestIndex(pb.Q), accept)
    done = search.polished(search.fit(T0))
    t1 = time.perf_counter()
    best = finish(done, search.tree, pb, cfg.local.backend, False, {"local": (t1 - t0) * 1e3})
    mode = cfg.global_init.mode
    if mode == "never":
        return best
    if mode == "fallback":
        codes = None if refusals is None else {str(c) for c in refusals(best)}
        ok = (not codes if codes is not None else accept(best) if accept is not None
              else best.fitness >= FALLBACK_MIN_FITNESS)
        if ok:
            return best
        skip = set(cfg.global_init.skip_codes)
        if codes and skip and codes <= skip:
            log.info("global search skipped: the local result (fitness %.3f) is refused only "
                     "as %s: the data hold it loosely, another start cannot help",
                     best.fitness, ", ".join(sorted(codes)))
            return dataclasses.replace(best, search=GlobalSearch(SearchState.SKIPPED))
    log.info("local result fitness %.3f; global search (mode %s)", best.fitness, mode)
    return search.global_search(best, observation.up, t1)


class _Search:
    """The fits of one registration: the local ICP of each start on one shared scene pyramid,
    the poses already judged (``_Trails``), the polish and the judging of each."""

    def __init__(self, pb: Problem, tree: NearestIndex, accept: Accept | None) -> None:
        self.pb, self.tree, self.accept = pb, tree, accept
        # the scene's ICP levels, shared by the local ICP of every start (the refinements'
        # ICP centres other model samples, so it gains nothing there)
        self.pyramid = ScenePyramid(pb.Q)
        self.trails = _Trails(pb.P, pb.cfg.global_init.same_pose_m)

    def fit(self, T_start: np.ndarray) -> LocalFit:
        """The configured backend's local ICP from ``T_start``."""
        pb, cfg = self.pb, self.pb.cfg
        if cfg.local.backend == "native":
            return register_native(pb.P, pb.N, self.pyramid, cfg.local, cfg.solver, T_start,
                                   pb.viewpoint, self.trails.recorder())
        from weldcorr.registration import backends

        run = (backends.register_open3d if cfg.local.backend == "open3d"
               else backends.register_small_gicp)
        return run(pb.P, pb.N, pb.Q, cfg.local, cfg.solver, T_start)

    def polished(self, fit: LocalFit, refine: bool = True) -> Polished:
        """``fit`` recorded as judged, and polished (unless ``refine`` is false: then it is
        judged as it is)."""
        self.trails.keep(fit)
        pb = self.pb
        if refine:
            return polish(fit, pb)
        # an unrefined candidate has no ray information: unknown, where the refinement would run
        return Polished(fit, pb.P, pb.N, Uncertainty.unknown() if pb.rays_due
                        else Uncertainty.not_checked())

    def global_search(self, best: RegistrationResult, up: np.ndarray,
                      t1: float) -> RegistrationResult:
        """The best of ``best`` (the local result, judged by ``t1``) and the global starts'
        results; stops at the first the gates accept."""
        pb, accept = self.pb, self.accept
        best_rough, spent_ms, repeats = -1.0, [], 0  # spent_ms: by the searches so far
        clock = _Clock(pb.cfg.global_init.max_search_s)
        fitted, found = 0, False
        for source, T_g in _global_starts(pb, up, spent_ms, clock):
            if clock.over():
                break
            fitted += 1
            fit = self.fit(T_g)
            if fit.stopped or self.trails.seen(fit.T):
                repeats += 1
                log.debug("%s start: the local ICP %s a pose already judged", source,
                          "headed for" if fit.stopped else "ended at")
                continue
            rough = rough_fitness(fit, self.tree, pb)
            log.debug("%s start: fitness %.3f after the local ICP", source, rough)
            # refine the promising candidates, and always the best so far (a model seen from
            # one side, such as a 360-degree scan, never reaches a high fitness)
            promising = rough >= pb.cfg.global_init.polish_min_fitness
            # out of time, only a promising start is still refined (the search ends after it)
            refine = promising or (rough > best_rough and not clock.over())
            best_rough = max(best_rough, rough)
            cand = finish(self.polished(fit, refine), self.tree, pb,
                          f"{source}+{pb.cfg.local.backend}", True, best.timings_ms)
            if better(cand, best, accept):
                best = cand
            if accept is not None and accept(best):
                found = True
                break
        if repeats:
            log.info("global search: %d starts met a pose already judged (not judged again)",
                     repeats)
        spent_s = clock.spent_s()
        cut = clock.cut and not found
        if cut:
            log.warning("global search cut after %.2f CPU s (global_init.max_search_s %g s): "
                        "%d starts fitted, starts left untried", spent_s, clock.budget_s, fitted)
        else:
            log.info("global search done in %.2f CPU s: %d starts fitted", spent_s, fitted)
        report = GlobalSearch(SearchState.CUT if cut else SearchState.DONE, fitted,
                              spent_s, clock.budget_s)
        # the time since the local result: the searches that gave the starts, the figures of
        # the result kept, and everything else done with the starts (ICP, refinements,
        # judging), so that the four keys add up to the call's time
        search_ms = sum(spent_ms)
        refine_ms = ((time.perf_counter() - t1) * 1e3 - search_ms
                     - best.timings_ms.get("quality", 0.0))
        return dataclasses.replace(best, timings_ms=dict(best.timings_ms,
                                                         **{"global": search_ms},
                                                         refine=refine_ms), search=report)


class _Clock:
    """The global search's time budget: ``over()`` once the search has used ``budget_s`` (0:
    none) of this thread's CPU time (``time.thread_time``), which also marks it ``cut``. CPU
    time, not wall-clock time: the same capture tries the same starts on a loaded machine
    (where other work would stretch the wall-clock time); on an idle one they are about the
    same (the search's multi-threaded parts, Open3D's RANSAC and normals, count only with
    the calling thread's share)."""

    def __init__(self, budget_s: float) -> None:
        self.start, self.budget_s = time.thread_time(), float(budget_s)
        self.deadline = self.start + budget_s if budget_s > 0 else None
        self.cut = False

    def spent_s(self) -> float:
        """CPU seconds the search has used so far."""
        return time.thread_time() - self.start

    def over(self) -> bool:
        if self.deadline is not None and time.thread_time() >= self.deadline:
            self.cut = True
        return self.cut


def _global_starts(pb: Problem, up: np.ndarray, spent_ms: list[float],
                   clock: _Clock) -> Iterator[tuple[str, np.ndarray]]:
    """The global search's starts for the local ICP, best bets first, each search run only
    when the starts before it did not do and the ``clock`` is not over: ("planar" | "ransac" |
    "yaw", 4x4 correction). Each search's time goes onto ``spent_ms``."""
    P, N, Q, gi, pl = pb.P, pb.N, pb.Q, pb.cfg.global_init, pb.cfg.planar
    searches: list[tuple[str, Callable[[], list[np.ndarray]]]] = []
    if pl.enabled:  # the part slid and turned on its table
        searches.append(("planar", lambda: planar_starts(
            P, Q, pl.starts, pl.yaw_range_deg, pl.yaw_step_deg, pl.cell_m, up)))
    searches.append(("ransac", lambda: global_candidates(P, N, Q, gi, pb.viewpoint,
                                                         clock.deadline)))
    searches.append(("yaw", lambda: yaw_starts(P.mean(axis=0), gi.yaw_starts_deg, up)))
    for source, search in searches:
        if clock.over():
            return
        t0 = time.perf_counter()
        starts = search()
        ms = (time.perf_counter() - t0) * 1e3
        log.info("global search (%s): %d starts in %.0f ms", source, len(starts), ms)
        spent_ms.append(ms)
        for T in starts:
            yield source, T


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
                and step_size(A, B, self.P) <= self.tolerance_m)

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

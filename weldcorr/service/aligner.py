"""Where the pose pipeline runs: in a child process (``[worker] isolation = "process"``, the
default) or on the runtime's worker thread (``"thread"``).

The pipeline's native calls (Open3D normals and ray casts, KD-tree queries, parts of NumPy) hold
Python's GIL for up to tens of milliseconds each; on a thread of the service's own process they
stall the event loop, and ``/health`` and ``/status`` wait behind an alignment. A child process
(started with ``spawn``: nothing of the parent's threads or locks is copied) holds its own copy of
the cell's models and pipelines, so the service's process only sends frames and receives results.
The child is started at service start and warmed up there; it ends with the service (on Linux
also when the service is killed: ``PR_SET_PDEATHSIG``). Preview pictures are drawn in a second
child, started at the first picture (matplotlib holds the GIL while it draws). A child that dies
(a crash in native code) fails that one alignment with an error naming it, and the next
alignment starts a new one.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import sys
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

import numpy as np

from weldcorr.config.cell import CellConfig
from weldcorr.errors import WeldcorrError

log = logging.getLogger(__name__)


class Aligner(Protocol):
    def warm_up(self, T_base_camera: np.ndarray | None) -> None: ...
    def run(self, part: str, frames: list[np.ndarray], T_base_camera: np.ndarray,
            retry: bool) -> Any: ...
    def cached_samples(self) -> dict[str, int]: ...
    def preview_png(self, result: Any) -> bytes: ...
    def close(self) -> None: ...


class AlignerStoppedError(WeldcorrError):
    """The alignment process ended during an alignment (nothing was sent)."""

    http_status = 500


class _Cell:
    """The models and pipelines of one cell, in whichever process aligns."""

    def __init__(self, cfg: CellConfig, models: dict[str, Any] | None = None) -> None:
        from weldcorr.assembly import model_path, pipeline_for, retry_pipeline_for
        from weldcorr.part_model import PartModel

        self.pipelines = {n: pipeline_for(cfg, n) for n in cfg.parts}
        self.retry_pipelines = {n: retry_pipeline_for(cfg, n) for n in cfg.parts}
        self.models = models if models is not None else {
            n: PartModel.load(model_path(pc), units=pc.units) for n, pc in cfg.parts.items()}

    def warm_up(self, T: np.ndarray | None) -> None:
        """Import the registration stack and sample each model for a known calibration, with
        the intrinsics the pipeline will use on a capture of the configured camera."""
        import weldcorr.registration  # noqa: F401 - the import is the point

        if T is None:
            return
        T = np.asarray(T, dtype=np.float64)
        for name, model in self.models.items():
            cfg = self.pipelines[name]
            try:
                model.samples(cfg.model, T, _capture_intrinsics(model, T, cfg))
            except Exception as exc:  # noqa: BLE001 - a warm-up never fails the service
                log.warning("warm-up of part %s failed: %s", name, exc)

    def cached_samples(self) -> dict[str, int]:
        """How many visible-surface sample sets each model holds (warm-up and later hits)."""
        return {name: len(getattr(m, "_cache", {})) for name, m in self.models.items()}

    def run(self, part: str, frames: list[np.ndarray], T: np.ndarray, retry: bool) -> Any:
        from weldcorr.pipeline import run_alignment

        pipelines = self.retry_pipelines if retry else self.pipelines
        return run_alignment(self.models[part], frames, T, pipelines[part])


def _capture_intrinsics(model: Any, T: np.ndarray, cfg: Any):
    """The intrinsics ``observe`` gives a capture of the configured camera (``cfg``: the
    part's ``PipelineConfig``) from ``T``: the configured ones, or those of the grid of every
    k-th row and column where the part's region holds more than ``[filters.budget] pixels``
    (``weldcorr.observe_budget.grid_for``), the key the model's samples are cached under."""
    from weldcorr.filters.roi import roi_bounds
    from weldcorr.observe_budget import grid_for
    from weldcorr.part_model import intrinsics_for

    K = intrinsics_for(cfg.model.camera)
    roi = cfg.filters.roi
    box = roi_bounds(np.stack(model.bounds()), roi.margin_m) if roi.enabled else None
    decimated = grid_for((K.height, K.width), T, box, cfg, K)
    return K if decimated is None else intrinsics_for(decimated[1].model.camera)


class ThreadAligner:
    """The pipeline on the caller's thread (the runtime's worker)."""

    def __init__(self, cfg: CellConfig, models: dict[str, Any]) -> None:
        self._cell = _Cell(cfg, models)

    def warm_up(self, T_base_camera: np.ndarray | None) -> None:
        self._cell.warm_up(T_base_camera)

    def run(self, part: str, frames: list[np.ndarray], T_base_camera: np.ndarray,
            retry: bool) -> Any:
        return self._cell.run(part, frames, T_base_camera, retry)

    def cached_samples(self) -> dict[str, int]:
        return self._cell.cached_samples()

    def preview_png(self, result: Any) -> bytes:
        return result.preview_png()

    def close(self) -> None:
        pass


# --- the child process -------------------------------------------------------------------------
_child: _Cell | None = None


def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGKILL))  # PDEATHSIG
    if os.getppid() != parent:  # the service ended while this process was starting
        os._exit(1)


def _child_init(cfg: CellConfig, parent: int) -> None:
    global _child
    _die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the service's to handle
    _child = _Cell(cfg)


def _child_warm_up(T: np.ndarray | None) -> None:
    assert _child is not None
    _child.warm_up(T)


def _preview_args(result: Any) -> tuple:
    """What ``AlignmentResult.preview_png`` draws, as plain arrays and strings."""
    return (result.scene_points, result.model_points, result.corrected_model_points(),
            list(result.summary_lines()), None, result.table_normal)


def _child_render(args: tuple) -> bytes:
    from weldcorr.preview import render_preview

    scene, nominal, corrected, lines, path, up = args
    return render_preview(scene, nominal, corrected, lines, path, up=up)


def _preview_init(parent: int) -> None:
    _die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _child_cached() -> dict[str, int]:
    assert _child is not None
    return _child.cached_samples()


def _portable(result: Any) -> Any:
    """The result with its reasons as JSON (typed reasons hold read-only mappings, which do not
    pickle); :func:`_restored` turns them back."""
    reasons = [("reason", r.as_json()) if hasattr(r, "as_json") else ("text", r)
               for r in result.reasons]
    result.reasons = reasons
    return result


def _restored(result: Any) -> Any:
    out = []
    for kind, value in result.reasons:
        if kind == "reason":
            from weldcorr.reasons import Reason

            out.append(Reason.from_json(value))
        else:
            out.append(value)
    result.reasons = out
    return result


def _child_run(part: str, frames: list[np.ndarray], T: np.ndarray, retry: bool) -> Any:
    assert _child is not None
    return _portable(_child.run(part, frames, T, retry))


class ProcessAligner:
    """The pipeline in one child process holding the cell's models (see the module's text)."""

    def __init__(self, cfg: CellConfig) -> None:
        self._cfg = cfg
        self._lock = threading.Lock()
        self._pool = self._new_pool()
        self._previews: ProcessPoolExecutor | None = None  # started at the first picture

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_child_init, initargs=(self._cfg, os.getpid()))

    def warm_up(self, T_base_camera: np.ndarray | None) -> None:
        try:
            self._pool.submit(_child_warm_up, T_base_camera).result()
        except Exception as exc:  # noqa: BLE001 - a warm-up never fails the service
            log.warning("warm-up of the alignment process failed: %s", exc)

    def run(self, part: str, frames: list[np.ndarray], T_base_camera: np.ndarray,
            retry: bool) -> Any:
        with self._lock:
            pool = self._pool
        try:
            return _restored(pool.submit(_child_run, part, frames, T_base_camera, retry).result())
        except BrokenProcessPool:
            with self._lock:
                if self._pool is pool:
                    self._pool = self._new_pool()
            pool.shutdown(wait=False, cancel_futures=True)
            log.error("the alignment process ended during an alignment of part %s; a new one "
                      "is started", part)
            raise AlignerStoppedError("the alignment process ended during the alignment (a crash "
                                 "in native code?); nothing was sent; align again") from None

    def cached_samples(self) -> dict[str, int]:
        return self._pool.submit(_child_cached).result()

    def preview_png(self, result: Any) -> bytes:
        """The picture, drawn in a process of its own (matplotlib holds the GIL while it
        draws, and an alignment must not wait behind a picture)."""
        with self._lock:
            if self._previews is None:
                self._previews = ProcessPoolExecutor(
                    1, mp_context=multiprocessing.get_context("spawn"),
                    initializer=_preview_init, initargs=(os.getpid(),))
            pool = self._previews
        try:
            return pool.submit(_child_render, _preview_args(result)).result()
        except BrokenProcessPool:
            with self._lock:
                if self._previews is pool:
                    self._previews = None  # the next picture starts a new one
            pool.shutdown(wait=True, cancel_futures=True)  # its queues and pipes, now
            log.error("the preview process ended while drawing a picture; a new one is started "
                      "for the next")
            raise

    def close(self) -> None:
        with self._lock:
            self._pool.shutdown(wait=True, cancel_futures=True)
            if self._previews is not None:
                self._previews.shutdown(wait=True, cancel_futures=True)


def make_aligner(cfg: CellConfig, models: dict[str, Any]) -> Aligner:
    if cfg.worker.isolation == "process":
        return ProcessAligner(cfg)
    return ThreadAligner(cfg, models)

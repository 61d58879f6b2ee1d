"""One cell at run time: the camera, the record, the controller link and the alignment worker.

Built by the app's lifespan (never at import). Captures and alignments run on one worker thread
(the event loop stays free); at most one runs at a time and ``api.alignment_queue`` more may
wait, others get BusyError (HTTP 429). A send is guarded by an atomic claim in the store, so an
alignment's correction is written at most once, and only when accepted and fresh.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from weldcorr.config.cell import (
    CellConfig,
    model_path,
    pipeline_for,
    retry_pipeline_for,
    validate_cell,
)
from weldcorr.errors import BusyError, ConfigError, ConflictError, InputError, NotFoundError
from weldcorr.service.auth import Principal, TokenTable, generated_token
from weldcorr.service.controller import ControllerLink, controller_error
from weldcorr.service.store import Store
from weldcorr.sources import CameraSource, open_source
from weldcorr.sources.base import check_frames

log = logging.getLogger(__name__)
T = TypeVar("T")


class CellRuntime:
    """Everything one cell's service needs, created at start and closed at stop."""

    def __init__(self, cfg: CellConfig, source: CameraSource | None = None) -> None:
        validate_cell(cfg, load_models=False)  # the models are loaded just below
        self.cfg = cfg
        self.pipelines = {name: pipeline_for(cfg, name) for name in cfg.parts}
        self.retry_pipelines = {name: retry_pipeline_for(cfg, name) for name in cfg.parts}
        self.store = Store(cfg.data_dir)  # holds the data folder (one service per folder)
        try:
            self._start(cfg, source)
        except BaseException:  # a failed start leaves the folder free for the next one
            if getattr(self, "source", None) is not None and source is None:
                self.source.close()
            self.store.close()
            raise

    def _start(self, cfg: CellConfig, source: CameraSource | None) -> None:
        if self.store.interrupted_sends:
            log.warning("%d send(s) were cut off by a stop; recorded as not sent",
                        self.store.interrupted_sends)
        self.calibration: np.ndarray | None = None
        if cfg.calibration is not None:
            from weldcorr.calibration import load_calibration

            self.calibration = load_calibration(cfg.calibration)
        tokens = list(cfg.api.tokens) or [generated_token(cfg.data_dir)]
        self.tokens = TokenTable(tokens)
        self.source = source if source is not None else open_source(cfg)
        self.controller = ControllerLink(cfg.controller)
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="weldcorr-align")
        self._preview_worker = ThreadPoolExecutor(1, thread_name_prefix="weldcorr-preview")
        self._previews: dict[int, Future[Path | None]] = {}
        # Loaded now (a bad model fails the start, not the first alignment) and warmed up on the
        # worker, so the first alignment does not pay for imports and the visible-surface samples.
        self._models: dict[str, Any] = {name: self._load_model(name) for name in cfg.parts}
        self._worker.submit(self._warm_up)
        self._results: dict[int, Any] = {}  # alignment results whose picture is not drawn yet
        self._busy: list[tuple[str, float]] = []
        self._send_lock = asyncio.Lock()  # checks, claim and write of one send at a time

    def close(self) -> None:
        self._worker.shutdown(wait=True, cancel_futures=True)
        self._preview_worker.shutdown(wait=True, cancel_futures=True)
        self.source.close()
        self.store.close()

    # admission --------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        return bool(self._busy)

    @contextmanager
    def _admit(self, what: str) -> Iterator[None]:
        """Admit one job (runs on the event loop thread, so no lock is needed)."""
        if len(self._busy) > self.cfg.api.alignment_queue:
            running, since = self._busy[0]
            raise BusyError(
                f"the cell is busy: {running} running for {time.time() - since:.1f} s; one "
                "alignment runs at a time, retry when it has finished")
        entry = (what, time.time())
        self._busy.append(entry)
        try:
            yield
        finally:
            self._busy.remove(entry)

    async def _run(self, fn: Callable[..., T], *args: Any) -> T:
        return await asyncio.get_running_loop().run_in_executor(self._worker, fn, *args)

    # capture ----------------------------------------------------------------------------------
    def _capture_job(self, who: str, n: int) -> int:
        cap = self.source.capture(n)
        return self.store.add_capture(requested_by=who, source=self.source.name,
                                      frames=cap.frames, T_base_camera=cap.T_base_camera,
                                      meta=cap.meta)

    def _more_job(self, who: str, cid: int, n: int) -> int:
        """A new capture: capture ``cid``'s frames and ``n`` more of the same scene."""
        first = self.store.frames(cid)
        cap = self.source.more(n)  # type: ignore[attr-defined] - checked by _retry_frames
        for i, f in enumerate(cap.frames):  # a camera that replays frames adds no information
            if any(np.array_equal(f, g, equal_nan=True) for g in first):
                raise InputError(f"{self.source.name}: more frame {i} repeats a frame of capture "
                                 f"{cid}; not a new frame of the scene")
        frames = check_frames([*first, *cap.frames], f"{self.source.name} (capture {cid} + more)")
        T = cap.T_base_camera if cap.T_base_camera is not None else self.capture_row(cid)[
            "T_base_camera"]
        meta = {**cap.meta, "extends_capture": cid, "frames_added": len(cap.frames)}
        new = self.store.add_capture(requested_by=who, source=self.source.name, frames=frames,
                                     T_base_camera=T, meta=meta)
        log.info("capture %d: the %d frames of capture %d and %d more from %s for %s", new,
                 len(first), cid, len(cap.frames), self.source.name, who)
        return new

    async def capture(self, who: Principal, n: int | None) -> dict[str, Any]:
        n = n or self.cfg.camera.frames
        with self._admit(f"capture of {n} frames for {who.name}"):
            cid = await self._run(self._capture_job, who.name, n)
        log.info("capture %d: %d frames from %s for %s", cid, n, self.source.name, who.name)
        return self.capture_row(cid)

    def capture_row(self, cid: int) -> dict[str, Any]:
        row = self.store.capture(cid)
        if row is None:
            raise NotFoundError(f"capture {cid} does not exist")
        return row

    # alignment --------------------------------------------------------------------------------
    def part_name(self, part: str | None) -> str:
        name = part or self.cfg.default_part or next(iter(self.cfg.parts))
        if name not in self.cfg.parts:
            known = ", ".join(self.cfg.parts)
            raise NotFoundError(f"part {name!r} is not configured; parts: {known}")
        return name

    def _load_model(self, part: str) -> Any:
        from weldcorr.pipeline import PartModel

        pc = self.cfg.parts[part]
        try:
            return PartModel.load(model_path(pc), units=pc.units)
        except InputError as exc:
            raise ConfigError(f"parts.{part}.model: {exc}") from None

    def _warm_up(self) -> None:
        """Import the registration stack and sample each model for a known calibration."""
        import weldcorr.registration  # noqa: F401 - the import is the point
        from weldcorr.part_model import intrinsics_for

        T = self.calibration if self.calibration is not None else getattr(
            self.source, "T_base_camera", None)
        if T is None:
            return
        for name, model in self._models.items():
            cfg = self.pipelines[name].model
            try:
                model.samples(cfg, np.asarray(T, dtype=np.float64), intrinsics_for(cfg.camera))
            except Exception as exc:  # noqa: BLE001 - a warm-up never fails the service
                log.warning("warm-up of part %s failed: %s", name, exc)

    def _model(self, part: str) -> Any:
        return self._models[part]

    def _align_job(self, who: str, cid: int, part: str) -> int:
        """Align capture ``cid``; one that extends another (a cycle's retry) is judged under the
        ``[retry]`` limits, however it is asked for."""
        from weldcorr.pipeline import run_alignment

        cap = self.capture_row(cid)
        frames = self.store.frames(cid)
        if self.calibration is not None:
            T_base_camera = self.calibration
        elif cap["T_base_camera"] is not None:
            T_base_camera = np.asarray(cap["T_base_camera"], dtype=np.float64)
        else:
            raise InputError(f"capture {cid} has no T_base_camera and the cell has no calibration")
        pipelines = self.retry_pipelines if "extends_capture" in cap["meta"] else self.pipelines
        result = run_alignment(self._model(part), frames, T_base_camera, pipelines[part])
        data = result.to_json()
        aid = self.store.add_alignment(capture_id=cid, part=part, requested_by=who, result=data)
        self._results[aid] = result
        log.info("alignment %d of capture %d (%s) for %s: accepted=%s reasons=%s kuka=%s",
                 aid, cid, part, who, data["accepted"], data["reasons"],
                 data["correction"]["kuka"])
        return aid

    def _schedule_preview(self, aid: int) -> None:
        """Draw alignment ``aid``'s picture on the preview thread (after any send, so that a
        PLC cycle's write to the robot does not compete with matplotlib for the CPU)."""
        result = self._results.pop(aid, None)
        if result is None:
            return
        for done in [k for k, f in self._previews.items() if f.done()]:
            del self._previews[done]
        self._previews[aid] = self._preview_worker.submit(self._preview_job, aid, result)

    def _preview_job(self, aid: int, result: Any) -> Path | None:
        path = self.store.data_dir / "previews" / f"{aid:06d}.png"
        try:
            path.write_bytes(result.preview_png())
        except Exception:  # noqa: BLE001 - a missing picture must not break the record
            log.exception("preview of alignment %d failed", aid)
            return None
        self.store.set_preview(aid, path)
        return path

    async def align(self, who: Principal, cid: int, part: str | None) -> dict[str, Any]:
        name = self.part_name(part)
        self.capture_row(cid)
        with self._admit(f"alignment of capture {cid} for {who.name}"):
            aid = await self._run(self._align_job, who.name, cid, name)
        self._schedule_preview(aid)
        return self.alignment_row(aid)

    def alignment_row(self, aid: int) -> dict[str, Any]:
        row = self.store.alignment(aid)
        if row is None:
            raise NotFoundError(f"alignment {aid} does not exist")
        return row

    async def preview(self, aid: int, wait_s: float = 30.0) -> Path:
        row = self.alignment_row(aid)
        self._schedule_preview(aid)
        fut = self._previews.get(aid)
        if fut is not None and not fut.done():
            await asyncio.wait_for(asyncio.wrap_future(fut), wait_s)
            row = self.alignment_row(aid)
        if not row["preview"] or not Path(row["preview"]).is_file():
            raise NotFoundError(f"alignment {aid} has no preview picture")
        return Path(row["preview"])

    async def cycle(self, who: Principal, n: int | None, part: str | None,
                    send: bool) -> dict[str, Any]:
        """Capture, align and (when asked and accepted) send, in one call."""
        n = n or self.cfg.camera.frames
        name = self.part_name(part)
        aids: list[int] = []
        rounds: list[dict[str, Any]] = []
        try:
            with self._admit(f"cycle ({name}) for {who.name}"):
                cid = await self._run(self._capture_job, who.name, n)
                aid = await self._run(self._align_job, who.name, cid, name)
                aids.append(aid)
                for _ in range(self.cfg.retry.rounds):
                    more = self._retry_frames(aid)
                    if not more:
                        break
                    log.info("cycle: alignment %d of capture %d was refused only as uncertain; "
                             "%d more frames of the same scene", aid, cid, more)
                    try:
                        new = await self._run(self._more_job, who.name, cid, more)
                    except InputError as exc:  # no more frames to be had: the refusal stands
                        log.warning("cycle: no retry of alignment %d: %s", aid, exc)
                        break
                    rounds.append({  # what the source gave, which may be fewer than asked
                        "capture_id": cid, "alignment_id": aid,
                        "reasons": list(self.alignment_row(aid)["result"]["reasons"]),
                        "frames_added": self.capture_row(new)["meta"]["frames_added"]})
                    cid = new
                    aid = await self._run(self._align_job, who.name, cid, name)
                    aids.append(aid)
            retry = None if not rounds else {
                "capture_id": rounds[0]["capture_id"], "alignment_id": rounds[0]["alignment_id"],
                "reasons": rounds[0]["reasons"], "rounds": rounds,
                "frames_added": sum(r["frames_added"] for r in rounds)}
            return await self._finish_cycle(who, cid, aid, send, retry)
        finally:  # the pictures after the send: a PLC cycle does not wait for them
            for done in aids:
                self._schedule_preview(done)

    def _retry_frames(self, aid: int) -> int:
        """How many frames to add to alignment ``aid``'s capture: ``retry.frames`` when its
        only failed gate was the uncertainty limit and the camera can take more of the same
        scene, else 0."""
        result = self._results.get(aid)
        if result is None or result.accepted or not result.uncertain_only:
            return 0
        if not callable(getattr(self.source, "more", None)):
            log.info("cycle: no retry with more frames (camera source %s has no more())",
                     self.source.name)
            return 0
        return self.cfg.retry.frames

    async def _finish_cycle(self, who: Principal, cid: int, aid: int, send: bool,
                            retry: dict[str, Any] | None = None) -> dict[str, Any]:
        alignment = self.alignment_row(aid)
        out: dict[str, Any] = {"capture": self.capture_row(cid), "alignment": alignment,
                               "sent": False, "send": None, "retry": retry}
        if not send:
            out["note"] = "not sent: send was not requested"
        elif not alignment["accepted"]:
            out["note"] = "not sent: rejected by the gates: " + "; ".join(
                alignment["result"]["reasons"])
        else:
            out["send"] = await self.send(who, aid)
            out["sent"] = True
            out["alignment"] = self.alignment_row(aid)
            out["note"] = f"sent as CORR_SEQ {out['send']['seq']}"
        if retry is not None:
            k = len(retry["rounds"])
            out["note"] = (f"{retry['frames_added']} more frames after alignment "
                           f"{retry['alignment_id']} was uncertain"
                           + (f" ({k} rounds)" if k > 1 else "") + "; " + out["note"])
        return out

    # send -------------------------------------------------------------------------------------
    async def send(self, who: Principal, aid: int) -> dict[str, Any]:
        """Write alignment ``aid``'s correction to the robot, once; ConflictError when refused."""
        row = self.alignment_row(aid)
        if not row["accepted"]:
            reasons = "; ".join(row["result"].get("reasons", [])) or "no reason recorded"
            raise ConflictError(f"alignment {aid} was rejected by the quality gates ({reasons}); "
                                "a rejected correction is never sent")
        if row["send_state"] == "sent":
            done = next(s for s in reversed(row["sends"]) if s["ok"])
            raise ConflictError(f"alignment {aid} was already sent (send {done['id']}, CORR_SEQ "
                                f"{done['seq']}, by {done['requested_by']}); each correction is "
                                "sent once: capture and align again")
        if row["send_state"] == "sending":
            raise ConflictError(f"alignment {aid} is being sent right now")
        async with self._send_lock:
            return await self._send_locked(who, aid, row)

    async def _send_locked(self, who: Principal, aid: int, row: dict[str, Any]) -> dict[str, Any]:
        cap = self.capture_row(row["capture_id"])
        last = self.store.last_sent()
        if last is not None and last["capture_id"] > cap["id"]:
            raise ConflictError(f"alignment {aid} is from capture {cap['id']}, older than capture "
                                f"{last['capture_id']} whose correction was sent (send "
                                f"{last['id']}, CORR_SEQ {last['seq']}); an older correction "
                                "never replaces a newer one: capture and align again")
        age = time.time() - cap["created_at"]
        limit = self.cfg.api.max_capture_age_s
        if age > limit:
            raise ConflictError(f"alignment {aid} is from capture {cap['id']} taken {age:.1f} s "
                                f"ago, older than the {limit:g} s limit; capture and align again")
        if not self.store.claim_send(aid):
            raise ConflictError(f"alignment {aid} was sent or is being sent by another request")
        kuka = {k: float(v) for k, v in row["result"]["correction"]["kuka"].items()}
        sid = self.store.start_send(alignment_id=aid, capture_id=cap["id"], requested_by=who.name,
                                    controller=self.controller.address,
                                    mode=self.cfg.controller.variables.mode, correction=kuka)
        try:
            outcome = await self.controller.send_correction(kuka)
        except BaseException as exc:
            self.store.finish_send(sid, ok=False, error=f"send interrupted: {exc!r}")
            raise
        self.store.finish_send(sid, ok=outcome.ok, seq=outcome.seq, read_back=outcome.read_back,
                               error=outcome.error, step=outcome.step, answer=outcome.answer)
        log.info("send %d: alignment=%d capture=%d by=%s controller=%s mode=%s correction=%s "
                 "ok=%s seq=%s read_back=%s error=%s step=%s answer=%r", sid, aid, cap["id"],
                 who.name, self.controller.address, outcome.mode, kuka, outcome.ok, outcome.seq,
                 outcome.read_back, outcome.error, outcome.step, outcome.answer)
        if not outcome.ok:
            raise controller_error(outcome, self.controller.address, aid)
        sent = self.store.send(sid)
        assert sent is not None
        return sent

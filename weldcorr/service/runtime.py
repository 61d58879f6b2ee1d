"""One cell at run time: the camera, the record, the controller link and the alignment worker.

Built by the app's lifespan (never at import). Captures and alignments run on one worker thread
(the event loop stays free); at most one runs at a time and ``api.alignment_queue`` more may
wait, others get BusyError (HTTP 429). A send is guarded by an atomic claim in the store, so an
alignment's correction is written at most once, and only when accepted and fresh.
"""

from __future__ import annotations

import asyncio
import contextvars
import logging
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from weldcorr.assembly import model_path, pipeline_for, retry_pipeline_for, validate_cell
from weldcorr.config.cell import CellConfig
from weldcorr.errors import BusyError, ConfigError, ConflictError, InputError, NotFoundError
from weldcorr.reasons import messages
from weldcorr.service.aligner import make_aligner
from weldcorr.service.auth import Principal, TokenTable, generated_token
from weldcorr.service.controller import ControllerLink, controller_error
from weldcorr.service.cycle import CellCycle
from weldcorr.service.metrics import Metrics
from weldcorr.service.permissions import secure_data_dir
from weldcorr.service.provenance import Provenance
from weldcorr.service.retention import Hold
from weldcorr.service.store import Store
from weldcorr.sources import CameraSource, open_source

log = logging.getLogger(__name__)
T = TypeVar("T")


class CellRuntime:
    """Everything one cell's service needs, created at start and closed at stop."""

    def __init__(self, cfg: CellConfig, source: CameraSource | None = None) -> None:
        validate_cell(cfg, load_models=False)  # the models are loaded just below
        self.cfg = cfg
        self.pipelines = {name: pipeline_for(cfg, name) for name in cfg.parts}
        self.retry_pipelines = {name: retry_pipeline_for(cfg, name) for name in cfg.parts}
        secure_data_dir(cfg.data_dir)  # owner-only folder and record, before it opens
        self.metrics = Metrics()
        self.provenance = Provenance(cfg)
        self.store = Store(cfg.data_dir, retention=cfg.retention,  # holds the data folder
                           events=self.metrics)  # (one service per folder)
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
        self.metrics.watch_controller(self.controller)
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="weldcorr-align")
        self._preview_worker = ThreadPoolExecutor(1, thread_name_prefix="weldcorr-preview")
        self._previews: dict[int, Future[Path | None]] = {}
        # Loaded now (a bad model fails the start, not the first alignment) and warmed up on the
        # worker, so the first alignment does not pay for imports and the visible-surface samples.
        self._models: dict[str, Any] = {name: self._load_model(name) for name in cfg.parts}
        self._aligner = make_aligner(cfg, self._models)  # [worker] isolation: process or thread
        self._worker.submit(self._warm_up)
        self._results: dict[int, Any] = {}  # alignment results whose picture is not drawn yet
        self._busy: list[tuple[str, float]] = []
        self._send_lock = asyncio.Lock()  # checks, claim and write of one send at a time
        self._cycle = CellCycle(self)

    def close(self) -> None:
        self._worker.shutdown(wait=True, cancel_futures=True)
        self._preview_worker.shutdown(wait=True, cancel_futures=True)
        self._aligner.close()  # after the pictures: they are drawn where it says
        self.source.close()
        self.store.close()

    # admission --------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        return bool(self._busy)

    @contextmanager
    def admit(self, what: str) -> Iterator[None]:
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

    async def on_worker(self, fn: Callable[..., T], *args: Any) -> T:
        ctx = contextvars.copy_context()  # the request id follows the job onto the worker
        return await asyncio.get_running_loop().run_in_executor(self._worker, ctx.run, fn, *args)

    # capture ----------------------------------------------------------------------------------
    def capture_job(self, who: str, n: int, hold: Hold | None = None) -> int:
        """A capture of ``n`` frames (held by ``hold`` when given: a cycle still needs it)."""
        cap = self.source.capture(n)
        return self.store.add_capture(requested_by=who, source=self.source.name,
                                      frames=cap.frames, T_base_camera=cap.T_base_camera,
                                      meta=cap.meta, hold=hold)

    async def capture(self, who: Principal, n: int | None) -> dict[str, Any]:
        n = n or self.cfg.camera.frames
        with self.admit(f"capture of {n} frames for {who.name}"):
            cid = await self.on_worker(self.capture_job, who.name, n)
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
        """Import the registration stack and sample each model for a known calibration, where
        the alignments run (``weldcorr.service.aligner``)."""
        T = self.calibration if self.calibration is not None else getattr(
            self.source, "T_base_camera", None)
        self._aligner.warm_up(None if T is None else np.asarray(T, dtype=np.float64))

    def _model(self, part: str) -> Any:
        return self._models[part]

    def align_job(self, who: str, cid: int, part: str) -> int:
        """Align capture ``cid``; one that extends another (a cycle's retry) is judged under the
        ``[retry]`` limits, however it is asked for."""
        cap = self.capture_row(cid)
        frames = self.store.frames(cid)
        if self.calibration is not None:
            T_base_camera = self.calibration
        elif cap["T_base_camera"] is not None:
            T_base_camera = np.asarray(cap["T_base_camera"], dtype=np.float64)
        else:
            raise InputError(f"capture {cid} has no T_base_camera and the cell has no calibration")
        result = self._aligner.run(part, frames, T_base_camera,
                                   retry="extends_capture" in cap["meta"])
        data = result.to_json()
        aid = self.store.add_alignment(capture_id=cid, part=part, requested_by=who, result=data,
                                       provenance=self.provenance.alignment(part, T_base_camera))
        self._results[aid] = result
        log.info("alignment %d of capture %d (%s) for %s: accepted=%s reasons=%s kuka=%s",
                 aid, cid, part, who, data["accepted"], data["reasons"],
                 data["correction"]["kuka"])
        if not data["accepted"]:
            from weldcorr.unit_hint import capture_unit_hint

            hint = capture_unit_hint(self._model(part), frames, T_base_camera,
                                     self.pipelines[part])
            if hint is not None:
                log.warning("alignment %d (%s): %s", aid, part,
                            hint.message(f"[parts.{part}] units"))
        return aid

    def result(self, aid: int) -> Any:
        """Alignment ``aid``'s result object while it is held for its picture, else None."""
        return self._results.get(aid)

    def schedule_preview(self, aid: int) -> None:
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
            path.write_bytes(self._aligner.preview_png(result))
        except Exception:  # noqa: BLE001 - a missing picture must not break the record
            log.exception("preview of alignment %d failed", aid)
            return None
        self.store.set_preview(aid, path)
        return path

    async def align(self, who: Principal, cid: int, part: str | None) -> dict[str, Any]:
        name = self.part_name(part)
        self.capture_row(cid)
        with self.admit(f"alignment of capture {cid} for {who.name}"), \
                self.store.holds.holding() as hold:
            hold.add(cid)  # retention leaves its frames while the alignment waits and runs
            aid = await self.on_worker(self.align_job, who.name, cid, name)
        self.schedule_preview(aid)
        return self.alignment_row(aid)

    def alignment_row(self, aid: int) -> dict[str, Any]:
        row = self.store.alignment(aid)
        if row is None:
            raise NotFoundError(f"alignment {aid} does not exist")
        return row

    async def preview(self, aid: int, wait_s: float = 30.0) -> Path:
        row = self.alignment_row(aid)
        self.schedule_preview(aid)
        fut = self._previews.get(aid)
        if fut is not None and not fut.done():
            await asyncio.wait_for(asyncio.wrap_future(fut), wait_s)
            row = self.alignment_row(aid)
        if not row["preview"] or not Path(row["preview"]).is_file():
            raise NotFoundError(f"alignment {aid} has no preview picture")
        return Path(row["preview"])

    async def cycle(self, who: Principal, n: int | None, part: str | None,
                    send: bool) -> dict[str, Any]:
        """Capture, align, take more frames while uncertain and (when asked and accepted) send:
        :class:`~weldcorr.service.cycle.CellCycle`."""
        return await self._cycle.run(who, n, part, send)

    # send -------------------------------------------------------------------------------------
    async def send(self, who: Principal, aid: int) -> dict[str, Any]:
        """Write alignment ``aid``'s correction to the robot, once; ConflictError when refused."""
        row = self.alignment_row(aid)
        if not row["accepted"]:
            reasons = "; ".join(messages(row["result"].get("reasons", []))) or "no reason recorded"
            raise ConflictError(f"alignment {aid} was rejected by the quality gates ({reasons}); "
                                "a rejected correction is never sent")
        self.check_calibration_age()
        if row["send_state"] == "sent":
            done = next(s for s in reversed(row["sends"]) if s["ok"])
            raise ConflictError(f"alignment {aid} was already sent (send {done['id']}, CORR_SEQ "
                                f"{done['seq']}, by {done['requested_by']}); each correction is "
                                "sent once: capture and align again")
        if row["send_state"] == "sending":
            raise ConflictError(f"alignment {aid} is being sent right now")
        async with self._send_lock:
            return await self._send_locked(who, aid, row)

    def calibration_status(self) -> dict[str, Any]:
        """The calibration's age and its last drift check (``[calibration_check]``)."""
        from weldcorr.handeye.drift import calibration_status

        chk = self.cfg.calibration_check
        return calibration_status(self.cfg.calibration, chk.state_file, chk.max_age_h)

    def check_calibration_age(self) -> None:
        """ConflictError unless a drift check younger than ``max_age_h`` passed (when set)."""
        chk = self.cfg.calibration_check
        if chk.max_age_h is None:
            return
        st = self.calibration_status()  # the same verdict /status shows
        if not st["send_allowed"]:
            raise ConflictError(f"{st['reason']}; run weldcorr check-calibration before sending")

    def _first_capture(self, cap: dict[str, Any]) -> dict[str, Any]:
        """The capture whose frames ``cap`` begins with: a capture that extends another (a
        cycle's retry) holds that one's frames, so its age is that one's."""
        while "extends_capture" in cap["meta"]:
            cap = self.capture_row(int(cap["meta"]["extends_capture"]))
        return cap

    async def _send_locked(self, who: Principal, aid: int, row: dict[str, Any]) -> dict[str, Any]:
        cap = self.capture_row(row["capture_id"])
        last = self.store.last_sent()
        if last is not None and last["capture_id"] > cap["id"]:
            raise ConflictError(f"alignment {aid} is from capture {cap['id']}, older than capture "
                                f"{last['capture_id']} whose correction was sent (send "
                                f"{last['id']}, CORR_SEQ {last['seq']}); an older correction "
                                "never replaces a newer one: capture and align again")
        first = self._first_capture(cap)
        age = time.time() - first["created_at"]
        limit = self.cfg.api.max_capture_age_s
        if age > limit:
            held = "" if first is cap else f" (holding the frames of capture {first['id']})"
            raise ConflictError(f"alignment {aid} is from capture {cap['id']}{held} taken "
                                f"{age:.1f} s ago, older than the {limit:g} s limit; capture "
                                "and align again")
        if not self.store.claim_send(aid):
            raise ConflictError(f"alignment {aid} was sent or is being sent by another request")
        kuka = {k: float(v) for k, v in row["result"]["correction"]["kuka"].items()}
        sid = self.store.start_send(alignment_id=aid, capture_id=cap["id"], requested_by=who.name,
                                    controller=self.controller.address,
                                    mode=self.cfg.controller.variables.mode, correction=kuka,
                                    provenance=self.provenance.send(row.get("provenance")))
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

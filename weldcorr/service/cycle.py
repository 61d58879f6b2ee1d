"""The PLC's cycle (``POST /cycle``): capture, align, more frames while uncertain, send.

A correction refused only as uncertain (its predicted standard error finite but over the
limits, every other gate passed) gets ``[retry] frames`` more frames of the same scene from the
camera, aligned together with the first ones under the ``[retry]`` limits; up to ``[retry]
rounds`` times. Only the last alignment can be sent. The cell's jobs (capture, alignment, send)
and its admission are :class:`~weldcorr.service.runtime.CellRuntime`'s; this module decides
what to run in which order.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from weldcorr.errors import InputError
from weldcorr.reasons import messages, retry_helps
from weldcorr.service.auth import Principal
from weldcorr.service.frames_codec import frames_match
from weldcorr.service.retention import Hold
from weldcorr.sources.base import check_frames

if TYPE_CHECKING:
    from weldcorr.service.runtime import CellRuntime

log = logging.getLogger(__name__)


class CellCycle:
    """Runs cycles on one cell's runtime (its worker, record, camera and send path)."""

    def __init__(self, runtime: CellRuntime) -> None:
        self.rt = runtime

    async def run(self, who: Principal, n: int | None, part: str | None,
                  send: bool) -> dict[str, Any]:
        """Capture, align and (when asked and accepted) send, in one call."""
        rt = self.rt
        n = n or rt.cfg.camera.frames
        name = rt.part_name(part)
        aids: list[int] = []
        rounds: list[dict[str, Any]] = []
        try:
            # the cycle's captures are held (retention leaves their frames) until its last
            # alignment: a capture taken meanwhile must not delete what a retry extends
            with rt.admit(f"cycle ({name}) for {who.name}"), rt.store.holds.holding() as hold:
                cid = await rt.on_worker(rt.capture_job, who.name, n, hold)
                aid = await rt.on_worker(rt.align_job, who.name, cid, name)
                aids.append(aid)
                for _ in range(rt.cfg.retry.rounds):
                    more = self.retry_frames(aid)
                    if not more:
                        break
                    log.info("cycle: alignment %d of capture %d was refused only as uncertain; "
                             "%d more frames of the same scene", aid, cid, more)
                    try:
                        new = await rt.on_worker(self.more_job, who.name, cid, more, hold)
                    except InputError as exc:  # no more frames to be had: the refusal stands
                        log.warning("cycle: no retry of alignment %d: %s", aid, exc)
                        break
                    rounds.append({  # what the source gave, which may be fewer than asked
                        "capture_id": cid, "alignment_id": aid,
                        "reasons": list(rt.alignment_row(aid)["result"]["reasons"]),
                        "frames_added": rt.capture_row(new)["meta"]["frames_added"]})
                    cid = new
                    aid = await rt.on_worker(rt.align_job, who.name, cid, name)
                    aids.append(aid)
            retry = None if not rounds else {
                "capture_id": rounds[0]["capture_id"], "alignment_id": rounds[0]["alignment_id"],
                "reasons": rounds[0]["reasons"], "rounds": rounds,
                "frames_added": sum(r["frames_added"] for r in rounds)}
            return await self._finish(who, cid, aid, send, retry)
        finally:  # the pictures after the send: a PLC cycle does not wait for them
            for done in aids:
                rt.schedule_preview(done)

    def retry_frames(self, aid: int) -> int:
        """How many frames to add to alignment ``aid``'s capture: ``retry.frames`` when its
        only failed gate was the uncertainty limit, ``retry.when`` retries it
        (``weldcorr.reasons.retry_helps``: with ``more_frames_help`` only where its advice is
        more frames) and the camera can take more of the same scene, else 0."""
        rt = self.rt
        result = rt.result(aid)
        if result is None or result.accepted or not result.uncertain_only:
            return 0
        when = rt.cfg.retry.when
        if not retry_helps(result.reasons, when):
            advice = sorted({a.value for r in result.reasons for a in r.advice})
            log.info("cycle: no retry of alignment %d: refused only as uncertain, but its "
                     "advice is %s, not more frames ([retry] when = %s)", aid,
                     ", ".join(advice) or "none", when)
            return 0
        if not callable(getattr(rt.source, "more", None)):
            log.info("cycle: no retry with more frames (camera source %s has no more())",
                     rt.source.name)
            return 0
        return rt.cfg.retry.frames

    def more_job(self, who: str, cid: int, n: int, hold: Hold | None = None) -> int:
        """A new capture: capture ``cid``'s frames and ``n`` more of the same scene (runs on the
        cell's worker; held by ``hold`` when given)."""
        rt = self.rt
        first = rt.store.frames(cid)
        cap = rt.source.more(n)  # type: ignore[attr-defined] - checked by retry_frames
        for i, f in enumerate(cap.frames):  # a camera that replays frames adds no information
            if any(frames_match(f, g) for g in first):  # g as stored
                raise InputError(f"{rt.source.name}: more frame {i} repeats a frame of capture "
                                 f"{cid}; not a new frame of the scene")
        frames = check_frames([*first, *cap.frames], f"{rt.source.name} (capture {cid} + more)")
        T = cap.T_base_camera if cap.T_base_camera is not None else rt.capture_row(cid)[
            "T_base_camera"]
        meta = {**cap.meta, "extends_capture": cid, "frames_added": len(cap.frames)}
        new = rt.store.add_capture(requested_by=who, source=rt.source.name, frames=frames,
                                   T_base_camera=T, meta=meta, hold=hold)
        log.info("capture %d: the %d frames of capture %d and %d more from %s for %s", new,
                 len(first), cid, len(cap.frames), rt.source.name, who)
        return new

    async def _finish(self, who: Principal, cid: int, aid: int, send: bool,
                      retry: dict[str, Any] | None = None) -> dict[str, Any]:
        rt = self.rt
        alignment = rt.alignment_row(aid)
        out: dict[str, Any] = {"capture": rt.capture_row(cid), "alignment": alignment,
                               "sent": False, "send": None, "retry": retry}
        if not send:
            out["note"] = "not sent: send was not requested"
        elif not alignment["accepted"]:
            out["note"] = "not sent: rejected by the gates: " + "; ".join(
                messages(alignment["result"]["reasons"]))
        else:
            out["send"] = await rt.send(who, aid)
            out["sent"] = True
            out["alignment"] = rt.alignment_row(aid)
            out["note"] = f"sent as CORR_SEQ {out['send']['seq']}"
        if retry is not None:
            k = len(retry["rounds"])
            out["note"] = (f"{retry['frames_added']} more frames after alignment "
                           f"{retry['alignment_id']} was uncertain"
                           + (f" ({k} rounds)" if k > 1 else "") + "; " + out["note"])
        return out

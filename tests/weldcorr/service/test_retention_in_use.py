"""Retention never deletes the frames of a capture a job still needs: a cycle's capture (aligned,
then extended by a retry) or one an admitted alignment waits for. Real uvicorn, real record and
frames on disk, the real synthetic camera; the cell's one worker is held at a barrier so that
the jobs queue in a known order (a capture admitted later runs before the alignment)."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import httpx

from tests.weldcorr.service.conftest import AUTH_OP, TEST_GATES, live_service, make_config


def _config(tmp_path, port, **over: Any):
    """Room for no frames but the newest capture's; two jobs may wait behind the running one."""
    return make_config(tmp_path / "d", port, retention={"max_frames_gb": 1e-9},
                       api={"alignment_queue": 2}, **over)


@contextmanager
def _worker_held(runtime):
    """The cell's worker busy until the block ends (jobs submitted meanwhile wait, in order)."""
    release = threading.Event()
    runtime._worker.submit(release.wait, 30)
    try:
        yield release
    finally:
        release.set()


def _wait_admitted(runtime, n: int) -> None:
    deadline = time.monotonic() + 10
    while len(runtime._busy) < n:
        assert time.monotonic() < deadline, f"{n} jobs never admitted"
        time.sleep(0.005)


def _post(url: str, path: str, body: dict) -> httpx.Response:
    with httpx.Client(base_url=url, timeout=120.0) as http:
        return http.post(path, json=body, headers=AUTH_OP)


def test_a_capture_taken_during_a_cycle_leaves_the_cycles_frames_for_its_retry(
        tmp_path, fake_controller):
    gates = {**TEST_GATES, "max_uncertainty_mm": 0.001}  # uncertain: one retry round
    cfg = _config(tmp_path, fake_controller.port, gates=gates,
                  retry={"frames": 2, "rounds": 1})
    with live_service(cfg) as live, ThreadPoolExecutor(2) as pool:
        rt = live.runtime
        with _worker_held(rt):
            cycle = pool.submit(_post, live.url, "/cycle", {})
            _wait_admitted(rt, 1)  # its capture is queued first
            other = pool.submit(_post, live.url, "/captures", {})
            _wait_admitted(rt, 2)  # then this capture, before the cycle's alignment
        out, cap = cycle.result(timeout=120), other.result(timeout=120)
        assert cap.status_code == 201, cap.text
        assert out.status_code == 200, out.text  # not "capture 1 has no frames any more"
        body = out.json()
        first = body["retry"]["capture_id"]
        assert rt.capture_row(body["capture"]["id"])["meta"]["extends_capture"] == first
        assert body["capture"]["n_frames"] == 5
        # once the cycle is over its captures are no longer held: the next capture's retention
        # deletes every capture's frames but its own
        last = live.http.post("/captures", json={}, headers=AUTH_OP).json()["id"]
        kept = [c for c in range(1, last + 1) if rt.store.capture(c)["frames_kept"]]
        assert kept == [last]


def test_an_alignment_waiting_for_the_worker_keeps_its_captures_frames(
        tmp_path, fake_controller):
    cfg = _config(tmp_path, fake_controller.port)
    with live_service(cfg) as live, ThreadPoolExecutor(2) as pool:
        rt = live.runtime
        old = live.http.post("/captures", json={}, headers=AUTH_OP).json()["id"]
        with _worker_held(rt):
            other = pool.submit(_post, live.url, "/captures", {})
            _wait_admitted(rt, 1)  # this capture runs first ...
            align = pool.submit(_post, live.url, "/alignments", {"capture_id": old})
            _wait_admitted(rt, 2)  # ... then the alignment of the older capture
        res, cap = align.result(timeout=120), other.result(timeout=120)
        assert cap.status_code == 201, cap.text
        assert res.status_code == 201, res.text
        assert res.json()["capture_id"] == old
        live.http.post("/captures", json={}, headers=AUTH_OP)  # no longer held: deleted now
        assert not rt.store.capture(old)["frames_kept"]

"""A cycle refused only as uncertain takes more frames of the same scene (``[retry]``): real
uvicorn, the real synthetic camera and a real fake controller over TCP."""

from __future__ import annotations

import numpy as np

from tests.weldcorr.service.conftest import (
    AUTH_OP,
    AUTH_VIEW,
    TEST_GATES,
    live_service,
    make_config,
)


def _first_sigma_mm(tmp_path, port) -> float:
    """The predicted RMS (mm) of the first cycle of the seeded synthetic camera, gates open."""
    cfg = make_config(tmp_path / "probe", port, retry={"frames": 0})
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={}, headers=AUTH_OP).json()
    assert body["retry"] is None and body["alignment"]["accepted"], body["note"]
    return body["alignment"]["result"]["quality"]["uncertainty"]["vertex_rms_mm"]


def test_uncertain_cycle_is_retried_with_more_frames_and_sent(tmp_path, fake_controller):
    sigma = _first_sigma_mm(tmp_path, fake_controller.port)
    # Between the first capture's prediction and what twice the frames give (about 0.72 of it
    # with 3 + 3 frames): the first alignment is refused as uncertain, the second is accepted.
    gates = {**TEST_GATES, "max_uncertainty_mm": 0.85 * sigma}
    cfg = make_config(tmp_path / "d", fake_controller.port, gates=gates, retry={"frames": 3})
    with live_service(cfg) as live:
        out = live.http.post("/cycle", json={"send": True}, headers=AUTH_OP)
        assert out.status_code == 200, out.text
        body = out.json()
        retry = body["retry"]
        assert retry is not None and retry["frames_added"] == 3, body["note"]
        assert len(retry["reasons"]) == 1 and retry["reasons"][0]["code"] == "uncertain"
        first = live.http.get(f"/alignments/{retry['alignment_id']}", headers=AUTH_VIEW).json()
        assert not first["accepted"] and first["send_state"] == "not_sent"
        assert first["capture_id"] == retry["capture_id"]
        # the alignment that was sent is of a new capture holding the first frames and 3 more
        cap = body["capture"]
        assert cap["id"] != retry["capture_id"] and cap["n_frames"] == 6
        row = live.runtime.capture_row(cap["id"])
        assert row["meta"]["extends_capture"] == retry["capture_id"]
        assert row["meta"]["frames_added"] == 3
        store = live.runtime.store
        before, both = store.frames(retry["capture_id"]), store.frames(cap["id"])
        for a, b in zip(before, both[:3], strict=True):
            assert np.array_equal(a, b, equal_nan=True)
        assert not np.array_equal(both[3], both[0], equal_nan=True)  # new frames, new noise
        a = body["alignment"]
        assert a["accepted"] and a["capture_id"] == cap["id"]
        assert a["result"]["quality"]["uncertainty"]["vertex_rms_mm"] < 0.85 * sigma
        assert body["sent"] and fake_controller.store.get("CORR_SEQ") == 1
        assert body["note"].startswith("3 more frames after alignment")
        C = np.asarray(a["result"]["correction"]["matrix"])
        C_true = live.runtime.source.last_C
        assert np.abs(C[:3, 3] - C_true[:3, 3]).max() < 0.005
        hist = live.http.get("/history", headers=AUTH_VIEW).json()
        assert hist["count"] == 2  # both alignments are on record


def _rounds_sigma_mm(tmp_path, port) -> list[float]:
    """The predicted RMS (mm) of the seeded synthetic camera's first cycle with 3, 3 + 2 and
    3 + 2 + 2 frames (two rounds, none accepted), after checking how the rounds were recorded."""
    gates = {**TEST_GATES, "max_uncertainty_mm": 0.001}
    cfg = make_config(tmp_path / "rounds", port, gates=gates, retry={"frames": 2, "rounds": 2})
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"send": True}, headers=AUTH_OP).json()
        retry = body["retry"]
        assert retry is not None and body["capture"]["n_frames"] == 7, body["note"]
        assert [r["frames_added"] for r in retry["rounds"]] == [2, 2]
        assert retry["frames_added"] == 4 and body["note"].startswith(
            "4 more frames after alignment 1 was uncertain (2 rounds)")
        first, second = retry["rounds"]
        assert (first["capture_id"], first["alignment_id"]) == (retry["capture_id"],
                                                                 retry["alignment_id"])
        # the second round extends the first round's capture, which extends the first
        mid = live.runtime.capture_row(second["capture_id"])
        assert mid["meta"]["extends_capture"] == first["capture_id"] and mid["n_frames"] == 5
        last = live.runtime.capture_row(body["capture"]["id"])
        assert last["meta"]["extends_capture"] == second["capture_id"]
        store = live.runtime.store
        for a, b in zip(store.frames(second["capture_id"]), store.frames(last["id"])[:5],
                        strict=True):
            assert np.array_equal(a, b, equal_nan=True)
        assert not body["sent"] and all(r["reasons"][0]["code"] == "uncertain"
                                        for r in retry["rounds"])
        rows = [live.http.get(f"/alignments/{i}", headers=AUTH_VIEW).json()
                for i in (first["alignment_id"], second["alignment_id"], body["alignment"]["id"])]
        assert [r["capture_id"] for r in rows] == [first["capture_id"], second["capture_id"],
                                                   last["id"]]
        assert live.http.get("/history", headers=AUTH_VIEW).json()["count"] == 3
    return [r["result"]["quality"]["uncertainty"]["vertex_rms_mm"] for r in rows]


def test_a_second_round_takes_more_frames_again_and_sends_what_it_holds(tmp_path,
                                                                        fake_controller):
    s3, s5, s7 = _rounds_sigma_mm(tmp_path, fake_controller.port)
    assert s3 > s5 > s7
    assert len(fake_controller.write_log) == 0  # two rounds, still uncertain: nothing written
    # a limit between what 5 and 7 frames give: refused twice as uncertain, then accepted
    limit = round((s5 + s7) / 2, 5)
    gates = {**TEST_GATES, "max_uncertainty_mm": limit}
    cfg = make_config(tmp_path / "d", fake_controller.port, gates=gates,
                      retry={"frames": 2, "rounds": 2})
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"send": True}, headers=AUTH_OP).json()
        assert len(body["retry"]["rounds"]) == 2 and body["capture"]["n_frames"] == 7
        assert body["alignment"]["accepted"] and body["sent"], body["note"]
        u = body["alignment"]["result"]["quality"]["uncertainty"]["vertex_rms_mm"]
        assert abs(u - s7) < 1e-9
    assert fake_controller.store.get("CORR_SEQ") == 1
    # one round only: the same scene stays refused after 3 + 2 frames
    cfg = make_config(tmp_path / "e", fake_controller.port, gates=gates,
                      retry={"frames": 2, "rounds": 1})
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"send": True}, headers=AUTH_OP).json()
        assert len(body["retry"]["rounds"]) == 1 and body["capture"]["n_frames"] == 5
        assert not body["sent"]
    assert fake_controller.store.get("CORR_SEQ") == 1


def test_retry_still_uncertain_is_not_sent(tmp_path, fake_controller):
    gates = {**TEST_GATES, "max_uncertainty_mm": 0.001}
    cfg = make_config(tmp_path / "d", fake_controller.port, gates=gates,
                      retry={"frames": 2, "rounds": 1})
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"send": True}, headers=AUTH_OP).json()
        assert body["retry"] is not None and body["capture"]["n_frames"] == 5
        assert len(body["retry"]["rounds"]) == 1
        assert not body["alignment"]["accepted"] and body["sent"] is False
        assert "not sent: rejected by the gates: uncertain" in body["note"]
        assert live.http.get("/history", headers=AUTH_VIEW).json()["count"] == 2
    assert fake_controller.store.get("CORR_SEQ") == 0
    assert len(fake_controller.write_log) == 0


def test_no_retry_when_another_gate_fails_or_retry_is_off(tmp_path, fake_controller):
    # a gate that more frames cannot change: one capture, one alignment, nothing sent
    gates = {**TEST_GATES, "max_uncertainty_mm": 0.001, "max_translation_mm": 0.001}
    cfg = make_config(tmp_path / "a", fake_controller.port, gates=gates, retry={"frames": 5})
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"send": True}, headers=AUTH_OP).json()
        assert body["retry"] is None and body["capture"]["n_frames"] == 3
        assert len(body["alignment"]["result"]["reasons"]) == 2
        assert live.http.get("/history", headers=AUTH_VIEW).json()["count"] == 1
    cfg = make_config(tmp_path / "b", fake_controller.port,
                      gates={**TEST_GATES, "max_uncertainty_mm": 0.001}, retry={"frames": 0})
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"send": True}, headers=AUTH_OP).json()
        assert body["retry"] is None and not body["sent"]
        assert body["alignment"]["result"]["reasons"][0]["code"] == "uncertain"
    assert len(fake_controller.write_log) == 0


def test_an_extended_capture_is_judged_under_the_retry_limits_however_it_is_aligned(
        tmp_path, fake_controller):
    sigma = _first_sigma_mm(tmp_path, fake_controller.port)
    gates = {**TEST_GATES, "max_uncertainty_mm": round(0.85 * sigma, 4)}
    tight = round(0.3 * sigma, 4)
    cfg = make_config(tmp_path / "d", fake_controller.port, gates=gates,
                      retry={"frames": 3, "max_uncertainty_mm": tight})
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"send": True}, headers=AUTH_OP).json()
        assert body["retry"] is not None and not body["sent"]
        assert f"(max {gates['max_uncertainty_mm']:g} mm)" in body["retry"]["reasons"][0]["message"]
        assert f"(max {tight:g} mm)" in body["alignment"]["result"]["reasons"][0]["message"]
        # the combined capture aligned again through POST /alignments: the same retry limit
        again = live.http.post("/alignments", json={"capture_id": body["capture"]["id"]},
                               headers=AUTH_OP).json()
        assert not again["accepted"]
        assert f"(max {tight:g} mm)" in again["result"]["reasons"][0]["message"]
    assert len(fake_controller.write_log) == 0


def _uncertain_files_cell(tmp_path, port, n_frames):
    """A cell replaying a folder of ``n_frames`` frames, every correction refused as uncertain,
    3 more frames asked on a retry."""
    from cad.scene import displacement, write_scene

    scene = write_scene(tmp_path / "scene", part="bracket",
                        C=displacement(0.01, 0.0, 0.0, 0.05), n_frames=n_frames, seed=4)
    return make_config(tmp_path / "d", port, gates={**TEST_GATES, "max_uncertainty_mm": 0.001},
                       retry={"frames": 3}, camera={"source": "files", "folder": str(scene)})


def test_no_retry_when_the_camera_has_no_new_frames_of_the_scene(tmp_path, fake_controller):
    """A files folder of 3 frames: the capture takes all 3, so there is nothing more to take;
    the refusal stands (never the same frames twice, which would only look more precise)."""
    cfg = _uncertain_files_cell(tmp_path, fake_controller.port, 3)
    with live_service(cfg) as live:
        out = live.http.post("/cycle", json={"frames": 3, "send": True}, headers=AUTH_OP)
        assert out.status_code == 200, out.text
        body = out.json()
        assert body["retry"] is None and body["capture"]["n_frames"] == 3
        assert body["alignment"]["result"]["reasons"][0]["code"] == "uncertain"
        assert not body["sent"]
        assert live.http.get("/history", headers=AUTH_VIEW).json()["count"] == 1
    assert len(fake_controller.write_log) == 0


class ReplayCamera:
    """A camera of our own (the extension point) whose ``more`` hands back the frames it took:
    the synthetic camera underneath, its last capture replayed."""

    name = "replay"

    def __init__(self, cfg) -> None:
        from weldcorr.sources.synthetic import SyntheticSource

        self._inner = SyntheticSource.from_config(cfg)
        self.T_base_camera = self._inner.T_base_camera
        self._last = None

    def capture(self, n):
        self._last = self._inner.capture(n)
        return self._last

    def more(self, n):
        return self._last

    def describe(self):
        return {"source": self.name}

    def close(self):
        return None


def test_frames_handed_back_twice_are_no_retry(tmp_path, fake_controller):
    cfg = make_config(tmp_path / "d", fake_controller.port,
                      gates={**TEST_GATES, "max_uncertainty_mm": 0.001}, retry={"frames": 3},
                      camera={"source": f"{__name__}:ReplayCamera"})
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"send": True}, headers=AUTH_OP).json()
        assert body["retry"] is None and body["capture"]["n_frames"] == 3
        assert not body["sent"]
        assert live.http.get("/history", headers=AUTH_VIEW).json()["count"] == 1
    assert len(fake_controller.write_log) == 0


def test_the_retry_reports_the_frames_the_camera_gave(tmp_path, fake_controller):
    """A files folder of 4 frames, 3 per capture, 3 more asked: only 1 is left to take."""
    cfg = _uncertain_files_cell(tmp_path, fake_controller.port, 4)
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"frames": 3}, headers=AUTH_OP).json()
        assert body["retry"]["frames_added"] == 1 and body["capture"]["n_frames"] == 4
        assert body["note"].startswith("1 more frames after alignment")


def _static_noise_cell(tmp_path, port, when):
    """A files folder of 4 frames whose noise is the same in every frame (one rendered frame
    plus 0.1 mm of noise of each frame's own, a new frame as stored): more frames would
    average almost nothing, so the refusal as uncertain advises no more frames. 3 frames per
    capture, 3 more asked."""
    from cad.scene import displacement, write_scene

    scene = write_scene(tmp_path / "scene", part="bracket",
                        C=displacement(0.01, 0.0, 0.0, 0.05), n_frames=1, seed=4)
    frame = np.load(scene / "frame_000.npy")
    rng = np.random.default_rng(0)
    for i in range(4):
        np.save(scene / f"frame_{i:03d}.npy",
                (frame + rng.normal(0.0, 1e-4, frame.shape)).astype(frame.dtype))
    return make_config(tmp_path / f"d_{when}", port,
                       gates={**TEST_GATES, "max_uncertainty_mm": 0.001},
                       retry={"frames": 3, "when": when},
                       camera={"source": "files", "folder": str(scene)})


def test_no_retry_where_the_advice_is_not_more_frames(tmp_path, fake_controller, caplog):
    cfg = _static_noise_cell(tmp_path, fake_controller.port, "more_frames_help")
    with caplog.at_level("INFO", logger="weldcorr.service.cycle"), live_service(cfg) as live:
        body = live.http.post("/cycle", json={"frames": 3, "send": True},
                              headers=AUTH_OP).json()
        reason = body["alignment"]["result"]["reasons"][0]
        assert reason["code"] == "uncertain" and "more_frames" not in reason["advice"]
        assert reason["advice"], reason
        assert body["retry"] is None and body["capture"]["n_frames"] == 3 and not body["sent"]
        assert live.http.get("/history", headers=AUTH_VIEW).json()["count"] == 1
    assert "not more frames ([retry] when = more_frames_help)" in caplog.text
    # today's policy, every refusal only as uncertain: the same capture is retried
    cfg = _static_noise_cell(tmp_path, fake_controller.port, "uncertain")
    with live_service(cfg) as live:
        body = live.http.post("/cycle", json={"frames": 3}, headers=AUTH_OP).json()
        assert body["retry"] is not None and body["retry"]["frames_added"] == 1, body["note"]
        assert "more_frames" not in body["retry"]["reasons"][0]["advice"]
    assert len(fake_controller.write_log) == 0

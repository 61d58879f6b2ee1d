"""bench/camera_retry.py: the camera bench retries, as the cell's cycle does, only the results
refused only as uncertain, with more frames of the same scene after its first ones (real
renderer, real pipeline, one small Kinect v2 scene)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import bench.pose_bench as pose_bench
from bench.camera_bench import TARGET_M, run_scene, summarize
from bench.camera_retry import final_view, should_retry
from cad.camera import default_camera_pose
from cad.scene import displacement, load_scene, write_scene
from weldcorr.config.cell import RetryConfig
from weldcorr.reasons import Advice, Reason, ReasonCode

#: one more frame a round, two rounds: a retried Kinect v2 scene ends with 5 + 1 + 1 frames
RETRY = RetryConfig(frames=1, rounds=2)


def _spec(**opts) -> dict:
    return {"preset": "kinect_v2", "set": "local", "part": "bracket", "opts": opts,
            "seed": 7, "azimuth_deg": 40.0, "tilt_deg": 40.0, "distance_m": 0.7,
            "C": displacement(0.01, -0.008, 0.0005, np.radians(3.0)),
            "name": "retry" + "".join(opts)}


def _same(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y, equal_nan=True)
                                    for x, y in zip(a, b, strict=True))


def test_more_frames_start_with_the_first_frames_bit_for_bit(tmp_path):
    """A stereo camera's frame-invariant pattern is drawn once per scene: more frames keep it
    (and the first frames), and each new frame has noise of its own."""
    T = default_camera_pose(TARGET_M, 0.8, 35.0, 120.0)
    kw = {"part": "bracket", "seed": 3, "T_base_camera": T, "camera": "d435"}
    first = load_scene(write_scene(tmp_path / "a", n_frames=1, **kw)).frames
    scene = load_scene(write_scene(tmp_path / "b", n_frames=1, more_frames=2, **kw))
    assert len(scene.frames) == 3 and scene.meta["more_frames"] == 2
    assert _same(scene.frames[:1], first)
    assert not np.array_equal(scene.frames[1], scene.frames[2], equal_nan=True)
    assert not np.array_equal(scene.frames[0], scene.frames[1], equal_nan=True)
    # without more_frames the scene is what it always was: no key added to its scene.json
    assert "more_frames" not in load_scene(tmp_path / "a").meta
    with pytest.raises(ValueError, match="more_frames"):
        write_scene(tmp_path / "c", n_frames=1, more_frames=-1, **kw)


def test_only_a_refusal_as_uncertain_alone_is_retried(tmp_path, monkeypatch):
    # an uncertainty limit no capture meets: the first result is refused as uncertain alone,
    # and so is each round's (the retry's limits are never looser)
    monkeypatch.setitem(pose_bench.PIPELINE_OVERRIDES, "gates", {"max_uncertainty_mm": 1e-4})
    row = run_scene(_spec(), tmp_path / "tight", RETRY)
    assert not row["accepted"] and row["uncertain_only"]
    assert [r["code"] for r in row["reasons"]] == ["uncertain"]
    assert RETRY.when == "more_frames_help"  # the default: retried as its advice is more frames
    assert "more_frames" in row["reasons"][0]["advice"]
    final = row["final"]
    assert [r["frames"] for r in final["rounds"]] == [6, 7]
    assert all(not r["accepted"] and r["uncertain_only"] for r in final["rounds"])
    assert final["frames"] == 7 and not final["accepted"]
    assert final["retry_ms"] == pytest.approx(sum(r["total_ms"] for r in final["rounds"]))
    assert final["total_ms"] == pytest.approx(row["total_ms"] + final["retry_ms"])
    # the retry saw the scene's first frames and new ones, as the camera would give them
    kept = load_scene(tmp_path / "tight" / "retry")
    fresh = load_scene(write_scene(tmp_path / "fresh", part="bracket", C=_spec()["C"],
                                   n_frames=5, seed=7, camera="kinect_v2",
                                   T_base_camera=kept.T_base_camera))
    assert len(kept.frames) == 7 and _same(kept.frames[:5], fresh.frames)
    # the figures of the second round, summarized as the cell ends the scene
    assert final_view(row)["sigma_mm"] == final["rounds"][-1]["sigma_mm"] != row["sigma_mm"]
    line = next(s for s in summarize([row]) if s["set"] == "local")
    assert line["retried"] == 1 and line["first"]["refused"] == 1
    assert line["median_retry_ms"] == pytest.approx(final["retry_ms"])

    # refused as uncertain and for its fitness (a limit no fit meets; no global search): the
    # refusal is not the uncertainty's alone, so no more frames
    monkeypatch.setitem(pose_bench.PIPELINE_OVERRIDES, "gates",
                        {"max_uncertainty_mm": 1e-4, "min_fitness": 0.999})
    monkeypatch.setitem(pose_bench.REGISTRATION_OVERRIDES, "global_init", {"mode": "never"})
    row = run_scene(_spec(), tmp_path / "fitness", RETRY)
    codes = {r["code"] for r in row["reasons"]}
    assert {"uncertain", "fitness"} <= codes and not row["uncertain_only"]
    assert row["final"]["rounds"] == [] and not row["final"]["accepted"]
    assert len(load_scene(tmp_path / "fitness" / "retry").frames) == 5

    monkeypatch.undo()  # the default limits: accepted at once, nothing more rendered
    row = run_scene(_spec(), tmp_path / "default", RETRY)
    assert row["accepted"] and row["final"]["rounds"] == []
    assert row["final"]["frames"] == 5 and row["final"]["retry_ms"] == 0
    assert len(load_scene(tmp_path / "default" / "retry").frames) == 5
    # without the retry (--no-retry) a row has the first alignment alone
    assert "final" not in run_scene(_spec(), tmp_path / "off", None)


def test_should_retry_follows_the_retry_policy():
    """The bench retries what the cell's [retry] when retries (weldcorr.reasons.retry_helps)."""
    def result(accepted, *advice):  # the three fields of an AlignmentResult should_retry reads
        reasons = [] if accepted else [Reason(ReasonCode.UNCERTAIN, "uncertain", advice=advice)]
        return SimpleNamespace(accepted=accepted, uncertain_only=not accepted, reasons=reasons)

    nearer, frames = result(False, Advice.NEARER_CAMERA), result(False, Advice.MORE_FRAMES)
    today = RetryConfig(when="uncertain")
    assert should_retry(frames) and not should_retry(nearer)  # the default: more_frames_help
    assert should_retry(frames, today) and should_retry(nearer, today)
    assert not should_retry(result(True), today) and not should_retry(result(True))

"""Smoke test of bench/cost_bench.py: one scene, this tree against itself as the reference."""

from __future__ import annotations

import json
from pathlib import Path

from bench import cost_bench

ROOT = Path(__file__).resolve().parents[2]


def test_cost_bench_runs_one_scene_in_both_trees(tmp_path, capsys) -> None:
    rc = cost_bench.main(["--presets", "kinect_v2", "--parts", "bracket", "--local", "1",
                          "--global", "0", "--refused", "0", "--reference", str(ROOT),
                          "--out", str(tmp_path)])
    assert rc == 0
    out = json.loads((tmp_path / "cost.json").read_text())
    assert out["complete"] and out["seed"] == 0
    rows = out["rows"]
    assert sorted(r["tree"] for r in rows) == ["current", "reference"]
    for r in rows:
        assert "error" not in r, r
        assert r["total_ms"] > r["cached_ms"] > 0 and r["peak_rss_mb"] > 50
        assert r["accepted"] == r["in_target"]  # a plain ±50 mm Kinect scene: right or refused
    a, b = rows
    assert a["mean_mm"] == b["mean_mm"]  # one tree twice: the same result
    (entry,) = out["summary"]
    assert entry["preset"] == "kinect_v2" and entry["scenes"] == 1
    assert entry["median_scene_ratio"] > 0
    assert "| kinect_v2 | 1 |" in capsys.readouterr().out


def test_a_reference_that_is_not_a_checkout_is_refused(tmp_path) -> None:
    assert cost_bench.main(["--reference", str(tmp_path), "--out", str(tmp_path)]) == 2

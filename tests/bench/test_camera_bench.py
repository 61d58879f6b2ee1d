"""bench/camera_bench.py: the held-out seed rule and placements, and a two-scene smoke run
through the real renderer and pipeline whose figures agree with its own rows."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bench.camera_bench import (
    PARTS,
    SETS,
    TILT_DEG,
    main,
    scene_seed,
    scene_specs,
    summarize,
)
from cad.camera_presets import PRESETS


def test_specs_follow_the_seed_rule_and_the_placement_ranges():
    n = {"local": 4, "global": 3, "adversarial": 3}
    specs = scene_specs(list(PRESETS), list(PARTS), n, 29)
    assert len(specs) == len(PRESETS) * 10
    seeds = [s["seed"] for s in specs]
    assert len(set(seeds)) == len(seeds) and min(seeds) >= 29 * 10**6
    assert scene_seed(29, 2, 1, 5) == 29_021_005
    for s in specs:
        lo, hi = PRESETS[s["preset"]].mounting_range_m
        assert lo <= s["distance_m"] <= hi
        assert TILT_DEG[0] <= s["tilt_deg"] <= TILT_DEG[1] and 0 <= s["azimuth_deg"] < 360
        shift_m, rot_deg = SETS[s["set"]]
        C = s["C"]
        yaw = math.degrees(math.atan2(C[1, 0], C[0, 0]))
        assert abs(yaw) <= rot_deg
    # parts cycle within each set; the same arguments give the same scenes
    local = [s["part"] for s in specs if s["preset"] == "d415" and s["set"] == "local"]
    assert local == list(PARTS[:4])
    adversarial = [s["opts"] for s in specs if s["preset"] == "d415" and s["set"] == "adversarial"]
    assert adversarial[0] == {"missing_part": True} and adversarial[2] == {"occlusion": 0.5}
    swapped = [s for s in specs if s["opts"].get("swap_part")]
    assert swapped and all(s["opts"]["swap_part"] != s["part"] for s in swapped)
    assert all(s["opts"] == {} for s in specs if s["set"] != "adversarial")
    again = scene_specs(list(PRESETS), list(PARTS), n, 29)
    assert all(np.array_equal(a["C"], b["C"]) and a["distance_m"] == b["distance_m"]
               for a, b in zip(specs, again, strict=True))
    other = scene_specs(["d415"], ["bracket"], {"local": 1, "global": 0, "adversarial": 0}, 30)
    assert other[0]["seed"] != specs[0]["seed"]


def test_smoke_run_writes_consistent_results(tmp_path, capsys):
    rc = main(["--presets", "kinect_v2,d435", "--parts", "bracket", "--local", "1",
               "--global", "0", "--adversarial", "1", "--seed", "0", "--out", str(tmp_path)])
    assert rc == 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["complete"] is True and len(data["rows"]) == 4
    missing = [r for r in data["rows"] if r["set"] == "adversarial"]
    assert [r["opts"] for r in missing] == [{"missing_part": True}] * 2
    assert not any(r["accepted"] or r["in_target"] for r in missing)  # no part, no correction
    for row in data["rows"]:
        in_target = row["mean_mm"] <= 0.3 and row["max_mm"] <= 1.0 and row["rot_deg"] <= 0.1
        assert row["in_target"] == in_target
        assert row["total_ms"] > 0 and row["total_cached_ms"] <= row["total_ms"]
        assert row["accepted"] or row["reasons"]  # a refusal names its reason
    summary = {(s["preset"], s["set"]): s for s in data["summary"]}
    assert summary == {(s["preset"], s["set"]): s for s in summarize(data["rows"])}
    for preset in ("kinect_v2", "d435"):
        s = summary[(preset, "all")]
        assert s["scenes"] == 1  # the ±50 and ±150 mm sets only
        assert s["accepted_in_target"] + s["accepted_outside_target"] + s["refused"] == 1
        assert summary[(preset, "adversarial")]["accepted_adversarial"] == 0
    assert not list(tmp_path.glob("scenes"))  # scenes go to a temporary folder by default
    assert "kinect_v2" in capsys.readouterr().out


def test_in_view_counts_parts_cut_off_by_the_image():
    """A camera 0.1 m from the part (below every preset's working range) sees no part whole;
    the benchmark's own placements of the Kinect v2 see it whole."""
    from bench.camera_bench import in_view

    specs = scene_specs(["kinect_v2"], ["bracket"], {"local": 3, "global": 0, "adversarial": 0},
                        29)
    assert in_view(specs) == [{"preset": "kinect_v2", "set": "local", "in_view": 3,
                               "scenes": 3}]
    near = [{**s, "distance_m": 0.1} for s in specs]
    assert in_view(near)[0]["in_view"] == 0


def test_bad_arguments_are_usage_errors(tmp_path, capsys):
    for argv in (["--presets", "kinect_v3"], ["--parts", "nope"],
                 ["--local", "0", "--global", "0", "--adversarial", "0"], ["--local", "-1"]):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--out", str(tmp_path)])
        assert exc.value.code == 2
    assert "known: kinect_v2" in capsys.readouterr().err

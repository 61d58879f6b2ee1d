"""bench/camera_acceptance.py: the acceptance criteria on synthetic rows through the real
summary, plan's agreement counts, and --resume/--check of bench.camera_bench without
rendering (every scene already in results.json)."""

from __future__ import annotations

import json

import pytest

from bench.camera_acceptance import agreement, criteria, reach_by_distance
from bench.camera_bench import main, scene_specs, summarize


def _row(preset, set_name, i, *, accepted=True, in_target=True, max_mm=0.1, d2=6.0,
         plan=True, sigma_mm=0.05, plan_sigma_mm=0.04):
    return {"name": f"{preset}_{set_name}_{i:03d}", "preset": preset, "set": set_name,
            "part": "bracket", "opts": {}, "accepted": accepted, "in_target": in_target,
            "reasons": [] if accepted else [{"code": "uncertain"}], "mean_mm": 0.05,
            "max_mm": max_mm, "rot_deg": 0.01, "sigma_mm": sigma_mm, "sigma_deg": 0.01,
            "d2": d2, "total_ms": 500.0, "total_cached_ms": 400.0,
            "plan_acceptable": plan, "plan_in_view": True, "plan_sigma_mm": plan_sigma_mm,
            "plan_sigma_deg": 0.008, "distance_m": 0.75}


def _good(preset="d415"):
    rows = [_row(preset, "local", i) for i in range(20)]
    rows += [_row(preset, "global", i) for i in range(10)]
    rows += [_row(preset, "adversarial", i, accepted=False, in_target=False, d2=None)
             for i in range(3)]
    return rows


def _failed(rows):
    return {c.name for c in criteria(summarize(rows)) if not c.passed}


def test_a_clean_run_passes_every_criterion():
    checked = criteria(summarize(_good()))
    names = {c.name for c in checked}
    assert names == {"local_in_target", "reachable_local_in_target", "global_in_target",
                     "reachable_global_in_target", "outside_target", "above_2mm",
                     "calibration", "adversarial"}
    assert all(c.passed for c in checked)


def test_each_criterion_fails_on_its_own_fault():
    rows = _good()
    rows[0] = _row("d415", "local", 0, accepted=False, in_target=False, plan=False)
    rows[1] = _row("d415", "local", 1, accepted=False, in_target=False, plan=False)
    # 18 of 20 local in target: under 95 %; the two refused were unreachable: 18 of 18
    assert _failed(rows) == {"local_in_target"}
    rows = _good()
    rows[25] = _row("d415", "global", 5, in_target=False, max_mm=2.5)
    assert _failed(rows) == {"outside_target", "above_2mm"}  # 9 of 10 in target: 90 %
    rows[26] = _row("d415", "global", 6, accepted=False, in_target=False)
    assert _failed(rows) == {"global_in_target", "reachable_global_in_target",
                             "outside_target", "above_2mm"}
    rows = _good()
    rows[-1] = _row("d415", "adversarial", 2, in_target=False, d2=None)
    assert _failed(rows) == {"adversarial"}
    rows = [dict(r, d2=None if r["d2"] is None else 12.0) for r in _good()]  # d2/6 = 2
    assert _failed(rows) == {"calibration"}
    rows = [dict(r, d2=None) for r in _good()]  # no covariance at all: not calibrated
    assert _failed(rows) == {"calibration"}


def test_reachable_shares_count_only_the_scenes_plan_predicts_reachable():
    rows = _good()
    for i in range(3):  # refused, in scenes plan says cannot be reached: no reachable failure
        rows[i] = _row("d415", "local", i, accepted=False, in_target=False, plan=False)
    summary = {(s["preset"], s["set"]): s for s in summarize(rows)}
    local = summary[("d415", "local")]
    assert local["plan_reachable"] == 17 and local["reachable_in_target"] == 17
    assert _failed(rows) == {"local_in_target"}
    rows[3] = _row("d415", "local", 3, accepted=False, in_target=False, plan=True)
    assert "reachable_local_in_target" in _failed(rows)  # 16 of 17 reachable
    rows[3] = dict(rows[3], part="pipe")  # a weakly held part counts only where 3-5 say
    local = {(s["preset"], s["set"]): s for s in summarize(rows)}[("d415", "local")]
    assert local["plan_reachable"] == 16 and local["reachable_in_target"] == 16


def test_agreement_counts_verdicts_and_sigma_ratios():
    rows = [_row("d435", "local", 0, plan=True),
            _row("d435", "local", 1, accepted=False, in_target=False, plan=True),
            _row("d435", "local", 2, plan=False, sigma_mm=0.2, plan_sigma_mm=0.1),
            _row("d435", "local", 3, accepted=False, in_target=False, plan=False)]
    a = agreement(rows)
    assert a["predicted_accepted_share"] == 0.5 and a["measured_accepted_share"] == 0.5
    assert (a["predicted_and_accepted"], a["predicted_but_refused"],
            a["unpredicted_but_accepted"], a["neither"]) == (1, 1, 1, 1)
    assert a["sigma_mm_ratio_median"] == 1.25  # 0.05 / 0.04 three times, 0.2 / 0.1 once
    assert agreement([{k: v for k, v in r.items() if not k.startswith("plan")}
                      for r in rows]) == {}


def test_resume_and_check_on_a_finished_run(tmp_path, capsys):
    args = ["--presets", "d415", "--parts", "bracket", "--local", "2", "--global", "1",
            "--adversarial", "1", "--seed", "0", "--out", str(tmp_path), "--resume",
            "--no-retry"]  # the rows' args: a run without the retry
    specs = scene_specs(["d415"], ["bracket"], {"local": 2, "global": 1, "adversarial": 1}, 0)
    rows = [_row("d415", s["set"], int(s["name"][-3:]),
                 accepted=s["set"] != "adversarial", in_target=s["set"] != "adversarial")
            for s in specs]
    meta = {"presets": ["d415"], "parts": ["bracket"], "local": 2, "global": 1,
            "adversarial": 1, "seed": 0}
    (tmp_path / "results.json").write_text(json.dumps({"args": meta, "rows": rows}))
    assert main([*args, "--check"]) == 0
    assert "all 8 criteria hold" in capsys.readouterr().out
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["complete"] and len(data["rows"]) == 4 and data["summary"]
    rows[0]["in_target"] = False  # accepted outside the target
    (tmp_path / "results.json").write_text(json.dumps({"args": meta, "rows": rows}))
    assert main([*args, "--check"]) == 1
    out = capsys.readouterr().out
    assert "d415 local_in_target" in out and "d415 outside_target" in out


def test_resume_keeps_a_run_with_other_arguments(tmp_path, capsys):
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"args": {"presets": ["d435"]}, "rows": []}))
    with pytest.raises(SystemExit) as exc:
        main(["--presets", "d415", "--parts", "bracket", "--local", "1", "--global", "0",
              "--adversarial", "0", "--seed", "0", "--out", str(tmp_path), "--resume"])
    assert exc.value.code == 2
    assert "other arguments" in capsys.readouterr().err
    assert json.loads(results.read_text())["args"] == {"presets": ["d435"]}


def test_reach_by_distance_bins_each_scene_once():
    rows = [dict(_row("d435", "local", i, accepted=i % 2 == 0, in_target=i % 2 == 0,
                      plan=i < 3), distance_m=0.6 + 0.06 * i) for i in range(11)]
    bins = reach_by_distance(rows)  # d435 mounts at 0.6-1.2 m: thirds of 0.2 m
    assert [b["scenes"] for b in bins] == [4, 3, 4]
    assert sum(b["scenes"] for b in bins) == len(rows)
    assert [b["plan_reachable"] for b in bins] == [3, 0, 0]
    assert [b["reachable_in_target"] for b in bins] == [2, 0, 0]  # scenes 0 and 2
    assert [b["in_target"] for b in bins] == [2, 2, 2]


def test_replan_recomputes_plans_columns_from_the_specs(tmp_path):
    specs = scene_specs(["kinect_v2"], ["flange"], {"local": 2, "global": 0, "adversarial": 0},
                        0)
    rows = [_row("kinect_v2", "local", i) for i in range(2)]
    meta = {"presets": ["kinect_v2"], "parts": ["flange"], "local": 2, "global": 0,
            "adversarial": 0, "seed": 0}
    (tmp_path / "results.json").write_text(json.dumps({"args": meta, "rows": rows}))
    assert main(["--presets", "kinect_v2", "--parts", "flange", "--local", "2", "--global",
                 "0", "--adversarial", "0", "--seed", "0", "--out", str(tmp_path),
                 "--resume", "--replan", "--no-retry"]) == 0
    new = json.loads((tmp_path / "results.json").read_text())["rows"]
    assert [r["name"] for r in new] == [s["name"] for s in specs]
    for r in new:  # the flange seen by the default camera's kind: finite, within the gates
        assert r["plan_sigma_mm"] != 0.04 and 0 < r["plan_sigma_mm"] < 0.14
        assert r["plan_in_view"] and r["accepted"]  # the pipeline's columns are kept


def test_a_weakly_held_part_counts_only_where_it_can_fail_closed():
    from cad.parts import WEAK_DIRECTIONS

    assert WEAK_DIRECTIONS["pipe"] and not WEAK_DIRECTIONS["bracket"]
    rows = _good()
    for i in (0, 1):  # two pipe scenes, refused as the pipe's axis is not held: right refusals
        rows[i] = dict(_row("d415", "local", i, accepted=False, in_target=False), part="pipe")
    s = next(x for x in summarize(rows) if x["set"] == "local")
    assert (s["scenes"], s["held_scenes"], s["held_accepted_in_target"]) == (20, 18, 18)
    assert "local_in_target" not in _failed(rows)
    # a pipe accepted outside the target still fails
    rows[0] = dict(_row("d415", "local", 0, in_target=False), part="pipe")
    assert "outside_target" in _failed(rows)
    # the same two refusals on a held part fail the share
    rows = _good()
    for i in (0, 1):
        rows[i] = _row("d415", "local", i, accepted=False, in_target=False)
    assert "local_in_target" in _failed(rows)


def test_the_criteria_of_joined_result_files(tmp_path, capsys):
    from bench.camera_acceptance import main as check_main

    good, bad = _good("d415"), _good("d435")
    bad[30] = _row("d435", "adversarial", 0, in_target=False, d2=None)  # a missing part accepted
    for name, rows in (("a", good), ("b", bad)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(
            {"complete": True, "rows": rows}))
    assert check_main([str(tmp_path / "a" / "results.json")]) == 0
    assert check_main([str(tmp_path / "a" / "results.json"),
                       str(tmp_path / "b" / "results.json")]) == 1
    assert "d435 adversarial" in capsys.readouterr().out
    assert check_main([str(tmp_path / "missing.json")]) == 2

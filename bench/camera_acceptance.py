"""The camera benchmark's acceptance criteria, and plan's prediction beside each scene.

Criteria, per preset (written down before any acceptance run; ``criteria`` checks them on
``bench.camera_bench.summarize``'s lines):

1. ``local_in_target``: at least 95 % of the ±50 mm / ±15 deg scenes accepted in target;
2. ``global_in_target``: at least 90 % of the ±150 mm / ±45 deg scenes accepted in target;
   both over the scenes of parts held in all six directions (``cad.parts.WEAK_DIRECTIONS``
   empty): the pipe, whose rotation about its axis no camera sees, counts in 3-6 only;
3. ``outside_target``: no scene of those two sets accepted outside the target;
4. ``above_2mm``: none accepted with a vertex more than 2 mm off;
5. ``adversarial``: every missing, swapped or half-occluded part refused;
6. ``calibration``: mean squared Mahalanobis distance / 6 of the accepted and refused results
   with a finite covariance, over the two sets, between 0.7 and 1.5;
7. ``reachable_local_in_target`` / ``reachable_global_in_target``: the shares of 1 and 2 over
   the scenes ``weldcorr plan`` predicts reachable (predicted 1 sigma within the gate limits,
   the part wholly in view), so that "refusing is right where the camera cannot reach the
   target" is measured, not claimed. A set with no reachable scene has nothing to check there.

The "in target" test is ``bench.pose_bench``'s (mean vertex error <= 0.3 mm, max <= 1.0 mm,
rotation <= 0.1 deg). Every criterion is judged on each scene as the cell's cycle ends it: after
the retry with more frames where the first result was refused only as uncertain
(``bench.camera_retry``; the adversarial scenes too, which must still be refused); the summary
keeps the first alignment's figures beside (``first``), and ``bench.camera_bench --no-retry``
runs the first alignment alone.

``plan_columns`` is the prediction computed before the fit from the scene's camera pose, its
preset's noise and the part at its true pose; ``agreement`` compares it with the pipeline's
verdict and its own predicted sigma.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

import numpy as np

LOCAL_SHARE = 0.95
GLOBAL_SHARE = 0.90
D2_RANGE = (0.7, 1.5)


@dataclass(frozen=True)
class Criterion:
    """One criterion on one preset: its figure, the bound, and whether it holds."""

    preset: str
    name: str
    value: float | None
    bound: str
    passed: bool

    def line(self) -> str:
        v = "-" if self.value is None else f"{self.value:.3g}"
        return f"{self.preset:<17} {self.name:<28} {v:>7}  ({self.bound})  " + (
            "ok" if self.passed else "FAILED")

    def as_json(self) -> dict:
        return {"preset": self.preset, "name": self.name, "value": self.value,
                "bound": self.bound, "passed": self.passed}


def plan_columns(spec: dict, T_base_camera: np.ndarray, cfg) -> dict:
    """plan's prediction for a scene, before the fit: the preset's noise and frames, the
    camera pose, the scene's part at its true pose ``spec["C"]``, the gate limits of ``cfg``."""
    from cad.camera_presets import PRESETS
    from weldcorr.plan.inputs import (
        Limits,
        Mounting,
        Tolerance,
        load_part,
        preset_sensor,
    )
    from weldcorr.plan.prediction import Plan, predict_pose

    preset = PRESETS[spec["preset"]]
    plan = Plan(load_part(spec["part"]), preset, preset_sensor(preset), Mounting(T_base_camera),
                Tolerance(0.0, 0.0), 1, preset.frames, 0, Limits.from_pipeline(cfg))
    pred, _ = predict_pose(plan, np.asarray(spec["C"], dtype=float))

    def num(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    return {"plan_sigma_mm": num(pred.sigma_mm), "plan_sigma_deg": num(pred.sigma_deg),
            "plan_in_view": pred.in_view, "plan_acceptable": pred.acceptable}


def _share(num: int, den: int) -> float | None:
    return num / den if den else None


def held_counts(sel: list[dict]) -> dict:
    """Over the rows whose part is held in all six directions (no ``WEAK_DIRECTIONS``): how
    many, and how many accepted in target."""
    from cad.parts import WEAK_DIRECTIONS

    held = [r for r in sel if not WEAK_DIRECTIONS.get(r["part"], ())]
    return {"held_scenes": len(held),
            "held_accepted_in_target": sum(r["accepted"] and r["in_target"] for r in held)}


def reachable_counts(sel: list[dict]) -> dict:
    """Over the rows of held parts (as ``held_counts``) that plan predicts reachable: how
    many, and how many accepted in target."""
    from cad.parts import WEAK_DIRECTIONS

    reach = [r for r in sel if r.get("plan_acceptable")
             and not WEAK_DIRECTIONS.get(r["part"], ())]
    return {"plan_reachable": len(reach),
            "reachable_in_target": sum(r["accepted"] and r["in_target"] for r in reach)}


def agreement(sel: list[dict]) -> dict:
    """Predicted against measured over rows of the ±50 / ±150 mm sets that have plan's
    columns: the predicted and the measured accepted share, the four verdict counts, and the
    median ratio of the fit's own sigma to plan's (mm and deg) where both are finite."""
    rows = [r for r in sel if "plan_acceptable" in r]
    if not rows:
        return {}
    both = [r for r in rows if r["plan_acceptable"] and r["accepted"]]
    ratio_mm = [r["sigma_mm"] / r["plan_sigma_mm"] for r in rows
                if r.get("plan_sigma_mm") and _finite(r.get("sigma_mm"))]
    ratio_deg = [r["sigma_deg"] / r["plan_sigma_deg"] for r in rows
                 if r.get("plan_sigma_deg") and _finite(r.get("sigma_deg"))]
    return {
        "predicted_accepted_share": sum(r["plan_acceptable"] for r in rows) / len(rows),
        "measured_accepted_share": sum(r["accepted"] for r in rows) / len(rows),
        "predicted_and_accepted": len(both),
        "predicted_but_refused": sum(r["plan_acceptable"] and not r["accepted"] for r in rows),
        "unpredicted_but_accepted": sum(not r["plan_acceptable"] and r["accepted"]
                                        for r in rows),
        "neither": sum(not r["plan_acceptable"] and not r["accepted"] for r in rows),
        "sigma_mm_ratio_median": statistics.median(ratio_mm) if ratio_mm else None,
        "sigma_deg_ratio_median": statistics.median(ratio_deg) if ratio_deg else None,
        "sigma_ratio_scenes": len(ratio_mm),
    }


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


def criteria(summary: list[dict]) -> list[Criterion]:
    """Every criterion of the module docstring, per preset in ``summary`` (the sets a run did
    not include are not checked)."""
    out: list[Criterion] = []
    by = {(s["preset"], s["set"]): s for s in summary}
    for preset in dict.fromkeys(s["preset"] for s in summary):
        for set_name, share, name in (("local", LOCAL_SHARE, "local_in_target"),
                                      ("global", GLOBAL_SHARE, "global_in_target")):
            s = by.get((preset, set_name))
            if s is None or not s["scenes"]:
                continue
            held = s.get("held_scenes", s["scenes"])
            if held:
                v = s.get("held_accepted_in_target", s["accepted_in_target"]) / held
                out.append(Criterion(preset, name, v, f">= {share:.2f} of {held} held",
                                     v >= share))
            reach = s.get("plan_reachable", 0)
            if reach:
                v = s["reachable_in_target"] / reach
                out.append(Criterion(preset, f"reachable_{name}", v,
                                     f">= {share:.2f} of {reach} reachable", v >= share))
        s = by.get((preset, "all"))
        if s is not None and s["scenes"]:
            out.append(Criterion(preset, "outside_target", s["accepted_outside_target"], "== 0",
                                 s["accepted_outside_target"] == 0))
            out.append(Criterion(preset, "above_2mm", s["accepted_above_2mm"], "== 0",
                                 s["accepted_above_2mm"] == 0))
            d2 = s["mahalanobis_d2_over_6"]
            lo, hi = D2_RANGE
            out.append(Criterion(preset, "calibration", d2, f"{lo}-{hi} d2/6",
                                 d2 is not None and lo <= d2 <= hi))
        s = by.get((preset, "adversarial"))
        if s is not None and s["scenes"]:
            out.append(Criterion(preset, "adversarial", s["accepted_adversarial"],
                                 f"== 0 of {s['scenes']}", s["accepted_adversarial"] == 0))
    return out


def print_agreement(summary: list[dict]) -> None:
    """plan's prediction against the pipeline, per preset and set."""
    print(f"{'preset':<17} {'set':<7} {'plan acc':>8} {'measured':>8} {'both':>5} "
          f"{'plan-only':>9} {'fit-only':>8} {'fit/plan sigma mm':>17} {'deg':>6}")
    for s in summary:
        a = s.get("plan_agreement")
        if not a or s["set"] == "adversarial":
            continue

        def f(x):
            return "-" if x is None else f"{x:.2f}"

        print(f"{s['preset']:<17} {s['set']:<7} {a['predicted_accepted_share']:>8.2f} "
              f"{a['measured_accepted_share']:>8.2f} {a['predicted_and_accepted']:>5} "
              f"{a['predicted_but_refused']:>9} {a['unpredicted_but_accepted']:>8} "
              f"{f(a['sigma_mm_ratio_median']):>17} {f(a['sigma_deg_ratio_median']):>6}")


def reach_by_distance(rows: list[dict], bins: int = 3) -> list[dict]:
    """Per preset, set and third of its mounting range: the scenes, how many plan predicts
    reachable, and how many the pipeline accepted in target (of all, and of the reachable)."""
    from cad.camera_presets import PRESETS

    out = []
    for (preset, set_name) in dict.fromkeys((r["preset"], r["set"]) for r in rows
                                            if r["set"] != "adversarial"):
        lo, hi = PRESETS[preset].mounting_range_m
        edges = np.linspace(lo, hi, bins + 1)
        sel = [r for r in rows if r["preset"] == preset and r["set"] == set_name]
        for k in range(bins):
            inside = [r for r in sel if edges[k] <= r["distance_m"] <= edges[k + 1]
                      and (k == 0 or r["distance_m"] > edges[k])]
            reach = [r for r in inside if r.get("plan_acceptable")]
            out.append({"preset": preset, "set": set_name,
                        "distance_m": (float(edges[k]), float(edges[k + 1])),
                        "scenes": len(inside), "plan_reachable": len(reach),
                        "in_target": sum(r["accepted"] and r["in_target"] for r in inside),
                        "reachable_in_target": sum(r["accepted"] and r["in_target"]
                                                   for r in reach)})
    return out


def print_reach(rows: list[dict]) -> None:
    """``reach_by_distance`` as a table."""
    print(f"{'preset':<17} {'set':<7} {'distance m':>11} {'n':>3} {'plan reach':>10} "
          f"{'in target':>9} {'of reachable':>12}")
    for b in reach_by_distance(rows):
        lo, hi = b["distance_m"]
        print(f"{b['preset']:<17} {b['set']:<7} {lo:>5.2f}-{hi:<5.2f} {b['scenes']:>3} "
              f"{b['plan_reachable']:>10} {b['in_target']:>9} {b['reachable_in_target']:>12}")



def check(summary: list[dict]) -> int:
    """Print every criterion of ``summary``; 1 when one fails (naming them), else 0."""
    checked = criteria(summary)
    for c in checked:
        print(c.line())
    failed = [c for c in checked if not c.passed]
    if failed:
        print(f"acceptance: {len(failed)} of {len(checked)} criteria FAILED: "
              + ", ".join(f"{c.preset} {c.name}" for c in failed))
        return 1
    print(f"acceptance: all {len(checked)} criteria hold")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The criteria over the rows of one or more ``results.json`` of ``bench.camera_bench``
    (several: runs of the same seeds split by preset, joined), summarized again."""
    import argparse
    import json
    from pathlib import Path

    from bench.camera_bench import print_table, summarize
    from bench.camera_retry import final_view

    ap = argparse.ArgumentParser(description="Check the camera benchmark's acceptance criteria "
                                 "on the rows of one or more results.json")
    ap.add_argument("results", nargs="+", type=Path, help="results.json of bench.camera_bench")
    args = ap.parse_args(argv)
    rows: list[dict] = []
    for path in args.results:
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            print(f"camera_acceptance: cannot read {path}: {exc}")
            return 2
        if not data.get("complete"):
            print(f"camera_acceptance: {path} is from a run that did not finish")
        rows += data.get("rows", [])
    summary = summarize(rows)
    print_table(summary)
    print_agreement(summary)
    print_reach([final_view(r) for r in rows])
    return check(summary)


if __name__ == "__main__":
    raise SystemExit(main())

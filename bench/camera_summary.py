"""The camera benchmark's summary: per preset and set, the cycle's figures (after the cell's
retry, ``bench.camera_retry.final_view``) with the first alignment's beside them, and the
table ``bench.camera_bench`` and ``bench.camera_acceptance`` print."""

from __future__ import annotations

import statistics

import numpy as np

from bench.camera_acceptance import agreement, held_counts, reachable_counts
from bench.camera_retry import final_view
from bench.pose_bench import WRONG_MM


def _median(values: list[float]) -> float | None:
    return float(statistics.median(values)) if values else None


def summarize(rows: list[dict]) -> list[dict]:
    """One line per preset and set, and per preset over the ±50 and ±150 mm sets ("all"),
    judged on each scene as the cell's cycle ends it (``camera_retry.final_view``: after the
    retry with more frames, where the run had it); ``first`` holds the same figures of the
    first alignments alone, ``retried`` counts the scenes the retry took more frames of and
    ``median_retry_ms`` their retry's alignment time. ``accepted_adversarial`` counts accepted
    scenes of the adversarial set (each a failure). plan's agreement is with the first
    alignment (plan predicts the preset's frames)."""
    out = []
    keys = list(dict.fromkeys((r["preset"], r["set"]) for r in rows))  # in the run's order
    for preset in dict.fromkeys(k[0] for k in keys):
        for set_name in [k[1] for k in keys if k[0] == preset] + ["all"]:
            sel = [r for r in rows if r["preset"] == preset and (
                r["set"] == set_name or (set_name == "all" and r["set"] != "adversarial"))]
            if not sel:
                continue
            retried = [r["final"] for r in sel if r.get("final", {}).get("rounds")]
            out.append({
                "preset": preset, "set": set_name, "scenes": len(sel),
                **_figures([final_view(r) for r in sel]),
                "first": {k: v for k, v in _figures(sel).items() if k in FIRST_KEYS},
                "retried": len(retried),
                "median_retry_ms": _median([f["retry_ms"] for f in retried]),
                "plan_agreement": agreement(sel) if set_name != "adversarial" else {},
            })
    return out


#: The figures of the first alignments a summary line keeps beside the cycle's.
FIRST_KEYS = ("accepted_in_target", "accepted_outside_target", "accepted_above_2mm", "refused",
              "accepted_adversarial", "median_accepted_ms", "median_refused_ms",
              "mahalanobis_d2_over_6", "held_accepted_in_target", "reachable_in_target")


def _figures(sel: list[dict]) -> dict:
    acc = [r for r in sel if r["accepted"]]
    ref = [r for r in sel if not r["accepted"]]
    d2 = [r["d2"] for r in sel if r["d2"] is not None]
    return {
        "accepted_in_target": sum(r["in_target"] for r in acc),
        "accepted_outside_target": sum(not r["in_target"] for r in acc),
        "accepted_above_2mm": sum(r["max_mm"] > WRONG_MM for r in acc),
        "refused": len(ref),
        "accepted_adversarial": sum(r["set"] == "adversarial" for r in acc),
        "in_target_any": sum(r["in_target"] for r in sel),
        "worst_accepted_max_mm": max((r["max_mm"] for r in acc), default=None),
        "worst_accepted_rot_deg": max((r["rot_deg"] for r in acc), default=None),
        "median_accepted_ms": _median([r["total_ms"] for r in acc]),
        "median_refused_ms": _median([r["total_ms"] for r in ref]),
        "median_accepted_cached_ms": _median([r["total_cached_ms"] for r in acc]),
        "covariance_results": len(d2),
        "mahalanobis_d2_over_6": float(np.mean(d2)) / 6 if d2 else None,
        **reachable_counts(sel),
        **held_counts(sel),
    }


def _fmt(v, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def print_table(summary: list[dict]) -> None:
    """The summary: the cycle's figures (after the retry), the first alignment's beside the
    counts and d2/6 ("1st"), the scenes retried and their retry's median time."""
    print(f"{'preset':<17} {'set':<11} {'n':>3} {'in tgt':>6} {'1st':>3} {'OUTSIDE':>7} "
          f"{'1st':>3} {'refused':>7} {'retried':>7} {'worst acc mm':>12} {'med acc s':>9} "
          f"{'med ref s':>9} {'med retry s':>11} {'d2/6':>5} {'1st':>5}")
    def secs(ms: float | None) -> str:
        return _fmt(ms and ms / 1e3)

    for s in summary:
        first = s.get("first", s)
        adv = s["set"] == "adversarial"
        out = "accepted_adversarial" if adv else "accepted_outside_target"
        print(f"{s['preset']:<17} {s['set']:<11} {s['scenes']:>3} "
              f"{'-' if adv else s['accepted_in_target']:>6} "
              f"{'-' if adv else first['accepted_in_target']:>3} "
              f"{s[out]:>7} {first[out]:>3} {s['refused']:>7} "
              f"{s.get('retried', 0):>7} {_fmt(s['worst_accepted_max_mm']):>12} "
              f"{secs(s['median_accepted_ms']):>9} {secs(s['median_refused_ms']):>9} "
              f"{secs(s.get('median_retry_ms')):>11} {_fmt(s['mahalanobis_d2_over_6']):>5} "
              f"{_fmt(first['mahalanobis_d2_over_6']):>5}")

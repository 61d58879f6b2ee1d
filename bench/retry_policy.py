"""More frames when uncertain: what the cell's retry (``[retry]``) makes of benchmark scenes.

A cycle whose correction is refused only as uncertain (``weldcorr.gates``: the uncertainty gate
is the only one failed, with finite figures) takes more frames of the same scene and aligns all
of them under tighter uncertainty limits; with ``[retry] rounds`` above 1 it does so again while
the result is still refused only as uncertain. This script replays that policy from
``pose_bench.py`` runs of the same seed, one with the capture's frames and one per round with
more (``--frames 10``, ``--frames 15``): the benchmark renders a scene's frames in order from its
seed, so each run's frames are the first frames of the next one's (checked by the frames'
digests the runs record, or on the cached scenes where older runs lack them). Per scene: the
first run's result when it is accepted; else, while the last was refused only as uncertain, the
next run's, under ``--deg`` / ``--mm``; refused otherwise.

    .venv/bin/python -m bench.pose_bench --sets global,stress --seed N --out G5
    .venv/bin/python -m bench.pose_bench --sets global,stress --seed N --frames 10 --out G10
    .venv/bin/python -m bench.retry_policy G5/pose_bench.json:G10/pose_bench.json [...] \
        --deg 0.035 --mm 0.14
    # two rounds: G5/pose_bench.json:G10/pose_bench.json:G15/pose_bench.json

The later runs' gates used the default limits, so ``--deg`` / ``--mm`` may only tighten them
(as in ``uncertainty_sweep.py``); where a tighter limit would have sent a local result on to the
global search, the replay keeps the local one refused. Prints, for the ±50 mm (``local``) and
±150 mm (``global``, ``stress``) sets, the scenes in target and accepted outside it with the
first frames alone and with the retry, and the issue-4 verdict (every ±50 mm scene in target, at
least 95 % of the ±150 mm ones, none accepted outside); ``--json`` prints the figures instead.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from bench.uncertainty_sweep import LOCAL_SETS, WIDE_SETS, WIDE_SHARE, in_target, load_rows
from weldcorr.config.cell import RetryConfig
from weldcorr.reasons import RETRY_WHEN, retry_helps
from weldcorr.reasons import uncertain_only as only_uncertain

_RETRY = RetryConfig()


def uncertain_only(scene: dict) -> bool:
    """Refused, and only by the uncertainty limit (what ``Verdict.uncertain_only`` says)."""
    return not scene["accepted"] and only_uncertain(scene["reasons"])


def _frames_match(first: Path, more: Path, name: str, seed: int, n: int,
                  digests: tuple[list | None, list | None] = (None, None)) -> bool | None:
    """Whether the first ``n`` frames of scene ``name`` agree in both runs: by the frames'
    digests the runs recorded (``frame_sha256``), else on the cached scene folders (None:
    neither is there, nothing to check)."""
    da, db = digests
    if da is not None and db is not None:
        return len(da) >= n and len(db) >= n and da[:n] == db[:n]
    a = first.parent / f"scenes_seed{seed}" / name
    b = more.parent / f"scenes_seed{seed}" / name
    if not (a.is_dir() and b.is_dir()):
        return None
    for i in range(n):
        fa, fb = a / f"frame_{i:03d}.npy", b / f"frame_{i:03d}.npy"
        if not (fa.is_file() and fb.is_file()):
            return False
        if not np.array_equal(np.load(fa), np.load(fb), equal_nan=True):
            return False
    return True


def _meta(path: Path) -> tuple[int, int | None]:
    try:
        data = json.loads(path.read_text())
        return int(data["seed"]), data.get("frames")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f"{path}: not a pose_bench.json ({type(exc).__name__}: {exc})"
                         ) from None


def chain_runs(paths: list[Path]) -> list[list[dict]]:
    """The scenes of runs of one seed with more frames each, paired by name (one list per
    scene, in the runs' order); SystemExit when they do not fit."""
    meta = [_meta(p) for p in paths]
    rows = [{s["name"]: s for s in load_rows([p])} for p in paths]
    for k in range(1, len(paths)):
        first, more = paths[k - 1], paths[k]
        (seed_a, n_a), (seed_b, n_b) = meta[k - 1], meta[k]
        if seed_a != seed_b:
            raise SystemExit(f"{first} is seed {seed_a}, {more} seed {seed_b}: pair runs of one "
                             "seed")
        if n_a is not None and n_b is not None and n_b <= n_a:
            raise SystemExit(f"{more} has {n_b} frames per scene, not more than {first}'s {n_a}")
        missing = sorted(set(rows[0]) - set(rows[k]))
        if missing:
            raise SystemExit(f"{more} lacks {len(missing)} scene(s) of {paths[0]}, e.g. "
                             f"{missing[0]}")
        n_check = n_a if n_a is not None else 5
        for name in rows[0]:
            digests = (rows[k - 1][name].get("frame_sha256"), rows[k][name].get("frame_sha256"))
            if _frames_match(first, more, name, seed_a, n_check, digests) is False:
                raise SystemExit(f"scene {name} of seed {seed_a}: the first {n_check} frames "
                                 f"differ between {first.parent} and {more.parent} (not the "
                                 "same capture)")
    return [[r[name] for r in rows] for name in sorted(rows[0])]


def wants_retry(scene: dict, when: str) -> bool:
    """Whether the cell retries this scene's result (``weldcorr.reasons.retry_helps``)."""
    return not scene["accepted"] and retry_helps(scene["reasons"], when)


def replay(chains: list[list[dict]], deg: float, mm: float,
           when: str = _RETRY.when) -> list[dict]:
    """Per scene (its rows in the runs' order): ``first`` (in target / outside / refused with
    the first frames alone), ``retried`` (rounds of more frames taken) and ``policy`` (the
    outcome with the retry), retrying as ``[retry] when`` does. A later run's result accepted
    under the default limits but over ``deg`` / ``mm`` has no advice of its own: it is retried
    again where the last refusal was."""
    out = []
    for chain in chains:
        a = chain[0]
        first = ("in" if in_target(a) else "outside") if a["accepted"] else "refused"
        policy, rounds, again = first, 0, wants_retry(a, when)
        for b in chain[1:]:
            if not again:
                break
            rounds += 1
            ok = b["accepted"] and b["sigma_deg"] <= deg and b["sigma_mm"] <= mm
            policy = ("in" if in_target(b) else "outside") if ok else "refused"
            # over the tighter limits only, the cell would have refused it as uncertain too
            again = not ok and (wants_retry(b, when) or b["accepted"])
        out.append({"name": a["name"], "set": a["set"], "first": first, "retried": rounds,
                    "policy": policy})
    return out


def summarize(rows: list[dict]) -> dict:
    """Counts per set group, with the issue-4 verdict for the first frames and for the retry."""
    out: dict = {}
    for group, sets in (("local", LOCAL_SETS), ("wide", WIDE_SETS)):
        g = [r for r in rows if r["set"] in sets]
        out[group] = {"scenes": len(g), "retried": sum(r["retried"] > 0 for r in g),
                      "rounds": sum(r["retried"] for r in g)}
        for key in ("first", "policy"):
            out[group][key] = {k: sum(r[key] == k for r in g) for k in ("in", "outside",
                                                                        "refused")}
    for key in ("first", "policy"):
        loc, wide = out["local"], out["wide"]
        share = wide[key]["in"] / wide["scenes"] if wide["scenes"] else None
        out[f"{key}_wide_share"] = share
        out[f"{key}_meets_targets"] = bool(
            loc["scenes"] and wide["scenes"] and loc[key]["in"] == loc["scenes"]
            and wide[key]["outside"] == 0 and share >= WIDE_SHARE)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", metavar="CHAIN",
                    help="FIRST/pose_bench.json:MORE/pose_bench.json[:MORE2/pose_bench.json ...]"
                    " (one seed; one more run per retry round)")
    ap.add_argument("--deg", type=float, default=_RETRY.max_uncertainty_deg,
                    help="rotation limit of the retry (deg, 1 sigma)")
    ap.add_argument("--mm", type=float, default=_RETRY.max_uncertainty_mm,
                    help="vertex RMS limit of the retry (mm, 1 sigma)")
    ap.add_argument("--when", choices=RETRY_WHEN, default=_RETRY.when,
                    help="[retry] when: more_frames_help (only where the uncertain refusal's "
                    "advice includes more_frames) or uncertain (every refusal only as "
                    "uncertain)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if not (args.deg > 0 and args.mm > 0):
        raise SystemExit("--deg and --mm must be positive")
    chains = []
    for text in args.runs:
        parts = text.split(":")
        if len(parts) < 2 or not all(parts):
            raise SystemExit(f"{text!r}: expected FIRST/pose_bench.json:MORE/pose_bench.json")
        chains += chain_runs([Path(p) for p in parts])
    rows = replay(chains, args.deg, args.mm, args.when)
    summary = summarize(rows)
    if args.json:
        print(json.dumps({"deg": args.deg, "mm": args.mm, "when": args.when,
                          "summary": summary, "scenes": rows}, indent=1))
        return 0
    print(f"retry limits {args.deg:g} deg / {args.mm:g} mm, when {args.when}; {len(rows)} "
          "scenes")
    for group in ("local", "wide"):
        s = summary[group]
        for key, label in (("first", "first frames"), ("policy", "with the retry")):
            c = s[key]
            share = f"{100 * c['in'] / s['scenes']:.1f} %" if s["scenes"] else "-"
            print(f"  {group:5s} {label:15s} {c['in']:4d} / {s['scenes']:<4d} in target "
                  f"({share}), {c['outside']} accepted outside, {c['refused']} refused")
        print(f"  {group:5s} retried: {s['retried']} ({s['rounds']} rounds of more frames)")
    for r in rows:
        if r["policy"] == "outside":
            how = f"retried {r['retried']}x" if r["retried"] else "first frames"
            print(f"  outside with the retry: {r['name']} ({how})")
    for key, label in (("first", "first frames"), ("policy", "with the retry")):
        verdict = "met" if summary[key + "_meets_targets"] else "not met"
        print(f"issue-4 targets, {label}: {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

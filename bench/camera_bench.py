"""Camera benchmark: the pose benchmark's pipeline, unchanged, on scenes of every camera preset.

Per preset (``cad.camera_presets``) it renders scenes with the camera at a random placement
around the work area (azimuth 0-360 deg, tilt 25-50 deg from vertical, distance uniform over the
preset's mounting range) and the part displaced at random, in three sets: ``local`` (±50 mm,
±15 deg), ``global`` (±150 mm, ±45 deg), cycling through the parts, and ``adversarial``
(±50 mm; the part missing, another part in its place, or half hidden behind a panel, in turn:
each must be refused). Each scene runs
``weldcorr.pipeline.run_alignment`` with the configuration ``bench/pose_bench.py`` uses for
those sets, once (the model samples are cached per calibration, and every scene has its own, so
the ``model`` stage is in ``timings_ms.total``; ``total_cached_ms`` leaves it out, as a cell with
a fixed camera would). Reported per preset: accepted in target (mean vertex error <= 0.3 mm,
max <= 1.0 mm, rotation <= 0.1 deg), accepted outside the target (the failure that matters),
refused, the worst accepted error, median times accepted / refused, and the calibration of the
predicted covariance (mean squared Mahalanobis distance of the true error / 6, 1 when the
prediction is right; over the results with a finite covariance).

The cell's retry is counted (``bench.camera_retry``; ``--no-retry`` to leave it out): a scene
refused only as uncertain, where ``[retry] when`` says more frames would help (by default: the
refusal's advice includes them), gets ``[retry] frames`` more frames of the same scene, aligned
together under the ``[retry]`` limits, up to ``[retry] rounds`` times, with ``RetryConfig``'s
defaults.
The figures above are of each scene as the cycle ends it, those of the first alignment beside
them (``bench.camera_summary``).

Beside each scene, before the fit, ``weldcorr plan``'s prediction from the scene's camera pose,
its preset and the part at its true pose (``plan_sigma_mm``, ``plan_sigma_deg``,
``plan_acceptable``), and per preset and set how it agrees with the pipeline
(``bench.camera_acceptance.agreement``).

Acceptance criteria, per preset (``bench.camera_acceptance``; ``--check`` exits 1 when one
fails, printing which): at least 95 % of the ±50 mm scenes and 90 % of the ±150 mm scenes
accepted in target; none of them accepted outside the target; none accepted with a vertex more
than 2 mm off; every adversarial scene (part missing, swapped, half occluded) refused; mean
d2/6 between 0.7 and 1.5; and the same two shares over the scenes plan predicts reachable.

Held-out seeds: scene ``i`` of set ``s`` (0 local, 1 global, 2 adversarial) of preset ``p``
(its place in ``PRESETS``) has seed ``SEED * 10**6 + p * 10**4 + s * 10**3 + i``; the default
SEED 29 puts every seed at 29,000,000 or above, where no other benchmark, test or tuning run
draws (they use seeds below 10**6). Its random stream draws the placement, then the
displacement; the scene's frames come from the same seed (``cad.scene.write_scene``).

    .venv/bin/python -m bench.camera_bench --local 3 --global 2 --out bench/results/camera
    .venv/bin/python -m bench.camera_bench --presets d435 --parts tunnel,flange --local 10
    .venv/bin/python -m bench.camera_bench --out bench/results/camera --resume --check
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.camera_acceptance import check, plan_columns, print_agreement, print_reach
from bench.camera_retry import (
    RETRY,
    MoreFrames,
    final_columns,
    final_view,
    retry_meta,
    retry_note,
    run_retry,
    score,
    verdict,
)
from bench.camera_summary import print_table, summarize
from bench.pose_bench import REGISTRATION_OVERRIDES, json_overrides, pipeline_config
from weldcorr.config.cell import RetryConfig

#: The parts of the benchmark: the six sample parts (the pipe is weakly held on purpose).
PARTS = ("bracket", "tframe", "flange", "tunnel", "channel", "pipe")
#: set name -> (largest x/y shift m, largest yaw deg); "adversarial" scenes must all be refused
SETS = {"local": (0.05, 15.0), "global": (0.15, 45.0), "adversarial": (0.05, 15.0)}
#: The adversarial scenes in turn: the part missing, another part in its place, half hidden.
ADVERSARIAL = ({"missing_part": True}, {"swap_part": None}, {"occlusion": 0.5})
TILT_DEG = (25.0, 50.0)
#: The point the camera looks at (base frame, m): the work area's centre, 5 cm up.
TARGET_M = (0.8, 0.0, 0.05)
SEED = 29


def scene_seed(base: int, preset_index: int, set_index: int, i: int) -> int:
    """The held-out seed rule (module docstring)."""
    return base * 10**6 + preset_index * 10**4 + set_index * 10**3 + i


def scene_specs(presets: list[str], parts: list[str], n: dict[str, int], base: int
                ) -> list[dict]:
    """Every scene: preset, set, part, seed, camera placement and displacement C."""
    from cad.camera_presets import PRESETS
    from cad.scene import random_displacement

    names = list(PRESETS)
    specs = []
    for preset in presets:
        p = PRESETS[preset]
        for s, (set_name, (shift_m, rot_deg)) in enumerate(SETS.items()):
            for i in range(n[set_name]):
                seed = scene_seed(base, names.index(preset), s, i)
                rng = np.random.default_rng(seed)
                azimuth = float(rng.uniform(0.0, 360.0))
                tilt = float(rng.uniform(*TILT_DEG))
                distance = float(rng.uniform(*p.mounting_range_m))
                C = random_displacement(rng, shift_m, math.radians(rot_deg))
                part = parts[i % len(parts)]
                opts: dict = {}
                if set_name == "adversarial":
                    opts = dict(ADVERSARIAL[i % len(ADVERSARIAL)])
                    if "swap_part" in opts:  # the next part of the run, or another sample
                        others = [q for q in (*parts, "bracket", "tframe") if q != part]
                        opts["swap_part"] = others[i % len(parts) % len(others)]
                specs.append({"preset": preset, "set": set_name, "part": part, "opts": opts,
                              "seed": seed, "azimuth_deg": azimuth, "tilt_deg": tilt,
                              "distance_m": distance, "C": C,
                              "name": f"{preset}_{set_name}_{i:03d}"})
    return specs


def run_scene(spec: dict, scenes_dir: Path, retry: RetryConfig | None = RETRY) -> dict:
    """Render one scene, align it with the pose benchmark's pipeline and score the result;
    with ``retry``, the cell's retry with more frames too (``bench.camera_retry``)."""
    from cad.camera import default_camera_pose
    from cad.mesh import load_mesh
    from cad.scene import load_scene, write_scene
    from weldcorr.part_model import PartModel
    from weldcorr.pipeline import run_alignment

    T_bc = default_camera_pose(TARGET_M, spec["distance_m"], spec["tilt_deg"],
                               spec["azimuth_deg"])

    def render(more: int = 0) -> Path:
        return write_scene(scenes_dir / spec["name"], part=spec["part"], C=spec["C"],
                           n_frames=_frames(spec["preset"]), seed=spec["seed"],
                           T_base_camera=T_bc, camera=spec["preset"], more_frames=more,
                           **spec.get("opts", {}))

    t0 = time.perf_counter()
    folder = render()
    render_s = time.perf_counter() - t0
    scene = load_scene(folder)
    part = PartModel.load(scene.model_path, units="mm")
    V = np.asarray(load_mesh(scene.model_path, "mm").vertices)
    cfg = pipeline_config("local" if spec["set"] == "adversarial" else spec["set"])
    t0 = time.perf_counter()
    plan = plan_columns(spec, T_bc, cfg)  # before the fit: geometry and the preset only
    plan["plan_ms"] = (time.perf_counter() - t0) * 1e3
    res = run_alignment(part, scene.frames, scene.T_base_camera, cfg)
    opts = spec.get("opts", {})
    truth_present = not opts.get("missing_part") and not opts.get("swap_part")
    row = {
        "name": spec["name"], "preset": spec["preset"], "set": spec["set"],
        "part": spec["part"], "opts": opts, "truth_present": truth_present,
        "seed": spec["seed"], "azimuth_deg": spec["azimuth_deg"],
        "tilt_deg": spec["tilt_deg"], "distance_m": spec["distance_m"],
        **score(res, V, scene.C_true, truth_present),
        "sensor": None if res.sensor is None else res.sensor.as_json(),
        "timings_ms": {k: float(v) for k, v in res.timings_ms.items()},
        "render_s": render_s, **plan,
    }
    if retry is None:
        return row
    t0 = time.perf_counter()
    more = MoreFrames(lambda k: load_scene(render(k)).frames, scene.frames,
                      retry.rounds * retry.frames)
    rounds = run_retry(res, scene.frames, more,
                       lambda frames, c: run_alignment(part, frames, scene.T_base_camera, c),
                       cfg, retry)
    scored = [{"frames": n, **score(r, V, scene.C_true, truth_present)} for n, r in rounds]
    row["final"] = {**final_columns(row, scored, len(scene.frames)),
                    "retry_wall_s": time.perf_counter() - t0}
    return row


def in_view(specs: list[dict]) -> list[dict]:
    """Per preset and set: how many scenes have every vertex of the displaced part inside the
    image and the working range (nothing rendered; a part cut off is refused, rightly)."""
    from cad.camera import default_camera_pose
    from cad.camera_presets import PRESETS
    from cad.mesh import load_mesh
    from cad.parts import sample_part_path

    meshes: dict = {}
    counts: dict[tuple[str, str], list[int]] = {}
    for s in specs:
        K = PRESETS[s["preset"]].intrinsics
        if s["part"] not in meshes:
            meshes[s["part"]] = np.asarray(load_mesh(sample_part_path(s["part"])).vertices)
        V = meshes[s["part"]] @ s["C"][:3, :3].T + s["C"][:3, 3]
        T = default_camera_pose(TARGET_M, s["distance_m"], s["tilt_deg"], s["azimuth_deg"])
        pc = (V - T[:3, 3]) @ T[:3, :3]
        _, _, inside = K.project(pc)
        r = np.linalg.norm(pc, axis=1)
        ok = bool(inside.all() and ((r >= K.min_range_m) & (r <= K.max_range_m)).all())
        c = counts.setdefault((s["preset"], s["set"]), [0, 0])
        c[0] += ok
        c[1] += 1
    return [{"preset": p, "set": st, "in_view": c[0], "scenes": c[1]}
            for (p, st), c in counts.items()]


def _frames(preset: str) -> int:
    from cad.camera_presets import PRESETS

    return PRESETS[preset].frames


def main(argv: list[str] | None = None) -> int:
    from cad.camera_presets import PRESETS
    from cad.parts import ALL_PARTS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", default=",".join(PRESETS), help="comma-separated presets")
    ap.add_argument("--parts", default=",".join(PARTS), help="comma-separated sample parts")
    ap.add_argument("--local", type=int, default=20, metavar="N",
                    help="±50 mm / ±15 deg scenes per preset (default 20)")
    ap.add_argument("--global", dest="global_", type=int, default=10, metavar="N",
                    help="±150 mm / ±45 deg scenes per preset (default 10)")
    ap.add_argument("--adversarial", type=int, default=3, metavar="N",
                    help="scenes per preset with the part missing, swapped or half hidden, in "
                         "turn (default 3; each must be refused)")
    ap.add_argument("--seed", type=int, default=SEED,
                    help="seed base: 29 (default) held out for acceptance, 0 for tuning")
    ap.add_argument("--out", type=Path, default=Path("bench/results/camera_bench"),
                    help="folder for results.json (and the scenes with --keep-scenes)")
    ap.add_argument("--keep-scenes", action="store_true", help="keep the rendered scenes")
    ap.add_argument("--in-view", action="store_true",
                    help="only count the scenes whose whole part is in view and in range "
                         "(nothing rendered or aligned) and exit")
    ap.add_argument("--resume", action="store_true",
                    help="keep the scenes OUT/results.json already holds from a run with the "
                         "same arguments and run only the others")
    ap.add_argument("--replan", action="store_true",
                    help="with --resume: compute plan's columns of the kept scenes again "
                         "(nothing rendered; after a change of weldcorr.plan)")
    ap.add_argument("--check", action="store_true",
                    help="check the acceptance criteria at the end: exit 1 when one fails, "
                         "printing which")
    ap.add_argument("--retry", action=argparse.BooleanOptionalAction, default=True,
                    help="the cell's retry with more frames where a result is refused only as "
                         "uncertain, as a cell with the default [retry] does (default on; "
                         "--no-retry: the first alignment alone)")
    ap.add_argument("--registration", default="",
                    help="JSON object of registration settings to override, for experiments "
                         "(as bench.pose_bench --registration)")
    args = ap.parse_args(argv)
    REGISTRATION_OVERRIDES.update(json_overrides(ap, "--registration", args.registration))
    try:  # a key or value the registration section refuses: one line now, not mid-run
        pipeline_config("local")
    except ValueError as exc:  # pydantic's ValidationError
        REGISTRATION_OVERRIDES.clear()
        ap.error(f"--registration: {' '.join(str(exc).split())}")
    presets = [p for p in args.presets.split(",") if p]
    parts = [p for p in args.parts.split(",") if p]
    for p in presets:
        if p not in PRESETS:
            ap.error(f"unknown camera preset {p!r} (known: {', '.join(PRESETS)})")
    for p in parts:
        if p not in ALL_PARTS:
            ap.error(f"unknown part {p!r} (known: {', '.join(ALL_PARTS)})")
    if min(args.local, args.global_, args.adversarial) < 0 or (
            args.local + args.global_ + args.adversarial == 0):
        ap.error("--local, --global and --adversarial must be >= 0, and not all 0")
    if args.seed < 0:
        ap.error("--seed must be >= 0 (0: the tuning seeds, below 10**6; 29: held out)")
    specs = scene_specs(presets, parts, {"local": args.local, "global": args.global_,
                                         "adversarial": args.adversarial}, args.seed)
    if args.in_view:
        for line in in_view([s for s in specs if s["set"] != "adversarial"]):
            print(f"{line['preset']:<17} {line['set']:<7} whole part in view and in range: "
                  f"{line['in_view']}/{line['scenes']}")
        return 0
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out} is a file; give a folder")
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "results.json"
    meta = {"presets": presets, "parts": parts, "local": args.local, "global": args.global_,
            "adversarial": args.adversarial, "seed": args.seed}
    if REGISTRATION_OVERRIDES:
        meta["registration"] = REGISTRATION_OVERRIDES
    if args.retry:
        meta["retry"] = retry_meta(RETRY)
    done = _resumed(out, meta) if args.resume else {}
    if done is None:
        ap.error(f"--resume: {out} is from a run with other arguments; give another --out "
                 "(or remove the file to start afresh)")
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="camera_bench_") as tmp:
        scenes_dir = args.out / "scenes" if args.keep_scenes else Path(tmp)
        for spec in specs:
            if spec["name"] in done:
                row = done[spec["name"]]
                if args.replan:
                    row = {**row, **_replan(spec)}
                rows.append(row)
                continue
            row = run_scene(spec, scenes_dir, RETRY if args.retry else None)
            rows.append(row)
            codes = ",".join(r["code"] for r in row["reasons"]) if not row["accepted"] else ""
            what = ",".join(f"{k}={v}" for k, v in row["opts"].items())
            print(f"{row['name']:<28} {row['part']:<8} {what:<20} d {row['distance_m']:.2f} m "
                  f"az {row['azimuth_deg']:5.1f} tilt {row['tilt_deg']:4.1f}  "
                  f"{verdict(row):<9} mean {row['mean_mm']:8.3f} max {row['max_mm']:8.3f} mm "
                  f"rot {row['rot_deg']:7.3f}  {row['total_ms'] / 1e3:6.2f} s {codes}"
                  f"{retry_note(row)}", flush=True)
            # written after every scene, so a run stopped early keeps what it measured
            out.write_text(json.dumps({"args": meta, "complete": len(rows) == len(specs),
                                       "rows": rows, "summary": summarize(rows)}, indent=1))
    summary = summarize(rows)
    out.write_text(json.dumps({"args": meta, "complete": True, "rows": rows,
                               "summary": summary}, indent=1))
    print_table(summary)
    print("plan's prediction against the pipeline (accepted shares; verdict counts; median "
          "ratio of the fit's own sigma to plan's):")
    print_agreement(summary)
    print("by distance (thirds of each preset's mounting range):")
    print_reach([final_view(r) for r in rows])
    print(f"wrote {out}")
    if args.check:
        return check(summary)
    return 0


def _replan(spec: dict) -> dict:
    """plan's columns of a scene, from its spec alone."""
    from cad.camera import default_camera_pose

    T_bc = default_camera_pose(TARGET_M, spec["distance_m"], spec["tilt_deg"],
                               spec["azimuth_deg"])
    cfg = pipeline_config("local" if spec["set"] == "adversarial" else spec["set"])
    return plan_columns(spec, T_bc, cfg)


def _resumed(out: Path, meta: dict) -> dict[str, dict] | None:
    """The rows of an earlier run with the same arguments, by scene name: none without a
    readable file, None for a run with other arguments (its file is not overwritten)."""
    try:
        data = json.loads(out.read_text())
    except (OSError, ValueError):
        return {}
    if data.get("args") != meta:
        return None
    return {r["name"]: r for r in data.get("rows", [])}


if __name__ == "__main__":
    sys.exit(main())

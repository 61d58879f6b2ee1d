"""Covariance calibration per camera preset: repeated noise draws of the same layouts.

For each preset (``cad.camera_presets``), ``--layouts`` camera placements and displacements of
the ±50 mm set, drawn as ``bench/camera_bench.py`` draws them from a seed base (``--seed``; the
default 0 keeps every seed below 10**6, away from the held-out camera-bench seeds), each
rendered ``--draws`` times with fresh frame noise (and a fresh frame-invariant pattern), then
aligned with the pose benchmark's pipeline. Per result the squared Mahalanobis distance of the
true error under the predicted covariance, ``d2`` (chi-square with 6 degrees of freedom when
the prediction is right: mean d2 / 6 = 1), and its rotation and translation blocks.

Reported per preset: mean d2 / 6 over the results with a finite covariance ("all") and over
those whose error is a spread, not a wrong fit (mean vertex error below 1 mm: "converged"),
and the median sensor figures. The scenes are kept in ``OUT/scenes`` and re-used on a second
run (only the alignment runs again), so one set of scenes compares two versions of the code:

    .venv/bin/python -m bench.covariance_presets --layouts 4 --draws 3 --out /tmp/cov
    .venv/bin/python -m bench.covariance_presets --presets d435,zivid2_m70 --parts tunnel,flange
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

import numpy as np

from bench.camera_bench import PARTS, scene_specs
from bench.covariance_check import error_twist, mahalanobis
from bench.pose_bench import pipeline_config, rotation_error_deg, vertex_errors_mm

#: Draw j of layout i of preset p renders with seed DRAW_BASE + p * 10**4 + i * 10 + j (j >= 1;
#: draw 0 is the camera bench's own scene seed).
DRAW_BASE = 500_000
MAX_DRAWS = 10
CONVERGED_MM = 1.0


def draw_seed(base: int, spec_seed: int, preset_index: int, i: int, j: int) -> int:
    """The seed of draw ``j`` of layout ``i`` (module docstring)."""
    if j == 0:
        return spec_seed
    return base * 10**6 + DRAW_BASE + preset_index * 10**4 + i * 10 + j


def run_one(spec: dict, folder: Path, overrides: dict | None) -> dict:
    """Render (unless ``folder`` holds the scene) and align one scene; its scores."""
    from bench.camera_bench import TARGET_M
    from cad.camera import default_camera_pose
    from cad.camera_presets import PRESETS
    from cad.mesh import load_mesh
    from cad.scene import load_scene, write_scene
    from weldcorr.part_model import PartModel
    from weldcorr.pipeline import run_alignment

    if not (folder / "ground_truth.json").exists():
        T_bc = default_camera_pose(TARGET_M, spec["distance_m"], spec["tilt_deg"],
                                   spec["azimuth_deg"])
        write_scene(folder, part=spec["part"], C=spec["C"],
                    n_frames=PRESETS[spec["preset"]].frames, seed=spec["seed"],
                    T_base_camera=T_bc, camera=spec["preset"])
    scene = load_scene(folder)
    part = PartModel.load(scene.model_path, units="mm")
    V = np.asarray(load_mesh(scene.model_path, "mm").vertices)
    cfg = pipeline_config("local")
    if overrides:
        cfg = cfg.model_validate(_merge(cfg.model_dump(), overrides))
    res = run_alignment(part, scene.frames, scene.T_base_camera, cfg)
    err = vertex_errors_mm(V, scene.C_true, res.correction)
    u = res.uncertainty
    row = {"name": folder.name, "preset": spec["preset"], "part": spec["part"],
           "layout": spec["layout"], "draw": spec["draw"], "seed": spec["seed"],
           "distance_m": spec["distance_m"], "accepted": bool(res.accepted),
           "mean_mm": float(err.mean()), "max_mm": float(err.max()),
           "rot_deg": float(rotation_error_deg(scene.C_true, res.correction)),
           "sigma_mm": float(u.vertex_rms_mm), "sigma_deg": float(u.rotation_deg),
           "d2": None, "d2_rot": None, "d2_trans": None, "error": None, "covariance": None,
           "sensor": None if res.sensor is None else res.sensor.as_json(),
           "reasons": [r.code for r in res.reasons]}
    if (u.covariance is not None and u.centre_m is not None
            and np.isfinite(u.covariance).all() and np.isfinite(res.correction).all()):
        e = error_twist(scene.C_true, res.correction, np.asarray(u.centre_m))
        with contextlib.suppress(np.linalg.LinAlgError):
            row["d2"], row["d2_rot"], row["d2_trans"] = mahalanobis(e, np.asarray(u.covariance))
        row["error"] = e.tolist()
        row["covariance"] = np.asarray(u.covariance).tolist()
    return row


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def summarize(rows: list[dict]) -> list[dict]:
    """Per preset: mean d2/6 over all finite results and over the converged ones."""
    out = []
    for preset in dict.fromkeys(r["preset"] for r in rows):
        sel = [r for r in rows if r["preset"] == preset and r["d2"] is not None]
        conv = [r for r in sel if r["mean_mm"] < CONVERGED_MM]
        sens = [r["sensor"] for r in rows if r["preset"] == preset and r["sensor"]]

        def mean6(rs: list[dict], key: str = "d2", dof: int = 6) -> float | None:
            return float(np.mean([r[key] for r in rs])) / dof if rs else None

        out.append({
            "preset": preset, "results": len([r for r in rows if r["preset"] == preset]),
            "finite": len(sel), "converged": len(conv),
            "d2_over_6_all": mean6(sel), "d2_over_6": mean6(conv),
            "d2_rot_over_3": mean6(conv, "d2_rot", 3),
            "d2_trans_over_3": mean6(conv, "d2_trans", 3),
            "median_d2_over_6": float(np.median([r["d2"] for r in conv])) / 6 if conv else None,
            "accepted": sum(r["accepted"] for r in rows if r["preset"] == preset),
            "noise_mm": _med([s["noise_mm"] for s in sens]),
            "correlation_px": _med([s["correlation_px"] for s in sens]),
            "inflation": _med([s["inflation"] for s in sens]),
            "static_share": _med([s["static_share"] for s in sens
                                  if s["static_share"] is not None]),
        })
    return out


def _med(v: list[float]) -> float | None:
    return float(np.median(v)) if v else None


def _fmt(v, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    from cad.camera_presets import PRESETS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", default=",".join(PRESETS), help="comma-separated presets")
    ap.add_argument("--parts", default=",".join(PARTS), help="comma-separated sample parts")
    ap.add_argument("--layouts", type=int, default=4, help="layouts per preset (default 4)")
    ap.add_argument("--draws", type=int, default=3,
                    help=f"noise draws per layout (default 3, at most {MAX_DRAWS})")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed base (default 0: tuning seeds below 10**6)")
    ap.add_argument("--pipeline", type=json.loads, default=None,
                    help="JSON overrides of the pipeline config, e.g. "
                         "'{\"sensor\": {\"measure\": false}}'")
    ap.add_argument("--out", type=Path, default=Path("bench/results/covariance_presets"))
    args = ap.parse_args(argv)
    presets = [p for p in args.presets.split(",") if p]
    parts = [p for p in args.parts.split(",") if p]
    unknown = [p for p in presets if p not in PRESETS]
    if unknown:
        ap.error(f"unknown camera preset(s) {', '.join(unknown)} (known: {', '.join(PRESETS)})")
    if not 1 <= args.draws <= MAX_DRAWS or args.layouts < 1 or args.layouts > 1000:
        ap.error(f"--draws must be 1-{MAX_DRAWS} and --layouts 1-1000")
    if args.seed >= 29:
        ap.error("--seed 29 and above are the camera bench's held-out seeds")
    names = list(PRESETS)
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    for spec in scene_specs(presets, parts, {"local": args.layouts, "global": 0,
                                             "adversarial": 0}, args.seed):
        i = int(spec["name"].rsplit("_", 1)[1])
        for j in range(args.draws):
            s = dict(spec, layout=i, draw=j, seed=draw_seed(
                args.seed, spec["seed"], names.index(spec["preset"]), i, j))
            folder = args.out / "scenes" / f"{spec['name']}_{spec['part']}_d{j}"
            row = run_one(s, folder, args.pipeline)
            rows.append(row)
            sens = row["sensor"] or {}
            print(f"{row['name']:<34} {row['part']:<8} d {row['distance_m']:.2f} m "
                  f"{'ACC' if row['accepted'] else 'ref'} mean {row['mean_mm']:7.3f} mm "
                  f"rot {row['rot_deg']:6.3f} sigma {row['sigma_mm']:6.3f} mm "
                  f"{row['sigma_deg']:6.3f} deg d2/6 {_fmt(row['d2'] and row['d2'] / 6):>6} "
                  f"L {_fmt(sens.get('correlation_px'))} k {_fmt(sens.get('inflation'), '.1f')}",
                  flush=True)
            (args.out / "results.json").write_text(json.dumps(
                {"args": {k: (str(v) if isinstance(v, Path) else v)
                          for k, v in vars(args).items()},
                 "rows": rows, "summary": summarize(rows)}, indent=1))
    print(f"{'preset':<17} {'n':>3} {'fin':>3} {'conv':>4} {'d2/6 all':>8} {'d2/6':>6} "
          f"{'rot/3':>6} {'tr/3':>6} {'med':>5} {'acc':>3} {'L':>5} {'k':>5}")
    for s in summarize(rows):
        print(f"{s['preset']:<17} {s['results']:>3} {s['finite']:>3} {s['converged']:>4} "
              f"{_fmt(s['d2_over_6_all']):>8} {_fmt(s['d2_over_6']):>6} "
              f"{_fmt(s['d2_rot_over_3']):>6} {_fmt(s['d2_trans_over_3']):>6} "
              f"{_fmt(s['median_d2_over_6']):>5} {s['accepted']:>3} "
              f"{_fmt(s['correlation_px']):>5} {_fmt(s['inflation'], '.1f'):>5}")
    print(f"wrote {args.out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

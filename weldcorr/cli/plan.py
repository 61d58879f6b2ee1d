"""``weldcorr plan``: before a camera is mounted, predict how well it will hold the part.

    weldcorr plan --part PART|MESH [--units mm] (--camera PRESET | --sensor SENSOR.toml
                  --camera PRESET) (--distance M --azimuth DEG --tilt DEG | --calibration FILE)
                  [--tolerance-mm 50] [--tolerance-deg 15] [--samples 50] [--frames N]
                  [--config CELL-or-PIPELINE.toml] [--out DIR] [--json]
    weldcorr plan ... --sweep [--azimuths LIST] [--tilts LIST] [--distances LIST] [--top N]

For poses of the part drawn over the fixture's range it predicts, from the camera's pixels
and noise (``weldcorr.plan``), the 1-sigma uncertainty the pipeline's gate will see, whether
the part is wholly in view, and so the share of the range the gates will accept; ``--out``
writes a picture of where on the part the information comes from. ``--sweep`` does it for a
grid of mountings, best first. Exit codes: 0 a prediction, 2 bad input (an unknown preset,
an unreadable file, the part out of view at its nominal pose).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cad.parts import ALL_PARTS
from weldcorr.errors import InputError

_CELL_KEYS = {"parts", "camera", "controller", "api", "default_part", "calibration_check",
              "retry", "retention", "worker", "data_dir"}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``plan`` sub-command."""
    p = subparsers.add_parser(
        "plan", help="predict, before mounting a camera, how much of the range it will accept",
        description="Predict from the camera's pixels and noise how precisely it will hold the "
                    "part over the fixture's range, the share the gates will accept, and where "
                    "on the part the information comes from; --sweep compares mountings.")
    p.add_argument("--part", required=True, metavar="PART",
                   help=f"a sample part ({', '.join(ALL_PARTS)}) or a mesh file "
                        "(base frame, nominal placement)")
    p.add_argument("--units", default="mm", metavar="UNIT",
                   help="unit of a mesh file (m, mm, cm, in; default mm)")
    p.add_argument("--camera", default="kinect_v2", metavar="PRESET",
                   help="camera preset (docs/cameras.md; default kinect_v2): its pixels, "
                        "and its noise unless --sensor")
    p.add_argument("--sensor", metavar="SENSOR.toml",
                   help="a measured sensor model (weldcorr camera-check) for the noise, its "
                        "correlation and static share; the preset gives the pixels")
    p.add_argument("--distance", type=float, default=None, metavar="M",
                   help="camera distance from the work area's centre (default 0.7 m)")
    p.add_argument("--azimuth", type=float, default=None, metavar="DEG",
                   help="direction the camera looks from, about the vertical (default 40)")
    p.add_argument("--tilt", type=float, default=None, metavar="DEG",
                   help="optical axis from vertical (default 40)")
    p.add_argument("--calibration", metavar="FILE",
                   help="T_base_camera from a calibration file instead of the placement")
    p.add_argument("--tolerance-mm", type=float, default=50.0, metavar="MM",
                   help="the fixture's range: ± this in x and y (default 50)")
    p.add_argument("--tolerance-deg", type=float, default=15.0, metavar="DEG",
                   help="the fixture's range: ± this about the vertical (default 15)")
    p.add_argument("--samples", type=int, default=50, metavar="N",
                   help="poses drawn over the range (default 50; 20 with --sweep)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the draw")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="frames per capture (default: the preset's)")
    p.add_argument("--config", metavar="FILE",
                   help="the cell's config (its part's pipeline) or a pipeline config: the "
                        "gate limits and fit settings (default: the built-in ones)")
    p.add_argument("--out", metavar="DIR",
                   help="write plan.json and plan.png (sweep: sweep.json, sweep.png) here")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--sweep", action="store_true",
                   help="predict over a grid of mountings, best first")
    p.add_argument("--azimuths", metavar="LIST",
                   help="sweep azimuths, '0,90,180' or '0:315:45' (default every 45 deg)")
    p.add_argument("--tilts", metavar="LIST", help="sweep tilts (default 25,37.5,50)")
    p.add_argument("--distances", metavar="LIST",
                   help="sweep distances in m (default 3 over the preset's mounting range)")
    p.add_argument("--top", type=int, default=10, metavar="N",
                   help="sweep: mountings printed (default 10)")
    p.set_defaults(func=run)


def _pipeline(path: str | None, part: str):
    """The pipeline config the gate limits come from: a cell's (its part's, else its default
    part's) or a pipeline config file."""
    from weldcorr.config.pipeline import PipelineConfig, load_pipeline_config

    if path is None:
        return PipelineConfig()
    p = Path(path)
    if p.is_dir():
        raise InputError(f"--config {p} is a folder, not a TOML/JSON file")
    if p.suffix.lower() == ".toml" and p.is_file():
        from weldcorr.config.cell import read_toml

        if _CELL_KEYS & set(read_toml(p)):
            from weldcorr.assembly import pipeline_for
            from weldcorr.config.cell import load_cell_config

            cell = load_cell_config(p)
            return pipeline_for(cell, part if part in cell.parts else cell.default_part)
    return load_pipeline_config(p)


def _plan(args: argparse.Namespace):
    from weldcorr.plan import inputs
    from weldcorr.plan.prediction import Plan

    preset = inputs.load_preset(args.camera)
    part = inputs.load_part(args.part, args.units)
    if args.calibration and any(v is not None for v in (args.distance, args.azimuth, args.tilt)):
        raise InputError("give the mounting as --distance/--azimuth/--tilt or as "
                         "--calibration, not both")
    if args.calibration:
        mounting = inputs.mounting_from_calibration(args.calibration)
    else:
        mounting = inputs.mounting_from_placement(
            0.7 if args.distance is None else args.distance,
            40.0 if args.azimuth is None else args.azimuth,
            40.0 if args.tilt is None else args.tilt)
    sensor = (inputs.load_sensor(args.sensor, preset, mounting.distance_m) if args.sensor
              else inputs.preset_sensor(preset))
    cfg = _pipeline(args.config, part.name)
    samples = args.samples if args.samples is not None else 50
    return Plan(part, preset, sensor, mounting,
                inputs.Tolerance(args.tolerance_mm, args.tolerance_deg), samples,
                preset.frames if args.frames is None else args.frames, args.seed,
                inputs.Limits.from_pipeline(cfg))


def _out_dir(path: str | None) -> Path | None:
    if path is None:
        return None
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create ({exc.strerror})") from None
    return out


def _write_json(path: Path, data: object) -> None:
    try:
        path.write_text(json.dumps(data, indent=1), encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror}") from None


def _sweep(args: argparse.Namespace, plan, out: Path | None) -> int:
    from weldcorr.plan import output, picture
    from weldcorr.plan.sweep import Grid, parse_values, sweep

    if args.calibration:
        raise InputError("--sweep chooses the placement: give no --calibration")
    if args.top < 1:
        raise InputError("--top must be at least 1")
    grid = Grid.for_preset(
        plan.preset,
        parse_values(args.azimuths, "azimuths") if args.azimuths else None,
        parse_values(args.tilts, "tilts") if args.tilts else None,
        parse_values(args.distances, "distances") if args.distances else None)
    for d in grid.distances_m:  # checked before the run, not after it
        from weldcorr.plan.inputs import mounting_from_placement

        for t in grid.tilts_deg:
            mounting_from_placement(d, 0.0, t)
    rows = sweep(plan, grid)
    data = {"part": plan.part.name, "camera": plan.preset.name, "samples": plan.samples,
            "tolerance": {"shift_mm": plan.tolerance.shift_mm,
                          "yaw_deg": plan.tolerance.yaw_deg},
            "mountings": [r.as_json() for r in rows]}
    if out is not None:
        _write_json(out / "sweep.json", data)
        picture.sweep_png(rows, out / "sweep.png")
    if args.json:
        print(json.dumps(data, indent=1))
    else:
        print(f"plan --sweep: {plan.part.name} seen by {plan.preset.name}, {len(rows)} "
              f"mountings, {plan.samples} poses each within ±{plan.tolerance.shift_mm:g} mm / "
              f"±{plan.tolerance.yaw_deg:g} deg, best first")
        print("\n".join(output.sweep_lines(rows, args.top)))
        if out is not None:
            print(f"wrote {out / 'sweep.json'}, {out / 'sweep.png'}")
    return 0


def run(args: argparse.Namespace) -> int:
    from weldcorr.plan import output, picture
    from weldcorr.plan.prediction import predict

    if args.samples is not None and args.samples < 1:
        raise InputError("--samples must be at least 1")
    if args.sweep and args.samples == 50:  # the default: a lighter draw per mounting
        args.samples = 20
    plan = _plan(args)
    out = _out_dir(args.out)
    if args.sweep:
        return _sweep(args, plan, out)
    pred, info = predict(plan)
    data = output.prediction_json(pred)
    if out is not None:
        _write_json(out / "plan.json", data)
        picture.information_png(pred, info, out / "plan.png")
    if args.json:
        print(json.dumps(data, indent=1))
    else:
        print("\n".join(output.prediction_lines(pred)))
        if out is not None:
            print(f"wrote {out / 'plan.json'}, {out / 'plan.png'}")
    sys.stdout.flush()
    return 0

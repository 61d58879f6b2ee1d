"""``weldcorr scene``: write a simulated scene folder (frames, calibration, ground truth).

Lets a user try the product without a camera: the folder feeds ``weldcorr align``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from cad.parts import ALL_PARTS
from weldcorr.errors import InputError

NOISE_CHOICES = ("kinect_v2", "clean")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``scene`` sub-command."""
    p = subparsers.add_parser(
        "scene", help="generate a simulated scene folder with ground truth",
        description="Render N noisy depth frames of a part displaced at random from its nominal "
                    "placement, with the calibration and the true correction, into a folder.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--part", metavar="NAME",
                     help=f"a sample part ({', '.join(ALL_PARTS)})")
    src.add_argument("--model", metavar="STL", help="a mesh file, base frame, nominal placement")
    p.add_argument("--model-units", default="mm", metavar="UNIT",
                   help="unit of --model (m, mm, cm, in)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write (created)")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="number of frames (default 5, or the camera preset's)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument("--max-shift-mm", type=float, default=50.0, metavar="MM",
                   help="largest x/y displacement in mm (default 50)")
    p.add_argument("--max-rot-deg", type=float, default=15.0, metavar="DEG",
                   help="largest rotation about the vertical in deg (default 15)")
    p.add_argument("--noise", default=None, metavar="PRESET",
                   help="noise preset: kinect_v2 (default), clean; with --camera only clean "
                        "(default: the camera's own noise)")
    p.add_argument("--camera", default=None, metavar="PRESET",
                   help="camera preset (see docs/cameras.md; default: the Kinect v2 as always)")
    p.add_argument("--distance", type=float, default=None, metavar="M",
                   help="camera distance from the work area's centre in metres (default 0.7)")
    p.add_argument("--azimuth", type=float, default=None, metavar="DEG",
                   help="direction the camera looks from, about the vertical (default 40)")
    p.add_argument("--tilt", type=float, default=None, metavar="DEG",
                   help="optical axis from vertical in degrees (default 40)")
    p.add_argument("--distractors", type=int, default=2, metavar="N",
                   help="objects on the table (default 2)")
    p.add_argument("--no-clamp", action="store_true", help="leave out the clamp on the part")
    p.add_argument("--missing-part", action="store_true", help="render the scene without the part")
    p.add_argument("--swap-part", metavar="NAME", help="render this sample part instead")
    p.add_argument("--occlude", type=float, default=0.0, metavar="SHARE",
                   help="hide about this share (0-1) of the part behind a panel")
    p.add_argument("--camera-model", type=int, default=None, metavar="N",
                   help="simulated camera revision (default: the current one; 1 reproduces "
                        "scenes of the first revision, see docs/cad.md)")
    p.add_argument("--force", action="store_true", help="write into a non-empty folder")
    p.set_defaults(func=run)


def _check_camera(args: argparse.Namespace) -> None:
    from cad.camera_presets import PRESETS

    if args.camera is not None and args.camera not in PRESETS:
        raise InputError(f"--camera {args.camera!r}: unknown camera preset (known: "
                         f"{', '.join(PRESETS)})")
    if args.camera is not None and args.noise not in (None, "clean"):
        raise InputError(f"--noise {args.noise!r} with --camera: only clean (the camera "
                         "brings its own noise)")
    from weldcorr.plan.inputs import check_placement

    check_placement(args.distance, args.azimuth, args.tilt)


def _check(args: argparse.Namespace) -> None:
    _check_camera(args)
    if args.frames is None:
        from cad.camera_presets import PRESETS

        args.frames = PRESETS[args.camera].frames if args.camera else 5
    if args.frames < 1 or args.frames > 100:
        raise InputError(f"--frames must be between 1 and 100, got {args.frames}")
    for name in ("max_shift_mm", "max_rot_deg", "occlude"):
        value = getattr(args, name)
        if not math.isfinite(value) or value < 0:
            raise InputError(f"--{name.replace('_', '-')} must be a non-negative number")
    if args.max_rot_deg > 180:
        raise InputError("--max-rot-deg must be at most 180")
    if args.occlude >= 1:
        raise InputError("--occlude must be below 1")
    if args.distractors < 0 or args.distractors > 20:
        raise InputError("--distractors must be between 0 and 20")
    from cad.camera import CAMERA_MODELS

    if args.camera_model is not None and args.camera_model not in CAMERA_MODELS:
        raise InputError(f"--camera-model must be one of "
                         f"{', '.join(map(str, CAMERA_MODELS))}, got {args.camera_model}")
    if args.noise is not None and args.noise not in NOISE_CHOICES:
        raise InputError(f"--noise must be one of {', '.join(NOISE_CHOICES)}, got {args.noise!r}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise InputError(f"--out {out}: folder is not empty (use --force to write into it)")


def _range_note(camera: str | None, distance_m: float | None) -> str | None:
    """What to know about a camera preset placed outside its mounting range (None inside)."""
    if camera is None:
        return None
    from cad.camera import DEFAULT_CAMERA_DISTANCE_M
    from cad.camera_presets import camera_preset

    preset = camera_preset(camera)
    if distance_m is None:
        distance_m = DEFAULT_CAMERA_DISTANCE_M
    lo, hi = preset.mounting_range_m
    if lo - 1e-6 <= distance_m <= hi + 1e-6:
        return None
    K = preset.intrinsics
    where = (f"beyond its working range {K.min_range_m:g}-{K.max_range_m:g} m: the part gives "
             "few or no returns" if not K.min_range_m <= distance_m <= K.max_range_m
             else "within its working range, but noisier or partly out of view")
    return (f"--distance {distance_m:g} m is outside {camera}'s mounting range {lo:g}-{hi:g} m "
            f"({where}; docs/cameras.md)")


def run(args: argparse.Namespace) -> int:
    """Write the scene and print its folder and true correction; returns the exit code."""
    _check(args)
    import numpy as np

    from cad.camera import CAMERA_MODEL, default_camera_pose
    from cad.errors import MeshError
    from cad.mesh import load_mesh
    from cad.parts import ALL_PARTS, sample_part_path
    from cad.scene import random_displacement, write_scene

    for flag, name in (("--part", args.part), ("--swap-part", args.swap_part)):
        if name is not None and name not in ALL_PARTS:
            raise InputError(f"{flag} {name!r}: unknown part (known: {', '.join(ALL_PARTS)})")
    try:
        if args.model is not None:
            model_path = Path(args.model)
            mesh = load_mesh(model_path, args.model_units)
            part: str | Path = model_path
        else:
            mesh = load_mesh(sample_part_path(args.part))
            part = args.part
    except (MeshError, ValueError) as exc:
        raise InputError(str(exc)) from exc
    lo, hi = mesh.bounds
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    rng = np.random.default_rng(args.seed)
    C = random_displacement(rng, args.max_shift_mm * 1e-3, math.radians(args.max_rot_deg),
                            center_m=centre)
    mounting = {k: v for k, v in (("distance_m", args.distance), ("azimuth_deg", args.azimuth),
                                  ("tilt_deg", args.tilt)) if v is not None}
    T_bc = default_camera_pose(**mounting) if mounting else None
    try:
        out = write_scene(args.out, part=part, C=C, n_frames=args.frames, seed=args.seed,
                          noise=args.noise, units=args.model_units, T_base_camera=T_bc,
                          camera=args.camera,
                          distractors=args.distractors, clamp=not args.no_clamp,
                          missing_part=args.missing_part, swap_part=args.swap_part,
                          occlusion=args.occlude,
                          camera_model=args.camera_model or CAMERA_MODEL)
    except (MeshError, ValueError) as exc:
        raise InputError(str(exc)) from exc
    except OSError as exc:
        raise InputError(f"--out {args.out}: cannot write ({exc.strerror})") from exc
    note = _range_note(args.camera, args.distance)
    if note:
        sys.stderr.write(f"weldcorr scene: note: {note}\n")
    yaw_deg = math.degrees(math.atan2(C[1, 0], C[0, 0]))
    summary = {"scene": str(out), "part": str(part), "frames": args.frames,
               "true_shift_mm": [round(v * 1e3, 3) for v in (C[:3, 3] - centre + C[:3, :3]
                                                             @ centre)],
               "true_rot_deg": round(yaw_deg, 4)}
    if args.camera is not None:
        summary["camera"] = args.camera
    if mounting:
        summary["mounting"] = mounting
    sys.stdout.write(json.dumps(summary) + "\n")
    return 0

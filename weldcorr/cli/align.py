"""``weldcorr align``: offline alignment of saved clouds to a part model (a stable contract).

    weldcorr align --model PART.stl --scene FRAME [--scene FRAME ...] [--calibration CALIB.json]
                   [--config FILE] [--model-units mm] [--json] [--preview OUT.png]

``--scene DIR`` reads a folder written by ``weldcorr scene`` (its frames, calibration.json and,
without ``--model``, the model named in scene.json). Exit codes: 0 accepted, 3 rejected by the
gates, 2 bad input (one line on stderr). With ``--json`` stdout holds exactly one JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from weldcorr.errors import InputError

FRAME_GLOB = "frame_*"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``align`` sub-command."""
    p = subparsers.add_parser(
        "align", help="find a part's correction in saved camera frames",
        description="Align the part's model (nominal placement, base frame) to one capture's "
                    "frames and print the correction, or refuse it. Exit 0 accepted, "
                    "3 rejected by the quality gates, 2 bad input.")
    p.add_argument("--model", metavar="PART", help="mesh (STL/OBJ/PLY/OFF) or point-cloud model "
                   "(PCD/PLY/XYZ/PTS), base frame, nominal placement")
    p.add_argument("--scene", metavar="FRAME", action="append", required=True,
                   help="a frame file (.npy/.pcd/.ply/.xyz/.pts), repeat for several frames of "
                        "one capture; or a scene folder from 'weldcorr scene'")
    p.add_argument("--calibration", metavar="CALIB.json",
                   help="T_base_camera; without it the frames are taken as in the base frame")
    p.add_argument("--config", metavar="FILE", help="pipeline settings (TOML or JSON)")
    p.add_argument("--model-units", metavar="UNIT", choices=("m", "mm", "cm", "in"),
                   help="length unit of --model (default: the config's, mm)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--preview", metavar="OUT.png", help="write a picture of the alignment")
    p.set_defaults(func=run)


def _scene_inputs(
    args: argparse.Namespace,
) -> tuple[list[Path], Path | None, Path | None, str | None]:
    """(frame files, calibration file, model file, model units) from the arguments."""
    from weldcorr.frames import FRAME_SUFFIXES

    frames: list[Path] = []
    calibration = Path(args.calibration) if args.calibration else None
    model = Path(args.model) if args.model else None
    units = args.model_units
    for item in args.scene:
        path = Path(item)
        if not path.exists():
            raise InputError(f"--scene {path}: no such file or folder")
        if not path.is_dir():
            frames.append(path)
            continue
        found = sorted(f for f in path.glob(FRAME_GLOB) if f.suffix.lower() in FRAME_SUFFIXES)
        if not found:
            raise InputError(f"scene folder {path} holds no frame_*.npy/.pcd/... files")
        frames += found
        if calibration is None and (path / "calibration.json").is_file():
            calibration = path / "calibration.json"
        if model is None and (path / "scene.json").is_file():
            try:
                meta = json.loads((path / "scene.json").read_text(encoding="utf-8"))
            except (ValueError, OSError) as exc:
                raise InputError(f"scene folder {path}: scene.json is not readable JSON ({exc}); "
                                 "give --model") from None
            try:
                model = path / str(meta["model"])
                units = units or str(meta.get("units", "mm"))
            except (KeyError, TypeError):
                raise InputError(f"scene folder {path}: scene.json names no model; give --model"
                                 ) from None
    if model is None:
        raise InputError("--model is required (or a scene folder whose scene.json names one)")
    return frames, calibration, model, units


class _Progress:
    """Stage names on stderr, one updating line, only when stderr is a terminal."""

    def __init__(self) -> None:
        self.enabled = sys.stderr.isatty()

    def __call__(self, stage: str) -> None:
        if self.enabled:
            sys.stderr.write(f"\ralign: {stage:<16}")
            sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 40 + "\r")
            sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    """Run the alignment; returns 0 accepted, 3 rejected (InputError -> 2 in ``cli.main``)."""
    # libraries print to stdout (Open3D's warnings, such as RANSAC's fall-back from too few
    # mutual matches): it goes to stderr, so that stdout holds only what this command writes
    with contextlib.redirect_stdout(sys.stderr):
        result, n_frames, preview = _align(args)
    if args.json:
        sys.stdout.write(json.dumps(result.to_json(), allow_nan=False) + "\n")
    else:
        total = result.timings_ms.get("total", float("nan"))
        lines = [*result.summary_lines(), f"{n_frames} frame(s), {total:.0f} ms"
                 + (f", preview {preview}" if preview else "")]
        sys.stdout.write("\n".join(lines) + "\n")
    return 0 if result.accepted else 3


def _align(args: argparse.Namespace):
    """Read the inputs, align and write the preview: (result, frame count, preview path)."""
    from weldcorr.calibration import load_calibration
    from weldcorr.config.pipeline import load_pipeline_config
    from weldcorr.frames import read_frame
    from weldcorr.pipeline import PartModel, run_alignment

    progress = _Progress()
    frame_files, calib_file, model_file, units = _scene_inputs(args)
    preview = Path(args.preview) if args.preview else None
    if preview is not None and not preview.parent.is_dir():
        raise InputError(f"--preview: folder {preview.parent} does not exist")
    config = load_pipeline_config(args.config)
    T_base_camera = load_calibration(calib_file) if calib_file else None
    progress("reading")
    frames = [read_frame(f) for f in frame_files]
    part = PartModel.load(model_file, units=units or config.model.units)
    try:
        result = run_alignment(part, frames, T_base_camera, config, progress=progress)
    finally:
        progress.done()
    if preview is not None:
        try:
            preview.write_bytes(result.preview_png())
        except OSError as exc:
            raise InputError(f"--preview: cannot write {preview}: {exc}") from None
    return result, len(frames), preview

"""``weldcorr align``: offline alignment of saved clouds to a part model (a stable contract).

    weldcorr align --model PART.stl --scene FRAME [--scene FRAME ...] [--calibration CALIB.json]
                   [--config FILE] [--model-units mm] [--json] [--preview OUT.png]
                   [--scene-units m|mm] [--intrinsics FILE] [--topic NAME] [--aligned-out OUT.ply]

``--scene DIR`` reads a folder written by ``weldcorr scene`` (its frames, calibration.json and,
without ``--model``, the model named in scene.json). Exit codes: 0 accepted, 3 rejected by the
gates, 2 bad input (one line on stderr). With ``--json`` stdout holds exactly one JSON object.
Scene formats, units, intrinsics and the reduced path of unorganized clouds: docs/inputs.md.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from weldcorr.errors import InputError

FRAME_GLOB = "frame_*"
SAMPLE_PREFIX = "sample:"
#: What an unorganized capture goes without (stderr note; docs/inputs.md has the figures).
REDUCED_PATH_NOTE = ("unorganized frames take the reduced path: median per voxel, no edge "
                     "filter, no see-through check, no per-pixel ray refinement; --intrinsics "
                     "projects them into the camera's image")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``align`` sub-command."""
    p = subparsers.add_parser(
        "align", help="find a part's correction in saved camera frames",
        description="Align the part's model (nominal placement, base frame) to one capture's "
                    "frames and print the correction, or refuse it. Exit 0 accepted, "
                    "3 rejected by the quality gates, 2 bad input.")
    p.add_argument("--model", metavar="PART", help="mesh (STL/OBJ/PLY/OFF, STEP/IGES) or "
                   "point-cloud model (PCD/PLY/XYZ/PTS), base frame, nominal placement; or "
                   "sample:NAME for a sample part (e.g. sample:bracket)")
    p.add_argument("--scene", metavar="FRAME", action="append", required=True,
                   help="a frame file (.npy/.pcd/.ply/.xyz/.pts/.e57/.las/.laz, a 16-bit depth "
                        ".png/.tif with --intrinsics, a rosbag2 .mcap/.db3 or its folder), "
                        "repeat for several frames of one capture; or a scene folder from "
                        "'weldcorr scene'")
    p.add_argument("--scene-units", choices=("m", "mm"), default="m",
                   help="length unit of the scene's point files (default m)")
    p.add_argument("--intrinsics", metavar="FILE", help="the depth camera's intrinsics (JSON: "
                   "width, height, fx, fy, cx, cy): depth images need them; unorganized clouds "
                   "in camera coordinates are projected back into the image with them")
    p.add_argument("--topic", help="rosbag2: the sensor_msgs/PointCloud2 topic (one frame per "
                   "message; default: the bag's only PointCloud2 topic)")
    p.add_argument("--aligned-out", metavar="OUT.ply", help="write the model at the found pose "
                   "(base frame, metres) as PLY, to view with the scene")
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
    from weldcorr.sources.formats import SCENE_SUFFIXES
    from weldcorr.sources.formats.rosbag import is_rosbag

    frames: list[Path] = []
    calibration = Path(args.calibration) if args.calibration else None
    model = _model_path(args.model) if args.model else None
    units = args.model_units
    for item in args.scene:
        path = Path(item)
        if not path.exists():
            raise InputError(f"--scene {path}: no such file or folder")
        if not path.is_dir() or is_rosbag(path):
            frames.append(path)
            continue
        found = sorted(f for f in path.glob(FRAME_GLOB) if f.suffix.lower() in SCENE_SUFFIXES)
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
    if args.topic is not None and not any(is_rosbag(f) for f in frames):
        raise InputError(f"--topic {args.topic}: applies to rosbag2 scenes (.mcap, .db3 or the "
                         "bag's folder) only, and no --scene is one; leave --topic out")
    return frames, calibration, model, units


def _model_path(text: str) -> Path:
    """``--model``: a file, or ``sample:NAME`` (the cell configuration's spelling)."""
    from cad.parts import ALL_PARTS, sample_part_path

    if text.startswith(SAMPLE_PREFIX):
        try:
            return sample_part_path(text[len(SAMPLE_PREFIX):])
        except ValueError as exc:
            raise InputError(f"--model {text}: {exc}") from None
    path = Path(text)
    if path.exists():
        return path
    if text in ALL_PARTS:
        raise InputError(f"--model {text}: no such file; the sample part is --model "
                         f"{SAMPLE_PREFIX}{text}")
    if not path.suffix and len(path.parts) == 1:  # a bare name, neither a file nor a part
        known = ", ".join(SAMPLE_PREFIX + n for n in ALL_PARTS)
        raise InputError(f"--model {text}: no such file, and not a sample part ({known})")
    return path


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
        result, n_frames, preview, inputs = _align(args)
    if args.json:
        data = result.to_json()
        data["inputs"] = inputs
        sys.stdout.write(json.dumps(data, allow_nan=False) + "\n")
    else:
        total = result.timings_ms.get("total", float("nan"))
        lines = [*result.summary_lines(), f"{n_frames} frame(s), {inputs['scene']['layout']}, "
                 f"{total:.0f} ms" + (f", preview {preview}" if preview else "")
                 + (f", aligned model {inputs['aligned_out']}" if inputs["aligned_out"] else "")]
        sys.stdout.write("\n".join(lines) + "\n")
    return 0 if result.accepted else 3


def _intrinsics_used(frame_files, layout) -> bool:
    """Whether ``--intrinsics`` shaped the frames: depth images, or clouds projected into the
    image (organized point grids carry their own)."""
    from weldcorr.sources.formats import FrameLayout, depth_image

    return layout is FrameLayout.PROJECTED or any(
        Path(f).suffix.lower() in depth_image.SUFFIXES for f in frame_files)


def _align(args: argparse.Namespace):
    """Read the inputs, align and write the outputs: (result, frame count, preview path, the
    ``inputs`` object of the JSON output)."""
    from weldcorr.calibration import read_calibration
    from weldcorr.config.pipeline import load_pipeline_config
    from weldcorr.pipeline import PartModel, run_alignment
    from weldcorr.sources.formats import FrameLayout, SceneOptions, load_intrinsics, read_scene

    progress = _Progress()
    frame_files, calib_file, model_file, units = _scene_inputs(args)
    preview = _output_path(args.preview, "--preview", ())
    aligned_out = _output_path(args.aligned_out, "--aligned-out", (".ply",))
    config = load_pipeline_config(args.config)
    calibration = read_calibration(calib_file) if calib_file else None
    if calibration is not None and calibration.repair is not None:
        sys.stderr.write(f"align: {calibration.repair.message(str(calib_file))}\n")
    T_base_camera = calibration.T_base_camera if calibration else None
    intrinsics = load_intrinsics(args.intrinsics) if args.intrinsics else None
    progress("reading")
    scene = read_scene(frame_files, SceneOptions(units=args.scene_units, intrinsics=intrinsics,
                                                 topic=args.topic))
    if scene.layout is FrameLayout.UNORGANIZED:
        sys.stderr.write(f"align: {REDUCED_PATH_NOTE}\n")
    if intrinsics is not None and not _intrinsics_used(frame_files, scene.layout):
        sys.stderr.write("align: note: --intrinsics is not used: the frames are organized point "
                         "grids, and their pixels give the intrinsics\n")
    part = PartModel.load(model_file, units=units or config.model.units)
    if T_base_camera is None:
        _check_near_part(scene.frames, part, config)
    try:
        result = run_alignment(part, scene.frames, T_base_camera, config, progress=progress)
    finally:
        progress.done()
    hint = None if result.accepted else _unit_hint(scene.frames, T_base_camera, part, config)
    if hint is not None:
        sys.stderr.write(f"align: warning: {hint.message()}\n")
    if preview is not None:
        try:
            preview.write_bytes(result.preview_png())
        except OSError as exc:
            raise InputError(f"--preview: cannot write {preview}: {exc}") from None
    written = _write_aligned(part, result.correction, aligned_out) if aligned_out else None
    inputs = {
        "scene": scene.describe(),
        "calibration": None if calibration is None else {
            "file": str(calib_file),
            "repaired": None if calibration.repair is None else calibration.repair.as_dict()},
        "model": str(model_file),
        "model_units": part.units,
        "model_units_hint": None if hint is None else hint.as_json(),
        "aligned_out": written,
    }
    return result, len(scene.frames), preview, inputs


def _output_path(text: str | None, flag: str, suffixes: tuple[str, ...]) -> Path | None:
    if not text:
        return None
    path = Path(text)
    if not path.parent.is_dir():
        raise InputError(f"{flag}: folder {path.parent} does not exist")
    if suffixes and path.suffix.lower() not in suffixes:
        raise InputError(f"{flag} {path}: the file must end in {' or '.join(suffixes)}")
    return path


def _unit_hint(frames, T_base_camera, part, config):
    """``weldcorr.unit_hint``'s verdict on the model's unit against this scene (or None)."""
    from weldcorr.unit_hint import capture_unit_hint

    return capture_unit_hint(part, frames, T_base_camera, config)


def _check_near_part(frames, part, config) -> None:
    """Without a calibration the frames are taken as in the base frame: when not one point lies
    near the part's nominal box, the calibration was forgotten (bad input, not a refusal), or
    the model was read in the wrong unit (said so when the scene tells)."""
    import numpy as np

    from weldcorr.unit_hint import base_points

    margin_m = config.filters.roi.margin_m
    lo, hi = part.bounds()
    pts = base_points(frames, None)
    if np.all((pts >= lo - margin_m) & (pts <= hi + margin_m), axis=1).any():
        return
    hint = _unit_hint(frames, None, part, config)
    if hint is not None:
        raise InputError(hint.message())
    raise InputError(f"no scene point lies within {margin_m * 1e3:.0f} mm of the part's nominal "
                     "place with the frames taken as in the robot base frame (no --calibration):"
                     " frames in camera coordinates need --calibration CALIB.json "
                     "(T_base_camera)")


def _write_aligned(part, correction, path: Path) -> str | None:
    """The model moved by the correction as PLY (None when no correction was found)."""
    import numpy as np
    import trimesh

    C = np.asarray(correction, dtype=np.float64)
    if not np.isfinite(C).all():
        return None
    if part.mesh is not None:
        moved = part.mesh.copy()
        moved.apply_transform(C)
    else:
        pts = np.asarray(part.cloud, dtype=np.float64)
        moved = trimesh.PointCloud(pts @ C[:3, :3].T + C[:3, 3])
    try:
        moved.export(path, file_type="ply")
    except OSError as exc:
        raise InputError(f"--aligned-out: cannot write {path}: {exc}") from None
    return str(path)

"""``weldcorr camera-check``: the camera's noise, measured on a capture of a flat plate.

    weldcorr camera-check --scene DIR-or-FRAME [--scene FRAME ...] [--scene-units m|mm]
                          [--intrinsics FILE] [--out SENSOR.toml]

Point the camera at a flat plate (any flat, matt sheet filling most of the view, at the
working distance), capture the frames the cell will capture (``[camera] frames``), and run
this on them. It prints one frame's noise per range, the per-pixel spread over frames, the
share of the noise that is the same in every frame (more frames do not average it), and the
correlation length between pixels, and writes them as the ``[sensor]`` section of a pipeline
config (the prior the pipeline uses where a capture cannot be measured). Exit codes: 0 ok, 2 a
capture that is not a plate (or unreadable input).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from weldcorr.errors import InputError

#: Share of the returns that must lie on one plane for the capture to count as a plate.
MIN_PLATE_SHARE = 0.8
#: A plate's returns lie no further off its plane (1 sigma) than this many times the measured
#: noise, plus an allowance for a sheet that is not quite flat.
MAX_FLATNESS_RATIO = 3.0
FLATNESS_ALLOWANCE_M = 0.0005


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``camera-check`` sub-command."""
    p = subparsers.add_parser(
        "camera-check", help="measure the camera's noise and its correlation on a flat plate",
        description="Measure the depth camera's noise (against range), the per-pixel spread "
                    "over frames, the static share and the correlation length between pixels "
                    "on a capture of a flat plate, and write them as a [sensor] config section.")
    p.add_argument("--scene", metavar="FRAME", action="append", required=True,
                   help="an organized frame file (camera coordinates); repeat for several "
                        "frames of one capture; or a scene folder")
    p.add_argument("--scene-units", choices=("m", "mm"), default="m",
                   help="length unit of the frame files (default m)")
    p.add_argument("--intrinsics", metavar="FILE",
                   help="camera intrinsics (for unorganized clouds: they are projected)")
    p.add_argument("--out", metavar="SENSOR.toml",
                   help="write the [sensor] section here (default: print it)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.set_defaults(func=run)


def _frame_files(items: list[str]) -> list[Path]:
    from weldcorr.sources.formats import SCENE_SUFFIXES

    files: list[Path] = []
    for item in items:
        path = Path(item)
        if not path.exists():
            raise InputError(f"--scene {path}: no such file or folder")
        if path.is_dir():
            found = sorted(f for f in path.glob("frame_*") if f.suffix.lower() in SCENE_SUFFIXES)
            if not found:
                raise InputError(f"scene folder {path} holds no frame_*.npy/.pcd/... files")
            files += found
        else:
            files.append(path)
    return files


def plate_mask(frames: list[np.ndarray]) -> tuple[np.ndarray, float, float]:
    """(pixels on the dominant plane of the median frame, their share of the returns, their
    robust spread about that plane in metres)."""
    with warnings.catch_warnings():  # a pixel without any return is NaN: expected
        warnings.simplefilter("ignore", RuntimeWarning)
        median = np.nanmedian(np.stack([np.where(np.isfinite(f) & (f[..., 2:3] > 0), f,
                                                 np.nan) for f in frames]), axis=0)
    flat = median.reshape(-1, 3)
    ok = np.isfinite(flat).all(axis=1)
    if np.count_nonzero(ok) < 1000:
        raise InputError(f"the capture has {np.count_nonzero(ok)} returns: not enough to "
                         "measure (a plate filling the view gives tens of thousands)")
    pts = flat[ok]
    fit = pts[:: max(len(pts) // 50_000, 1)]
    h, w = median.shape[:2]  # the first plane: the centre of the image, where the plate is
    rows, cols = np.unravel_index(np.flatnonzero(ok)[:: max(len(pts) // 50_000, 1)], (h, w))
    keep = (np.abs(rows - h / 2) < h / 6) & (np.abs(cols - w / 2) < w / 6)
    if np.count_nonzero(keep) < 100:
        keep = np.ones(len(fit), dtype=bool)
    for _ in range(6):  # the plane of the inliers, trimmed at 4 robust sigma
        centre = fit[keep].mean(axis=0)
        normal = np.linalg.svd(fit[keep] - centre, full_matrices=False)[2][2]
        d = np.abs((fit - centre) @ normal)
        limit = max(4.0 * 1.4826 * float(np.median(d[keep])), 1e-5)
        keep = d <= limit
    on = np.abs((pts - centre) @ normal) <= limit
    mask = np.zeros(len(flat), dtype=bool)
    mask[np.flatnonzero(ok)[on]] = True
    return (mask.reshape(median.shape[:2]), float(np.count_nonzero(on)) / len(pts),
            limit / 4.0)


#: Said (printed and in the written section) where the static share cannot be measured.
NO_STATIC_SHARE = ("static share not measured from one frame, so not written (the config's "
                   "prior applies; capture several frames to measure it)")


def sensor_toml(model, frames: int, ranges: tuple[float, float]) -> str:
    """The ``[sensor]`` section for a pipeline config, with where it was measured. Without a
    measured static share (one frame) the key is left out, with a comment saying why."""
    static = (f"static_share = {model.static_share:.3f}\n" if model.static_share is not None
              else f"# {NO_STATIC_SHARE}\n")
    return (f"# weldcorr camera-check: {frames} frame(s) of a flat plate at "
            f"{ranges[0]:.2f}-{ranges[1]:.2f} m\n"
            "[sensor]\n"
            f"correlation_px = {model.correlation_px:.2f}\n"
            f"noise_mm = {model.noise_m * 1e3:.4f}\n" + static)


def run(args: argparse.Namespace) -> int:
    from weldcorr.config.sensor import SensorConfig
    from weldcorr.sensor import measure
    from weldcorr.sources.formats import FrameLayout, SceneOptions, load_intrinsics, read_scene

    if args.out:  # known before the measurement, not after it
        out = Path(args.out)
        if out.is_dir():
            raise InputError(f"--out {out} is a folder; give the file to write")
        if out.exists() and not args.force:  # a whole config, say
            raise InputError(f"--out {out} exists; pass --force to replace it")
        if not out.resolve().parent.is_dir():
            raise InputError(f"--out {out}: folder {out.resolve().parent} does not exist")
    intrinsics = load_intrinsics(args.intrinsics) if args.intrinsics else None
    scene = read_scene(_frame_files(args.scene),
                       SceneOptions(units=args.scene_units, intrinsics=intrinsics))
    if scene.layout is FrameLayout.UNORGANIZED:
        raise InputError("camera-check needs organized frames (image-shaped, camera "
                         "coordinates) or --intrinsics to project the clouds")
    frames = [np.asarray(f, dtype=np.float64) for f in scene.frames]
    if any(f.shape != frames[0].shape for f in frames):
        raise InputError("the frames differ in size: give the frames of one capture")
    mask, share, spread = plate_mask(frames)
    if share < MIN_PLATE_SHARE:
        raise InputError(f"not a flat plate: {100 * share:.0f} % of the returns lie on one "
                         f"plane (a plate capture needs {100 * MIN_PLATE_SHARE:.0f} %); point "
                         "the camera at a flat sheet filling the view")
    cfg = SensorConfig(max_pixels=400_000)
    model = measure(np.stack([f[..., 2] for f in frames]), mask, cfg)
    if model is None:
        raise InputError(f"not a flat plate: fewer than {cfg.min_pixels} pixels with a "
                         "complete flat neighbourhood")
    # the frame-to-frame spread is pure noise; a local plane also takes a curve for noise
    noise = model.temporal_m if model.temporal_m is not None else model.noise_m
    if spread > MAX_FLATNESS_RATIO * noise + FLATNESS_ALLOWANCE_M:
        raise InputError(f"not a flat plate: the returns lie {spread * 1e3:.2f} mm (1 sigma) "
                         f"off one plane against a noise of {noise * 1e3:.2f} mm: the "
                         "surface is curved or stepped")
    z = np.stack([f[..., 2] for f in frames])[:, mask]
    ranges = (float(np.nanmin(z)), float(np.nanmax(z)))
    w, h = frames[0].shape[1], frames[0].shape[0]
    lines = [f"camera-check: {len(frames)} frame(s) {w}x{h}, plate {100 * share:.0f} % of the "
             f"returns, {ranges[0]:.2f}-{ranges[1]:.2f} m, {model.pixels} pixels measured",
             f"noise (1 sigma, one frame): {model.noise_m * 1e3:.3f} mm"]
    lines += [f"  at {zr:.2f} m: {s * 1e3:.3f} mm" for zr, s in model.noise_by_range]
    if model.temporal_m is not None:
        lines.append(f"per-pixel spread over frames: {model.temporal_m * 1e3:.3f} mm; static "
                     f"share {model.static_share:.2f} (the same in every frame: more frames "
                     "do not average it)")
    else:
        lines.append(f"one frame: no per-pixel spread over frames; {NO_STATIC_SHARE}")
    indep = " (independent pixels)" if model.inflation == 1.0 else ""
    lines.append(f"correlation length: {model.correlation_px:.2f} px (1/e){indep}; "
                 f"information inflation {model.inflation:.1f}")
    print("\n".join(lines))
    text = sensor_toml(model, len(frames), ranges)
    if args.out:
        out = Path(args.out)
        try:
            out.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise InputError(f"--out {out}: cannot write ({exc.strerror})") from None
        print(f"wrote {out}")
    else:
        sys.stdout.write("\n" + text)
    return 0

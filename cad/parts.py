"""The sample welded parts shipped in cad/models/ (STL, mm, base frame, nominal placement).

See cad/models/README.md for sizes, features and weakly constrained directions.
Regenerate with ``python -m cad.make_models``.
"""

from __future__ import annotations

from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent / "models"

#: Names of the sample parts a cell knows by default, each a file MODELS_DIR / f"{name}.stl".
SAMPLE_PARTS: tuple[str, ...] = ("bracket", "tframe", "pipe")
#: More sample parts for the camera benchmark (bench/camera_bench.py), by name like the others.
BENCH_PARTS: tuple[str, ...] = ("flange", "tunnel", "channel")
#: Every shipped sample part.
ALL_PARTS: tuple[str, ...] = SAMPLE_PARTS + BENCH_PARTS

#: Directions in which each part's pose is weakly constrained (for benchmarks and gates).
WEAK_DIRECTIONS: dict[str, tuple[str, ...]] = {
    "bracket": (),
    "tframe": (),
    "pipe": ("translation along the pipe axis", "rotation about the pipe axis"),
    "flange": (),
    "tunnel": (),
    "channel": (),
}


def sample_part_path(name: str) -> Path:
    """Path of the sample part's STL (mm, base frame); ValueError for an unknown name."""
    if name not in ALL_PARTS:
        raise ValueError(f"unknown sample part {name!r} (known: {', '.join(ALL_PARTS)})")
    path = MODELS_DIR / f"{name}.stl"
    if not path.is_file():
        raise ValueError(f"sample part {name!r}: {path} is missing; run python -m cad.make_models")
    return path

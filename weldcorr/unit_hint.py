"""A model read in the wrong length unit: told from where its nominal box lies against the scene.

A model file has no unit of its own (STL, PLY, OBJ); it is read in ``--model-units`` (a part's
``units`` in a cell). Read in the wrong one, a part's coordinates, its nominal place included,
are scaled by 10, 25.4 or 1000: its box lies where the camera sees nothing, or spans far more
than the whole scene, and the alignment is refused as "part missing". :func:`model_unit_hint`
tells that case apart: the box in the unit given holds too few scene points (or dwarfs the
scene), and the same file read in another unit gives a box of a plausible size that holds
them. All in metres, base frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Length of one file unit in metres (the units ``--model-units`` takes).
UNIT_M: dict[str, float] = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254}
UNIT_NAMES: dict[str, str] = {"m": "metres", "mm": "millimetres", "cm": "centimetres",
                              "in": "inches"}
#: A box more than this many times the scene's extent cannot be a part the camera sees.
MAX_SIZE_RATIO = 2.0
#: Another unit is named only when its box holds this many times the points of the given one.
MIN_GAIN = 10.0
#: Scene points looked at (a subsample of larger scenes).
MAX_SCENE_POINTS = 200_000


@dataclass(frozen=True)
class UnitHint:
    """The unit the model file was read in, the one it more likely is in, and the evidence."""

    given: str
    likely: str
    points_given: int
    points_likely: int

    def message(self, flag: str = "--model-units") -> str:
        return (f"the model may be in {UNIT_NAMES[self.likely]}, not {UNIT_NAMES[self.given]}: "
                f"read in {self.given} its nominal box (plus the search margin) holds "
                f"{self.points_given} scene points, read in {self.likely} "
                f"{self.points_likely}; check {flag}")

    def as_json(self) -> dict[str, object]:
        return {"given": self.given, "likely": self.likely, "points_given": self.points_given,
                "points_likely": self.points_likely}


def _inside(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin_m: float) -> int:
    return int(np.count_nonzero(np.all((points >= lo - margin_m) & (points <= hi + margin_m),
                                       axis=1)))


def model_unit_hint(vertices_m: np.ndarray, given: str, scene_points_m: np.ndarray, *,
                    margin_m: float, min_points: int) -> UnitHint | None:
    """A :class:`UnitHint` when the same model file read in another unit than ``given`` gives a
    nominal box of a plausible size (no larger than the scene) that holds at least
    ``min_points`` scene points and ``MIN_GAIN`` times those of the box in ``given`` (or the box
    in ``given`` dwarfs the scene); else None. For a refused alignment: an accepted one settles
    the unit. ``vertices_m``: the model as read (metres, base frame); ``scene_points_m``: the
    capture's points, base frame; ``margin_m``: the search margin around the nominal box."""
    if given not in UNIT_M:
        return None
    V = np.asarray(vertices_m, dtype=np.float64).reshape(-1, 3)
    P = np.asarray(scene_points_m, dtype=np.float64).reshape(-1, 3)
    P = P[np.isfinite(P).all(axis=1)]
    if len(V) == 0 or len(P) < min_points:
        return None
    if len(P) > MAX_SCENE_POINTS:
        P = P[np.random.default_rng(0).choice(len(P), MAX_SCENE_POINTS, replace=False)]
    lo_s, hi_s = np.percentile(P, [1.0, 99.0], axis=0)
    scene_extent = float(np.max(hi_s - lo_s))
    if scene_extent <= 0:
        return None

    def look(scale: float) -> tuple[int, float]:
        lo, hi = V.min(axis=0) * scale, V.max(axis=0) * scale
        return _inside(P, lo, hi, margin_m), float(np.max(hi - lo))

    n_given, size_given = look(1.0)
    too_big = size_given > MAX_SIZE_RATIO * scene_extent
    best: UnitHint | None = None
    for unit, metres in UNIT_M.items():
        if unit == given:
            continue
        n, size = look(metres / UNIT_M[given])
        if n < min_points or size > scene_extent:
            continue
        if not too_big and n < MIN_GAIN * max(n_given, 1):
            continue
        if best is None or n > best.points_likely:
            best = UnitHint(given, unit, n_given, n)
    return best


def base_points(frames, T_base_camera: np.ndarray | None,
                max_points: int = MAX_SCENE_POINTS) -> np.ndarray:
    """An even subsample (at most about ``max_points`` pixels looked at) of the frames' points
    with a return, in the base frame (frames taken as in it without ``T_base_camera``),
    metres."""
    from weldcorr.frames import finite_points

    total = sum(np.size(f) // 3 for f in frames)
    step = max(1, -(-total // max_points))
    pts = np.concatenate([finite_points(np.asarray(f).reshape(-1, 3)[::step]) for f in frames])
    if T_base_camera is None:
        return pts
    T = np.asarray(T_base_camera, dtype=np.float64)
    return pts @ T[:3, :3].T + T[:3, 3]


def capture_unit_hint(part, frames, T_base_camera: np.ndarray | None,
                      config) -> UnitHint | None:
    """:func:`model_unit_hint` for a loaded ``PartModel`` and one capture's frames, with the
    pipeline config's search margin and fewest scene points."""
    return model_unit_hint(part.vertices, part.units, base_points(frames, T_base_camera),
                           margin_m=config.filters.roi.margin_m,
                           min_points=config.filters.min_scene_points)

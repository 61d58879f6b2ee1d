"""Jump-edge filter for organized frames: remove flying (mixed) pixels and veil points.

A time-of-flight pixel whose footprint straddles a depth edge reports a range between the two
surfaces: a "flying pixel", and along a silhouette a "veil" of them hanging between the part and
what lies behind it. In an organized frame they are found from the pixel grid alone. A pair of
neighbouring pixels (4- or 8-connected, both with a return) is an edge when

- the range jumps by more than ``max(abs_m, rel * range)`` (both 0: test off), or
- the line between the two points runs within ``veil_angle_deg`` of the viewing ray (the
  classic veil/shadow-point test: the "surface" between them would be seen at a grazing angle
  of more than ``90 - veil_angle_deg`` degrees; 0: test off). The line's lateral extent is
  taken as range x the angle between neighbouring rays (the median over the frame, so no
  intrinsics are needed), not from the points themselves: lateral point noise (a jittered
  ray) would otherwise make close neighbours on a plain surface look like a veil.

With ``min_support = 0`` every pixel of an edge pair is removed (the classic rule: both sides
of each depth jump go). With ``min_support = k`` a pixel is removed only if it has an edge and
fewer than k neighbours that continue its surface: a pixel on a straight edge of a surface has
5 such neighbours (8-connected; 3 when 4-connected), a one-pixel veil at most 3 (2). Then the
removed set can be grown by ``dilation`` pixels (8-connected). NaN neighbours are not edges.
Camera coordinates (the camera at the origin), metres; vectorized (array slices per direction).
"""

from __future__ import annotations

import math

import numpy as np

# neighbour offsets (dy, dx); each pair is tested once and marks both of its pixels
_OFFSETS_4 = ((0, 1), (1, 0))
_OFFSETS_8 = ((0, 1), (1, 0), (1, 1), (1, -1))


def _pair_slices(dy: int, dx: int) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """Slices (a, b) so that frame[b] is frame[a] moved by (dy, dx); dy >= 0."""
    rows_a, rows_b = slice(0, -dy if dy else None), slice(dy, None)
    if dx >= 0:
        cols_a, cols_b = slice(0, -dx if dx else None), slice(dx, None)
    else:
        cols_a, cols_b = slice(-dx, None), slice(0, dx)
    return (rows_a, cols_a), (rows_b, cols_b)


def _dilate(mask: np.ndarray, steps: int) -> np.ndarray:
    """Grow a boolean (H, W) mask by ``steps`` pixels, 8-connected."""
    out = mask
    for _ in range(steps):
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        rows = grown.copy()
        grown[:, 1:] |= rows[:, :-1]
        grown[:, :-1] |= rows[:, 1:]
        out = grown
    return out


#: the sparse grid of pixel pairs the median ray angle is taken over (every this many pixels)
RAY_ANGLE_STEP = 8


def _ray_angle(a: np.ndarray, b: np.ndarray, both: np.ndarray,
               step: int = RAY_ANGLE_STEP) -> float:
    """Median angle (rad) between the rays through neighbouring pixels (a sparse grid of pairs)."""
    sub = both[::step, ::step]
    return _median_sin(a[::step, ::step][sub], b[::step, ::step][sub])


def _median_sin(a: np.ndarray, b: np.ndarray) -> float:
    """Median sine of the angle between the rays through the points a[i] and b[i] (K, 3)."""
    pa, pb = a.astype(np.float64), b.astype(np.float64)
    if len(pa) == 0:
        return 0.0
    cross = np.cross(pa, pb)
    sin = np.sqrt((cross * cross).sum(axis=1) / ((pa * pa).sum(axis=1) * (pb * pb).sum(axis=1)))
    return float(np.median(sin))


def ray_angle_pairs(shape: tuple[int, int], connectivity: int = 8
                    ) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]:
    """The flat pixel indices (a, b) of the pixel pairs an (H, W) frame's median ray angle is
    taken over, per neighbour offset (dy, dx): pass the frame's points at them to
    ``ray_angles`` to filter a crop of the frame exactly as the whole frame."""
    H, W = shape
    out = {}
    for dy, dx in _OFFSETS_8 if connectivity == 8 else _OFFSETS_4:
        if dy >= H or abs(dx) >= W:
            continue
        rows = np.arange(0, H - dy, RAY_ANGLE_STEP)
        cols = np.arange(max(-dx, 0), W - max(dx, 0), RAY_ANGLE_STEP)
        a = (rows[:, None] * W + cols[None, :]).ravel()
        out[(dy, dx)] = (a, a + dy * W + dx)
    return out


def _returns(p: np.ndarray) -> np.ndarray:
    """Which points (..., 3) float32 have a return: finite, not at the camera centre."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    r2 = x * x + y * y + z * z
    return np.isfinite(np.sqrt(r2)) & (r2 > 0)


def ray_angles(pairs: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]
               ) -> dict[tuple[int, int], float]:
    """The median ray angle per offset from the frame's points (K, 3) at ``ray_angle_pairs``'
    pixels: ``{offset: (points at a, points at b)}``."""
    out = {}
    for key, (a, b) in pairs.items():
        a32, b32 = np.asarray(a, dtype=np.float32), np.asarray(b, dtype=np.float32)
        both = _returns(a32) & _returns(b32)
        out[key] = _median_sin(a32[both], b32[both])
    return out

def jump_edge_mask(
    frame: np.ndarray,
    abs_m: float = 0.01,
    rel: float = 0.02,
    veil_angle_deg: float = 10.0,
    connectivity: int = 8,
    dilation: int = 0,
    min_support: int = 4,
    angles: dict[tuple[int, int], float] | None = None,
) -> np.ndarray:
    """(H, W) bool mask of the pixels to remove from an organized (H, W, 3) frame.

    ``frame`` in camera coordinates (metres, camera at the origin), NaN = no return. See the
    module docstring for the tests; ``connectivity`` is 4 or 8, ``dilation`` in pixels.
    ``angles``: the median ray angle per offset (``ray_angles``) of the whole frame this one is
    a crop of; without them they are taken from this frame.
    """
    P = np.asarray(frame, dtype=np.float32)
    if P.ndim != 3 or P.shape[2] != 3:
        raise ValueError(f"jump_edge_mask: need an organized (H, W, 3) frame, got {P.shape}")
    if connectivity not in (4, 8):
        raise ValueError(f"jump_edge_mask: connectivity must be 4 or 8, got {connectivity}")
    H, W = P.shape[:2]
    x, y, z = (np.ascontiguousarray(P[..., i]) for i in range(3))  # fast strided-free slices
    r2 = x * x + y * y + z * z  # NaN where there is no return
    r = np.sqrt(r2)
    ok = np.isfinite(r) & (r2 > 0)
    edge = np.zeros((H, W), dtype=bool)  # an edge to at least one neighbour
    support = np.zeros((H, W), dtype=np.int8)  # neighbours that continue the surface
    use_jump = abs_m > 0 or rel > 0
    cot = np.float32(1.0 / math.tan(math.radians(veil_angle_deg))) if veil_angle_deg > 0 else None
    for dy, dx in _OFFSETS_8 if connectivity == 8 else _OFFSETS_4:
        if dy >= H or abs(dx) >= W:
            continue
        sa, sb = _pair_slices(dy, dx)
        both = ok[sa] & ok[sb]
        with np.errstate(invalid="ignore"):  # in place: the same float32 arithmetic
            dr = np.subtract(r[sb], r[sa])
            np.abs(dr, out=dr)
            near = np.minimum(r[sa], r[sb])
            if use_jump:
                lim = np.multiply(near, np.float32(rel))
                np.maximum(lim, np.float32(abs_m), out=lim)
            else:
                lim = np.full_like(near, np.inf)
            if cot is not None:  # |dr| > lateral / tan(angle): the line runs along the ray
                alpha = (angles[(dy, dx)] if angles is not None
                         else _ray_angle(P[sa], P[sb], both))
                np.multiply(near, np.float32(alpha * cot), out=near)
                np.minimum(lim, near, out=lim)
            bad = dr > lim
        good = both & ~bad
        bad &= both
        edge[sa] |= bad
        edge[sb] |= bad
        support[sa] += good
        support[sb] += good
    mask = edge & (support < min_support) if min_support > 0 else edge
    if dilation > 0:
        mask = _dilate(mask, dilation)
    return mask & ok


def remove_jump_edges(
    frame: np.ndarray,
    abs_m: float = 0.01,
    rel: float = 0.02,
    veil_angle_deg: float = 10.0,
    connectivity: int = 8,
    dilation: int = 0,
    min_support: int = 4,
    angles: dict[tuple[int, int], float] | None = None,
) -> tuple[np.ndarray, int]:
    """The frame with jump-edge pixels set to NaN, and how many were removed.

    An organized (H, W, 3) frame (camera coordinates, metres) gets a float copy; anything else
    (an unorganized (N, 3) cloud) is returned unchanged with 0 removed.
    """
    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3 or min(arr.shape[:2]) < 2:
        return frame, 0
    mask = jump_edge_mask(arr, abs_m, rel, veil_angle_deg, connectivity, dilation,
                          min_support, angles)
    out = np.array(arr, dtype=np.result_type(arr.dtype, np.float32), copy=True)
    out[mask] = np.nan
    return out, int(mask.sum())

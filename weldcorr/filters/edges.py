"""Jump-edge filter for organized frames: remove flying (mixed) pixels and veil points.

A time-of-flight pixel whose footprint straddles a depth edge reports a range between the two
surfaces: a "flying pixel", and along a silhouette a "veil" of them hanging between the part and
what lies behind it. In an organized frame they are found from the pixel grid alone: a pixel is
removed when, against any of its 4 or 8 neighbours (both pixels with a return),

- the range jumps by more than ``max(abs_m, rel * range)`` (``abs_m <= 0`` and ``rel <= 0``
  switch this test off), or
- the line to the neighbour runs within ``veil_angle_deg`` of the viewing ray (the classic
  veil/shadow-point test: the "surface" between the two pixels would be seen at a grazing
  angle of more than ``90 - veil_angle_deg`` degrees; 0 switches it off).

Both pixels of such a pair are removed, then the removed set is grown by ``dilation`` pixels
(8-connected). NaN neighbours are not edges. Camera coordinates (the camera at the origin),
metres; fully vectorized (array slices per neighbour direction).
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


def jump_edge_mask(
    frame: np.ndarray,
    abs_m: float = 0.02,
    rel: float = 0.0,
    veil_angle_deg: float = 10.0,
    connectivity: int = 8,
    dilation: int = 0,
    min_support: int = 0,
) -> np.ndarray:
    """(H, W) bool mask of the pixels to remove from an organized (H, W, 3) frame.

    ``frame`` in camera coordinates (metres, camera at the origin), NaN = no return. See the
    module docstring for the tests; ``connectivity`` is 4 or 8, ``dilation`` in pixels.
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
    cos2 = np.float32(math.cos(math.radians(veil_angle_deg)) ** 2)
    use_veil = veil_angle_deg > 0
    for dy, dx in _OFFSETS_8 if connectivity == 8 else _OFFSETS_4:
        if dy >= H or abs(dx) >= W:
            continue
        sa, sb = _pair_slices(dy, dx)
        both = ok[sa] & ok[sb]
        with np.errstate(invalid="ignore"):
            dr = r[sb] - r[sa]
            bad = np.zeros_like(both)
            if use_jump:
                lim = np.minimum(r[sa], r[sb])
                lim *= np.float32(rel)
                np.maximum(lim, np.float32(abs_m), out=lim)
                bad |= np.abs(dr) > lim
            if use_veil:  # the ray through a pixel and its neighbour's differ by < 0.2 deg,
                # so the line's component along the ray is the range difference
                d2 = np.square(x[sb] - x[sa])
                d2 += np.square(y[sb] - y[sa])
                d2 += np.square(z[sb] - z[sa])
                d2 *= cos2
                bad |= np.square(dr) > d2  # angle(ray, line) < veil_angle_deg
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
    abs_m: float = 0.02,
    rel: float = 0.0,
    veil_angle_deg: float = 10.0,
    connectivity: int = 8,
    dilation: int = 0,
    min_support: int = 0,
) -> tuple[np.ndarray, int]:
    """The frame with jump-edge pixels set to NaN, and how many were removed.

    An organized (H, W, 3) frame (camera coordinates, metres) gets a float copy; anything else
    (an unorganized (N, 3) cloud) is returned unchanged with 0 removed.
    """
    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3 or min(arr.shape[:2]) < 2:
        return frame, 0
    mask = jump_edge_mask(arr, abs_m, rel, veil_angle_deg, connectivity, dilation,
                          min_support)
    out = np.array(arr, dtype=np.result_type(arr.dtype, np.float32), copy=True)
    out[mask] = np.nan
    return out, int(mask.sum())

"""Camera frames: readers and the multi-frame median.

A frame is an organized ``(H, W, 3)`` array (NaN = no return) or an unorganized ``(N, 3)`` array,
float, metres, in camera coordinates (or base coordinates when there is no calibration).
Readers: .npy, .pcd, .ply, .xyz, .pts (Open3D). An organized PCD (HEIGHT > 1) keeps its
``HEIGHT x WIDTH`` layout with NaN pixels; unorganized clouds lose their non-finite points.

Several organized frames of one shape are combined per pixel: the median of the depth (z) over
the frames with a return, requiring ``min_valid`` returns, and the point is the mean of the frames
that hold the median depth (one frame for an odd count, the middle two for an even one). Other
frames are combined by a median per voxel.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from weldcorr.errors import InputError

log = logging.getLogger(__name__)

FRAME_SUFFIXES = (".npy", ".pcd", ".ply", ".xyz", ".pts")
# Up to this many frames the median uses a min/max transposition sort (fast for a few frames).
_NETWORK_MAX_FRAMES = 16


def is_organized(frame: np.ndarray) -> bool:
    """True for an ``(H, W, 3)`` frame."""
    return frame.ndim == 3 and frame.shape[2] == 3


def organized_shape(frames) -> tuple[int, int] | None:
    """(H, W) of frames that are all organized and of one size; None otherwise (or none)."""
    if not len(frames) or not all(is_organized(np.asarray(f)) for f in frames):
        return None
    if len({np.shape(f) for f in frames}) != 1:
        return None
    return tuple(np.shape(frames[0])[:2])


def finite_points(frame: np.ndarray) -> np.ndarray:
    """The frame's points with a return, ``(N, 3)`` float64 (drops NaN/inf and exact zeros)."""
    pts = np.asarray(frame).reshape(-1, 3)
    return pts[return_mask(pts)].astype(np.float64)


def _pcd_layout(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PCD header, or None when the header cannot be parsed."""
    width = height = None
    with path.open("rb") as fh:
        for _ in range(64):
            line = fh.readline(4096).decode("latin-1").strip()
            if not line:
                continue
            key, _, value = line.partition(" ")
            if key.upper() == "WIDTH":
                width = int(value.split()[0])
            elif key.upper() == "HEIGHT":
                height = int(value.split()[0])
            elif key.upper() == "DATA":
                break
    if width is None or height is None:
        return None
    return width, height


def _read_open3d(path: Path) -> np.ndarray:
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(
        str(path), remove_nan_points=False, remove_infinite_points=False
    )
    return np.asarray(cloud.points, dtype=np.float64)


def _check_array(arr: np.ndarray, path: Path) -> np.ndarray:
    if arr.dtype.kind not in "fiu":
        raise InputError(f"frame file {path}: array of type {arr.dtype} is not numeric")
    if not (arr.ndim == 2 and arr.shape[1] == 3) and not is_organized(arr):
        raise InputError(f"frame file {path}: expected (H, W, 3) or (N, 3), got {arr.shape}")
    return arr.astype(np.float64) if arr.dtype.kind in "iu" else arr


def read_frame(path: str | Path) -> np.ndarray:
    """Read one frame file; organized ``(H, W, 3)`` where the file is organized, else ``(N, 3)``.

    Units are the file's (metres by convention); no frame change is applied.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if p.is_dir():
        raise InputError(f"frame file {p} is a folder (give frame files, or a 'weldcorr scene' "
                         "folder to weldcorr align --scene)")
    if not p.is_file():
        raise InputError(f"frame file {p} does not exist")
    if suffix not in FRAME_SUFFIXES:
        raise InputError(
            f"frame file {p}: unsupported format {suffix!r} (use {', '.join(FRAME_SUFFIXES)})"
        )
    if suffix == ".npy":
        try:
            arr = np.load(p, allow_pickle=False)
        except ValueError as exc:
            if "pickled" in str(exc) or "allow_pickle" in str(exc):  # not a plain numeric array
                exc = "not a plain numeric .npy array (object or pickled data are not read)"
            raise InputError(f"frame file {p} is not a readable .npy array: {exc}") from None
        except (OSError, EOFError) as exc:  # EOFError: an empty file
            raise InputError(f"frame file {p} is not a readable .npy array: {exc}") from None
        arr = _check_array(arr, p)
    else:
        pts = _read_open3d(p)
        if pts.shape[0] == 0:
            raise InputError(f"frame file {p} holds no points (or is not a valid {suffix} file)")
        layout = _pcd_layout(p) if suffix == ".pcd" else None
        if layout and layout[1] > 1 and layout[0] * layout[1] == pts.shape[0]:
            arr = pts.reshape(layout[1], layout[0], 3)
        else:
            arr = finite_points(pts)
    if not np.isfinite(arr).all(axis=-1).any():
        raise InputError(f"frame file {p} has no finite point")
    log.debug("read frame %s: shape %s", p, arr.shape)
    return arr


def return_mask(pts: np.ndarray) -> np.ndarray:
    """Mask of ``(N, 3)`` points with a return: all coordinates finite, not the all-zero point."""
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    s = x + y
    s += z  # NaN/inf in any coordinate propagates into the sum
    mask = np.isfinite(s)
    mask &= (z != 0) | (x != 0) | (y != 0)
    return mask


def _transposition_sort(z: np.ndarray) -> np.ndarray:
    """Sort along axis 0 by odd-even transposition (min/max); fast for a few rows."""
    s = z.copy()
    n = s.shape[0]
    for step in range(n):
        start = step % 2
        for i in range(start, n - 1, 2):
            lo = np.minimum(s[i], s[i + 1])
            np.maximum(s[i], s[i + 1], out=s[i + 1])
            s[i] = lo
    return s


def median_organized(frames: Sequence[np.ndarray], min_valid: int) -> np.ndarray:
    """Per-pixel median of organized frames of one shape; NaN where fewer than ``min_valid``."""
    return median_and_returns(frames, min_valid)[0]


def median_and_returns(frames: Sequence[np.ndarray], min_valid: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """``median_organized(frames, min_valid)`` and ``returns_per_pixel(frames)``, the returns
    counted once for both."""
    flat = [np.asarray(f, dtype=np.float32).reshape(-1, 3) for f in frames]
    H, W = np.shape(frames[0])[:2]
    median, n = _median_and_counts(flat)
    if n is None:  # one frame: its returns
        n = return_mask(flat[0]).astype(np.intp)
    else:
        median[n < max(1, min_valid)] = np.nan
    return median.reshape(H, W, 3), n


def median_at(frames: Sequence[np.ndarray], pixels: np.ndarray, min_valid: int) -> np.ndarray:
    """(K, 3) float32: ``median_organized(frames, min_valid)`` at the flat pixel indices
    ``pixels`` only, the same values, without combining the rest of the image."""
    return medians_at(frames, pixels, (min_valid,))[0]


def medians_at(frames: Sequence[np.ndarray], pixels: np.ndarray,
               min_valids: Sequence[int]) -> list[np.ndarray]:
    """``median_at(frames, pixels, m)`` for each ``m`` of ``min_valids``, the frames gathered
    and combined once (only the pixels with too few returns differ)."""
    idx = np.asarray(pixels, dtype=np.intp)
    flat = [np.asarray(np.asarray(f).reshape(-1, 3)[idx], dtype=np.float32) for f in frames]
    median, n = _median_and_counts(flat)
    out = []
    for k, min_valid in enumerate(min_valids):
        m = median if k == len(min_valids) - 1 else median.copy()
        if n is not None:
            m[n < max(1, min_valid)] = np.nan
        out.append(m)
    return out


def _first_set_bit_table(bits: int) -> np.ndarray:
    """For each mask below 2**bits: 1 + the index of its lowest set bit, 0 for none."""
    table = np.zeros(1 << bits, dtype=np.intp)
    for b in reversed(range(bits)):
        table[(np.arange(1 << bits) >> b) & 1 == 1] = b + 1
    return table


_FIRST_SET_BIT = {8: _first_set_bit_table(8), 16: _first_set_bit_table(16)}


def _first_equal(zk: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(N,) the first row i >= 1 of the (F, N) ``zk`` with ``zk[i] == z``, 0 where none.

    One bit per row (row i: bit i - 1) and a table of each mask's lowest set bit: a few
    passes over small integers instead of a masked assignment per row."""
    F = len(zk)
    if F - 1 > 16:
        first = np.zeros(zk.shape[1], dtype=np.intp)
        for i in reversed(range(1, F)):
            first[zk[i] == z] = i
        return first
    width = 8 if F - 1 <= 8 else 16
    dtype = np.uint8 if width == 8 else np.uint16
    mask = np.zeros(zk.shape[1], dtype=dtype)
    for i in range(1, F):
        mask |= (zk[i] == z).astype(dtype) << dtype(i - 1)
    return _FIRST_SET_BIT[width].take(mask)


def _median_flat(flat: list[np.ndarray], min_valid: int) -> np.ndarray:
    """The per-row median of the (N, 3) float32 arrays ``flat`` (one per frame)."""
    out, n = _median_and_counts(flat)
    if n is not None:
        out[n < max(1, min_valid)] = np.nan
    return out


def _median_and_counts(flat: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
    """``_median_flat`` before the rows with too few returns are set NaN, and how many
    returns each row has (None for one frame: its rows without a return are NaN already)."""
    F, N = len(flat), flat[0].shape[0]
    valid = np.stack([return_mask(p) for p in flat])  # (F, N)
    if F == 1:
        out = flat[0].copy()
        out[~valid[0]] = np.nan
        return out, None
    zk = np.where(valid, np.stack([p[:, 2] for p in flat]), np.float32(np.inf))  # none last
    s = _transposition_sort(zk) if F <= _NETWORK_MAX_FRAMES else np.sort(zk, axis=0)
    n = valid.sum(axis=0)
    cols = np.arange(N)
    z_lo = s[np.clip((n - 1) // 2, 0, F - 1), cols]
    z_hi = s[np.clip(n // 2, 0, F - 1), cols]
    # the point of the frame holding the median depth; the mean of the middle two for an even count
    i_lo, i_hi = _first_equal(zk, z_lo), _first_equal(zk, z_hi)
    every = np.concatenate(flat)  # (F*N, 3)
    out = np.take(every, i_lo * N + cols, axis=0)
    even = np.flatnonzero(i_hi != i_lo)
    out[even] = 0.5 * (out[even] + np.take(every, i_hi[even] * N + even, axis=0))
    return out, n


def median_voxel(
    frames: Sequence[np.ndarray], voxel_m: float, min_valid: int = 1
) -> np.ndarray:
    """Median point per voxel of size ``voxel_m`` over all frames' finite points, ``(M, 3)``.

    A voxel is kept when it holds points of at least ``min_valid`` different frames.
    """
    clouds = [finite_points(f) for f in frames]
    if len(clouds) == 1:
        return clouds[0]
    pts = np.concatenate(clouds)
    src = np.concatenate([np.full(len(c), i, dtype=np.int32) for i, c in enumerate(clouds)])
    if pts.shape[0] == 0:
        return pts
    keys = np.floor(pts / voxel_m).astype(np.int64)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.ravel()
    n_groups = int(group.max()) + 1
    counts = np.bincount(group, minlength=n_groups)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = np.empty((n_groups, 3))
    for axis in range(3):
        order = np.lexsort((pts[:, axis], group))
        vals = pts[order, axis]
        lo = starts + (counts - 1) // 2
        hi = starts + counts // 2
        out[:, axis] = 0.5 * (vals[lo] + vals[hi])
    frames_per_voxel = np.zeros(n_groups, dtype=np.int64)
    pairs = np.unique(group.astype(np.int64) * len(clouds) + src)
    np.add.at(frames_per_voxel, pairs // len(clouds), 1)
    return out[frames_per_voxel >= min(max(1, min_valid), len(clouds))]


def combine_frames(
    frames: Sequence[np.ndarray], min_valid: int = 3, voxel_m: float = 0.002
) -> np.ndarray:
    """Combine frames of one capture: per-pixel median when organized and of one shape, else per
    voxel. ``min_valid`` is capped at the number of frames. Returns an organized or ``(N, 3)``
    array in the frames' own coordinates."""
    return combine_frames_counted(frames, min_valid, voxel_m)[0]


def combine_frames_counted(
    frames: Sequence[np.ndarray], min_valid: int = 3, voxel_m: float = 0.002
) -> tuple[np.ndarray, np.ndarray | None]:
    """``combine_frames`` and, where the frames are combined per pixel, ``returns_per_pixel``
    of them (None per voxel), counted on the way."""
    if not frames:
        raise InputError("no frames given")
    need = min(max(1, int(min_valid)), len(frames))
    shapes = {np.shape(f) for f in frames}
    if all(is_organized(np.asarray(f)) for f in frames):
        if len(shapes) > 1:  # one capture is one camera: another resolution is a mix-up
            listed = ", ".join(f"{w}x{h}" for h, w, _ in sorted(shapes))
            raise InputError(f"the frames of one capture must have one image size; got {listed} "
                             "(frames from different cameras or captures?)")
        median, returns = median_and_returns(frames, need)
        if not all(np.asarray(f).dtype == np.float32 for f in frames):
            # counted on the float32 copies the median reads; a float64 frame's own returns
            # can differ (a coordinate below float32's range reads 0 there)
            returns = returns_per_pixel(frames)
        return median, returns
    if len(frames) > 1:
        log.info("frames are unorganized or differ in shape %s: median per voxel", sorted(shapes))
    return median_voxel(frames, voxel_m, need), None


def returns_per_pixel(frames: Sequence[np.ndarray]) -> np.ndarray:
    """How many of the organized frames (one shape) have a return at each pixel: (H * W,)
    integers in the flattened frame's order."""
    counts = np.zeros(int(np.prod(np.shape(frames[0])[:2])), dtype=np.intp)
    for f in frames:
        counts += return_mask(np.asarray(f).reshape(-1, 3))
    return counts


def consistent_mean(frames: Sequence[np.ndarray], median: np.ndarray,
                    max_deviation_m: float, pixels: np.ndarray | None = None,
                    return_counts: bool = False):
    """Per-pixel mean of the frames whose depth lies within ``max_deviation_m`` of ``median``.

    ``frames``: organized (H, W, 3) frames of one shape; ``median``: their combined frame (NaN
    where a pixel is not used, e.g. after the jump-edge filter), camera coordinates, metres.
    Returns (K, 3) points for the flat pixel indices ``pixels`` (default: every pixel) where
    ``median`` is finite. With symmetric noise along the rays the mean keeps about 1.4 times
    the information of the median of five frames; the deviation limit leaves out the flying
    pixels and outliers of single frames (a pixel with no frame inside it keeps its median).
    With ``return_counts`` also how many frames each mean averages ((K,) integers, at least 1:
    the variance of a point along its ray is a single frame's divided by it).
    """
    med = np.asarray(median, dtype=np.float32).reshape(-1, 3)
    idx = np.arange(len(med)) if pixels is None else np.asarray(pixels, dtype=np.intp)
    idx = idx[np.isfinite(med[idx]).all(axis=1)]
    z_med = med[idx, 2]
    total = np.zeros((len(idx), 3), dtype=np.float32)
    count = np.zeros(len(idx), dtype=np.float32)
    for f in frames:
        p = np.asarray(f, dtype=np.float32).reshape(-1, 3)[idx]
        with np.errstate(invalid="ignore"):
            ok = np.abs(p[:, 2] - z_med) <= max_deviation_m  # False for NaN
        total += np.where(ok[:, None], p, np.float32(0.0))
        count += ok
    out = med[idx].copy()
    have = count > 0
    out[have] = total[have] / count[have, None]
    if return_counts:
        return out, np.maximum(count, 1).astype(np.intp)
    return out


#: (row, column) steps to the 4-neighbours, in the order ``nearest_neighbours`` returns them.
NEIGHBOUR_OFFSETS = ((-1, 0), (1, 0), (0, -1), (0, 1))


def nearest_neighbours(frames: Sequence[np.ndarray], pixels: np.ndarray) -> np.ndarray:
    """(K, 4, 3): for each flat pixel index of organized frames (H, W, 3; camera coordinates,
    metres), its 4-neighbours (up, down, left, right) as the frame point nearest the camera
    among the frames that have a return there; NaN where none has one (or off the image).

    The nearest return stands for what lies beside the pixel: a neighbour that is itself mixed
    toward a surface behind (a flying pixel) in some frames keeps its own range in another.
    """
    H, W = np.shape(frames[0])[:2]
    idx = np.asarray(pixels, dtype=np.intp)
    rows, cols = np.divmod(idx, W)
    flat = [np.asarray(f, dtype=np.float32).reshape(-1, 3) for f in frames]
    depth = [f[:, 2] for f in flat]  # along one ray the nearest return has the least z
    out = np.full((len(idx), 4, 3), np.nan, dtype=np.float32)
    for j, (dy, dx) in enumerate(NEIGHBOUR_OFFSETS):
        rr, cc = rows + dy, cols + dx
        inside = np.flatnonzero((rr >= 0) & (rr < H) & (cc >= 0) & (cc < W))
        nb = rr[inside] * W + cc[inside]
        z = np.stack([d[nb] for d in depth])  # (frames, k)
        with np.errstate(invalid="ignore"):
            z[~(z > 0)] = np.inf  # NaN (no return) and the all-zero point: none
        best = np.argmin(z, axis=0)
        best[~np.isfinite(z.min(axis=0))] = -1
        for f, pts in enumerate(flat):
            sel = np.flatnonzero(best == f)
            out[inside[sel], j] = pts[nb[sel]]
    return out


def neighbour_rays(shape: tuple[int, int], pixels: np.ndarray, fx: float, fy: float,
                   cx: float, cy: float) -> np.ndarray:
    """(K, 4, 3): the unit rays (camera coordinates) of the 4-neighbours of each flat pixel
    index of an H x W image (``shape``), in the order of ``nearest_neighbours``; NaN off the
    image. Pinhole intrinsics in pixels."""
    H, W = shape
    rows, cols = np.divmod(np.asarray(pixels, dtype=np.intp), W)
    out = np.full((len(rows), 4, 3), np.nan)
    for j, (dy, dx) in enumerate(NEIGHBOUR_OFFSETS):
        rr, cc = rows + dy, cols + dx
        inside = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
        d = np.stack([(cc - cx) / fx, (rr - cy) / fy, np.ones(len(rr))], axis=1)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        out[inside, j] = d[inside]
    return out


def estimate_intrinsics(
    frame: np.ndarray, max_residual_px: float = 0.5, step: int = 7
) -> tuple[float, float, float, float] | None:
    """(fx, fy, cx, cy) of an organized frame in camera coordinates, fitted to u = fx x/z + cx
    on every ``step``-th pixel.

    Returns None for an unorganized frame, too few returns, or a poor fit (e.g. the frame is not
    in camera coordinates).
    """
    if not is_organized(frame):
        return None
    H, W = frame.shape[:2]
    flat = np.asarray(frame).reshape(-1, 3)
    every = np.arange(0, len(flat), step)  # a sparse pixel subset is plenty for four numbers
    sub = flat[every].astype(np.float64)
    ok = return_mask(sub) & (sub[:, 2] > 0)
    if np.count_nonzero(ok) < 100:
        return None
    pick = every[ok]
    v, u = np.divmod(pick, W)
    sel = sub[ok]
    out = []
    for pix, ratio in ((u, sel[:, 0] / sel[:, 2]), (v, sel[:, 1] / sel[:, 2])):
        A = np.stack([ratio, np.ones_like(ratio)], axis=1)
        sol, *_ = np.linalg.lstsq(A, pix.astype(np.float64), rcond=None)
        resid = pix - A @ sol
        rms = float(np.sqrt(np.mean(resid**2)))
        if not np.isfinite(sol).all() or sol[0] <= 0 or rms > max_residual_px:
            return None
        out.append(sol)
    (fx, cx), (fy, cy) = out
    log.debug("estimated intrinsics %dx%d fx=%.1f fy=%.1f cx=%.1f cy=%.1f", W, H, fx, fy, cx, cy)
    return float(fx), float(fy), float(cx), float(cy)

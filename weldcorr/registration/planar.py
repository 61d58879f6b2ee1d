"""Planar search: the part slid and turned on its table, found by trying every (yaw, x, y).

A part that lies on its table can only slide in x, y and turn about the vertical; its height,
roll and pitch are those of the nominal placement. So the three remaining degrees of freedom
can be searched exhaustively, which RANSAC on FPFH matches of a few planar faces and a handful of
yaw starts cannot promise. Both clouds go onto one occupancy grid (cells of ``cell_m``; the
scene's cells grown by one in each direction, so a point within about a cell counts): for each
yaw of the model (about the vertical through its centroid, in ``yaw_step_deg`` steps over
±``yaw_range_deg``), the number of its occupied cells that land on scene cells, for every shift
of whole cells, is one cross-correlation of the grid's horizontal layers (FFT; the scene's
transforms are computed once). The best shifts and yaws, a few centimetres or degrees apart, are
the starts the local ICP refines. Base frame, metres; the vertical is the table's normal
(``up``, base z by default): for another one both clouds are turned so that it becomes z, and
the starts are turned back.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy import ndimage

from weldcorr.registration.geometry import rotation_from_vector, rotation_onto_z

log = logging.getLogger(__name__)

#: Two starts closer than this in translation (m) and in yaw (deg) are one: the local ICP
#: captures either from the other.
MIN_SEPARATION_M = 0.03
MIN_SEPARATION_DEG = 10.0
#: Best shifts kept per yaw before the starts are picked across yaws.
PEAKS_PER_YAW = 50
#: Largest horizontal grid searched (cells): 4 x 4 m at 1 cm; a ±150 mm ROI is about 80 x 80.
MAX_LAYER_CELLS = 160_000


def _cells(pts: np.ndarray, lo: np.ndarray, cell_m: float) -> np.ndarray:
    return np.floor((pts - lo) / cell_m).astype(np.int64)


def _yaw(angle_rad: float) -> np.ndarray:
    """Rotation about base z."""
    return rotation_from_vector(np.array([0.0, 0.0, angle_rad]))


def planar_starts(model_pts: np.ndarray, scene_pts: np.ndarray, count: int = 4,
                  yaw_range_deg: float = 45.0, yaw_step_deg: float = 5.0,
                  cell_m: float = 0.01, up=(0.0, 0.0, 1.0)) -> list[np.ndarray]:
    """Up to ``count`` corrections (4x4, base frame) that turn the model (points at the nominal
    placement, metres) about the vertical ``up`` (the table's normal, base frame) through its
    centroid and slide it along the table, best first by the number of model cells they put on
    scene cells. Empty for an empty cloud."""
    P = np.asarray(model_pts, dtype=np.float64)
    Q = np.asarray(scene_pts, dtype=np.float64)
    if len(P) == 0 or len(Q) == 0 or count < 1:
        return []
    turn = np.eye(4)  # for base z the identity, which leaves every coordinate as it is
    turn[:3, :3] = R = rotation_onto_z(up)
    return [turn.T @ T @ turn
            for T in _starts_z(P @ R.T, Q @ R.T, count, yaw_range_deg, yaw_step_deg, cell_m)]


def _starts_z(P: np.ndarray, Q: np.ndarray, count: int, yaw_range_deg: float,
              yaw_step_deg: float, cell_m: float) -> list[np.ndarray]:
    """``planar_starts`` for a table whose normal is z."""
    centre = P.mean(axis=0)
    reach = float(np.max(np.linalg.norm(P[:, :2] - centre[:2], axis=1))) + 2 * cell_m
    # one grid for both: the scene's box, in z also the model's (its height does not change)
    lo = np.minimum(Q.min(axis=0), P.min(axis=0)) - 2 * cell_m
    hi = np.maximum(Q.max(axis=0), P.max(axis=0)) + 2 * cell_m
    nx, ny, nz = (np.ceil((hi - lo) / cell_m).astype(int) + 1).tolist()
    if nx * ny > MAX_LAYER_CELLS:
        log.warning("planar search skipped: the scene spans %.2f x %.2f m, %d x %d cells of "
                    "%.3f m (at most %d); crop it (filters.roi) or use larger cells", hi[0] - lo[0],
                    hi[1] - lo[1], nx, ny, cell_m, MAX_LAYER_CELLS)
        return []
    occ = np.zeros((nx, ny, nz), dtype=bool)
    qi = _cells(Q, lo, cell_m)
    occ[qi[:, 0], qi[:, 1], qi[:, 2]] = True
    grown = ndimage.binary_dilation(occ)  # one cell in each of the six directions
    m = int(np.ceil(2 * reach / cell_m)) + 1  # the model's footprint fits in m x m cells
    size = (nx + m, ny + m)  # no wrap-around for any shift that overlaps the grid
    pz = _cells(P, lo, cell_m)[:, 2]
    z0, z1 = int(pz.min()), int(pz.max()) + 1
    layers = slice(max(z0 - 1, 0), min(z1 + 1, nz))  # the model's height (yaw keeps it)
    nz = layers.stop - layers.start
    scene_f = np.fft.rfft2(grown[:, :, layers].astype(np.float32), s=size, axes=(0, 1))
    lo = lo.copy()
    lo[2] += layers.start * cell_m  # z cells now count from the first kept layer
    rel = P - centre
    origin = centre[:2] - reach  # the footprint's corner, base xy, before the shift
    corner = np.floor((origin - lo[:2]) / cell_m).astype(int)
    peaks = []
    turns = int(np.floor(yaw_range_deg / yaw_step_deg + 1e-9))
    for yaw in np.radians(np.arange(-turns, turns + 1) * yaw_step_deg):  # 0 always among them
        moved = rel @ _yaw(yaw).T + centre
        cells = np.unique(_cells(moved, lo, cell_m), axis=0)
        cells[:, :2] -= corner  # footprint coordinates, 0..m-1
        cells = cells[(cells[:, 2] >= 0) & (cells[:, 2] < nz)
                      & (cells[:, :2] >= 0).all(axis=1) & (cells[:, :2] < m).all(axis=1)]
        foot = np.zeros((m, m, nz), dtype=np.float32)
        foot[cells[:, 0], cells[:, 1], cells[:, 2]] = 1.0
        # score[a, b] = sum over cells of grown[corner + (i, j) + (a, b), k] foot[i, j, k]
        corr = np.fft.irfft2((scene_f * np.conj(np.fft.rfft2(foot, s=size, axes=(0, 1))))
                             .sum(axis=2), s=size)
        # shifts a (cells) from -(m - 1) to nx - 1, stored modulo the size
        k = min(PEAKS_PER_YAW, corr.size)
        top = np.argpartition(corr.ravel(), -k)[-k:]
        for flat in top:
            a, b = np.unravel_index(flat, size)
            a = a - size[0] if a >= nx else a
            b = b - size[1] if b >= ny else b
            shift = (np.array([a, b]) - corner) * cell_m  # in base xy
            peaks.append((float(corr.flat[flat]), float(yaw), shift))
    peaks.sort(key=lambda p: -p[0])
    picked: list[tuple[float, float, np.ndarray]] = []
    for score, yaw, shift in peaks:
        if all(abs(yaw - y) > np.radians(MIN_SEPARATION_DEG)
               or np.linalg.norm(shift - s) > MIN_SEPARATION_M for _, y, s in picked):
            picked.append((score, yaw, shift))
        if len(picked) == count:
            break
    out = []
    for _, yaw, shift in picked:
        T = np.eye(4)
        T[:3, :3] = _yaw(yaw)
        T[:3, 3] = centre - T[:3, :3] @ centre
        T[:2, 3] += shift
        out.append(T)
    log.debug("planar search: %d model points, grid %dx%dx%d, starts %s", len(P), nx, ny, nz,
              [(round(s), round(np.degrees(y), 1), np.round(t * 1e3).tolist())
               for s, y, t in picked])
    return out

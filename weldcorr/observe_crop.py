"""The image crop of ``observe``: where in the image the per-pixel stages run.

``crop_plan`` projects the region of interest into the image (``weldcorr.filters.image_crop``)
and decides, from the frames combined on a sparse set of pixels only, what the whole frame
decides for those stages (the intrinsics, the jump-edge test's ray angles), so that the crop
gives the same points as the whole image. ``in_base``: a frame's points in the region, base
frame, with their pixels.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from weldcorr import frames as fr
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.filters.edges import ray_angle_pairs, ray_angles
from weldcorr.filters.image_crop import ImageCrop, box_crop
from weldcorr.filters.roi import box_mask, camera_box
from weldcorr.part_model import intrinsics_for

log = logging.getLogger("weldcorr.observe")


def in_base(frame: np.ndarray, box, T_bc: np.ndarray | None,
            candidates: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Finite points of a frame (camera coordinates with ``T_bc``, else base) in the base
    frame, inside the ROI ``box`` (lo, hi; base frame) when one is given, and their indices
    in the flattened frame; only among the flat indices ``candidates`` when given."""
    pts = np.asarray(frame).reshape(-1, 3)
    pre = box is not None and T_bc is not None  # cheap pre-crop before the transform
    if candidates is None:  # every pixel: no copy of the whole frame for the pre-crop
        idx = (np.flatnonzero(box_mask(pts, *camera_box(*box, T_bc))) if pre
               else np.arange(len(pts)))
    else:
        idx = np.asarray(candidates, dtype=np.intp)
        if pre:
            idx = idx[box_mask(pts[idx], *camera_box(*box, T_bc))]
    sub = pts[idx]  # one gather of the candidates
    ok = fr.return_mask(sub)  # NaN / inf / the all-zero point: no return
    if not ok.all():  # the camera box has already dropped most pixels without a return
        sub, idx = sub[ok], idx[ok]
    if T_bc is None:
        out = sub.astype(np.float64)
        if box is not None:
            inside = box_mask(out, *box)
            out, idx = out[inside], idx[inside]
        return out, idx
    cols = _base_columns(T_bc, sub)
    if box is None:
        return np.stack(cols, axis=1), idx
    inside = np.ones(len(idx), dtype=bool)  # box_mask, on the contiguous columns
    for k, col in enumerate(cols):
        inside &= (col >= box[0][k]) & (col <= box[1][k])
    return np.stack([col[inside] for col in cols], axis=1), idx[inside]


def _base_columns(T: np.ndarray, pts: np.ndarray) -> list[np.ndarray]:
    """``rigid.transform_points(T, pts)`` as three contiguous float64 columns: the same
    arithmetic in the same order (so the same bits), without the strided (N, 3) passes."""
    x, y, z = (np.ascontiguousarray(pts[:, i]) for i in range(3))
    tmp = np.empty(len(pts), dtype=np.float64)
    cols = []
    for i in range(3):  # ((x T0 + y T1) + z T2) + T3, each product in float64
        col = np.multiply(x, T[i, 0], dtype=np.float64)
        col += np.multiply(y, T[i, 1], out=tmp, dtype=np.float64)
        col += np.multiply(z, T[i, 2], out=tmp, dtype=np.float64)
        col += T[i, 3]
        cols.append(col)
    return cols


@dataclass(frozen=True)
class CropPlan:
    """Where the per-pixel stages run (``crop`` of the image), with what the whole frame
    decides for them: the intrinsics and the jump-edge test's median ray angles (of the median
    and of the sparse frame)."""

    crop: ImageCrop
    intrinsics: object
    angles: dict[tuple[int, int], float]
    sparse_angles: dict[tuple[int, int], float] | None


#: every this many pixels of the whole image the crop plan combines the frames (the pixels
#: ``weldcorr.frames.estimate_intrinsics`` reads)
_SAMPLE_STEP = 7
#: a crop of more than this share of the image is not worth its plan: the whole image is used
_WORTH_SHARE = 0.6


def rough_intrinsics(frame: np.ndarray, cfg: PipelineConfig):
    """Intrinsics of an organized frame fitted to every 61st pixel (the configured ones where
    that fails): enough to place the crop, not the ones the pipeline uses."""
    from cad.camera import Intrinsics

    H, W = np.shape(frame)[:2]
    est = fr.estimate_intrinsics(np.asarray(frame), step=61) if cfg.model.camera.from_frames \
        else None
    if est is None:
        return intrinsics_for(cfg.model.camera, None)
    return Intrinsics(W, H, *est)


def _pad_px(cfg: PipelineConfig) -> int:
    """The crop's pad: the configured one and what the jump-edge test reads beside a pixel."""
    e = cfg.filters.edges
    return cfg.filters.roi.image_pad_px + (e.dilation + 1 if e.enabled else 0)


def processed_shape(shape: tuple[int, int], T_bc, box, cfg: PipelineConfig,
                    rough) -> tuple[int, int]:
    """(rows, columns) of the area of an image of ``shape`` (rows, columns) the per-pixel
    stages will process: the image crop's rectangle, placed with rough intrinsics (``rough``:
    ``rough_intrinsics`` of a capture, or the configured camera's before one), where it
    applies (as ``crop_plan`` decides), else the whole image."""
    H, W = int(shape[0]), int(shape[1])
    if not cfg.filters.roi.image_crop or T_bc is None or box is None:
        return H, W
    crop = box_crop(*box, T_bc, rough, (H, W), _pad_px(cfg))
    return (H, W) if crop is None or crop.share > _WORTH_SHARE else crop.shape


def crop_plan(frames, T_bc, box, cfg: PipelineConfig, need: int,
              with_sparse: bool) -> CropPlan | None:
    """The image crop the per-pixel stages can run on without changing their result, from
    the frames combined on a sparse set of pixels only; None: the whole image (the box does
    not project, unorganized frames, no calibration or ROI, or a point of the box found
    outside the crop)."""
    roi = cfg.filters.roi
    if not roi.image_crop or T_bc is None or box is None:
        return None
    shape = fr.organized_shape(frames)
    if shape is None:
        return None
    H, W = shape
    e = cfg.filters.edges
    pad = _pad_px(cfg)
    # where the box lies in the image, with intrinsics fitted to a few pixels of the first
    # frame (cheap; the crop is placed again below with the frames' own)
    crop = box_crop(*box, T_bc, rough_intrinsics(frames[0], cfg), (H, W), pad)
    if crop is None or crop.share > _WORTH_SHARE:
        return None
    sample = np.arange(0, H * W, _SAMPLE_STEP)
    pairs = ray_angle_pairs((H, W), e.connectivity) if e.enabled else {}
    keys = list(pairs)
    idx = np.concatenate([sample] + [np.concatenate(pairs[k]) for k in keys])
    sparse_wanted = with_sparse and e.enabled
    med, *sparse_med = fr.medians_at(frames, idx, (need, cfg.frames.ray_min_frames)
                                     if sparse_wanted else (need,))
    canvas = np.full((H * W, 3), np.nan, dtype=np.float32)  # the median at the sample pixels
    canvas[sample] = med[:len(sample)]
    intrinsics = intrinsics_for(cfg.model.camera, canvas.reshape(H, W, 3))
    del canvas
    crop = box_crop(*box, T_bc, intrinsics, (H, W), pad)  # with the frames' intrinsics
    if crop is None or crop.share > _WORTH_SHARE:
        return None
    pts, inside = in_base(med[:len(sample)], box, T_bc)
    if len(inside) and not crop.contains(sample[inside]).all():
        log.warning("image crop: a point of the region lies outside its projection (do the "
                    "intrinsics fit the frames?); the whole image is used")
        return None

    def angles(values: np.ndarray) -> dict[tuple[int, int], float]:
        out, at = {}, len(sample)
        for k in keys:
            n = len(pairs[k][0])
            out[k] = (values[at:at + n], values[at + n:at + 2 * n])
            at += 2 * n
        return ray_angles(out)

    sparse_angles = None
    if sparse_wanted:
        sparse_angles = angles(sparse_med[0])
    log.debug("image crop rows %d:%d, columns %d:%d (%.1f %% of the image)", crop.r0,
              crop.r1, crop.c0, crop.c1, 100 * crop.share)
    return CropPlan(crop, intrinsics, angles(med), sparse_angles)

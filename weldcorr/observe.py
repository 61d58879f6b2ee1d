"""``observe``: the frames of one capture -> the ``Observation`` the registration fits.

The median of the frames, jump edges removed, into the base frame, the region of interest,
the camera's sensor model measured there (``weldcorr.sensor``), the support plane, then
(for the ray refinement) the measured points on their pixels' rays,
and the scene filters: voxel grid, outliers, MLS, clusters. Every stage is timed. The per-pixel
stages run on the region's rectangle of the image where that saves work
(``weldcorr.observe_crop``), on every k-th row and column of it where it holds more than the
pixel budget (the intrinsics, the frame and the sensor model then those of that grid), and the
registration gets at most the point budgets (``weldcorr.observe_budget``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from weldcorr import frames as fr
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.filters.clusters import keep_touching_clusters
from weldcorr.filters.edges import remove_jump_edges
from weldcorr.filters.image_crop import ImageCrop
from weldcorr.filters.mls import mls_smooth
from weldcorr.filters.outliers import remove_statistical_outliers
from weldcorr.filters.plane import Plane, find_support_plane, plane_mask
from weldcorr.filters.roi import roi_bounds
from weldcorr.filters.voxel import voxel_downsample
from weldcorr.observation import Observation, RayPoints
from weldcorr.observe_budget import pixel_grid, pixel_stride, within_budget
from weldcorr.observe_crop import CropPlan, crop_plan, in_base
from weldcorr.part_model import intrinsics_for
from weldcorr.rigid import transform_points
from weldcorr.sensor import SensorModel, central_window, measure

log = logging.getLogger(__name__)

Progress = Callable[[str], None]


class StageTimer:
    """Wall time of each named stage (ms), and the stage names as they start (``progress``)."""

    def __init__(self, progress: Progress | None = None) -> None:
        self.ms: dict[str, float] = {}
        self.progress = progress
        self.start = time.perf_counter()

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        if self.progress is not None:
            self.progress(name)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.ms[name] = (time.perf_counter() - t0) * 1e3

    def total(self) -> dict[str, float]:
        """The stages' times with ``total``, the time since the timer started."""
        self.ms["total"] = (time.perf_counter() - self.start) * 1e3
        return self.ms


@dataclass(frozen=True, eq=False)
class PartRegion:
    """Where the camera should find the part: its nominal bounding box (``lo``, ``hi``; base
    frame, metres), its vertices (for where it meets its table) and whether it has a mesh (the
    ray refinement needs a surface to cast the rays on)."""

    lo: np.ndarray
    hi: np.ndarray
    vertices: np.ndarray
    has_mesh: bool

    @classmethod
    def of(cls, part) -> PartRegion:
        lo, hi = part.bounds()
        return cls(lo, hi, part.vertices, part.mesh is not None)

    def bottom(self, normal) -> np.ndarray:
        """Where the nominal placement meets a table whose normal (base frame) is ``normal``:
        the centre of the bounding box moved down to the lowest vertex. Metres."""
        u = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
        centre = (self.lo + self.hi) / 2
        return centre + u * float(np.min((self.vertices - centre) @ u))


@dataclass
class _Combined:
    """The frames combined into one (``median``), and for the ray step the frame that also
    keeps the pixels with fewer returns (``sparse``; those pixels' flat indices ``few``)."""

    median: np.ndarray
    sparse: np.ndarray | None = None
    few: np.ndarray | None = None


def _wants_rays(frames: Sequence[np.ndarray], T_bc, region: PartRegion,
                cfg: PipelineConfig) -> bool:
    """Whether the ray refinement fits the mean of the frames on each pixel's ray: organized
    frames with a calibration and a mesh (more information than the median; one frame too:
    a voxel's mean lies off a curved face or a crease, by more than a precise camera's noise)."""
    return (cfg.frames.measured == "mean" and T_bc is not None and len(frames) >= 1
            and cfg.registration.rays.enabled and region.has_mesh
            and all(fr.is_organized(np.asarray(f)) for f in frames))


def _combine(frames, cfg: PipelineConfig, with_sparse: bool, need: int) -> _Combined:
    """Several frames -> one, per pixel (organized) or per voxel; with ``with_sparse`` also the
    pixels with ``frames.ray_min_frames`` to ``need - 1`` returns, for the ray step only."""
    fc = cfg.frames
    combined, returns = fr.combine_frames_counted(frames, fc.ray_min_frames if with_sparse
                                                  else need, fc.voxel_m)
    if not with_sparse:
        return _Combined(combined)
    few = np.flatnonzero((fr.returns_per_pixel(frames) if returns is None else returns) < need)
    median = np.array(combined, copy=True)
    median.reshape(-1, 3)[few] = np.nan
    return _Combined(median, combined, few)


def _edges(c: _Combined, cfg: PipelineConfig, plan: CropPlan | None = None) -> _Combined:
    """Jump edges removed from the median (and the sparse frame, judged with its neighbours
    of fewer returns too); on a crop with the whole frame's ray angles (``plan``)."""
    e = cfg.filters.edges
    args = (e.abs_m, e.rel, e.veil_angle_deg, e.connectivity, e.dilation, e.min_support)
    median, n_edge = remove_jump_edges(c.median, *args,
                                       None if plan is None else plan.angles)
    sparse = c.sparse
    if sparse is not None:
        sparse, _ = remove_jump_edges(sparse, *args,
                                      None if plan is None else plan.sparse_angles)
    log.debug("edges: %d jump-edge pixels removed", n_edge)
    return _Combined(median, sparse, c.few)


def _support_plane(pts: np.ndarray, region: PartRegion, cfg: PipelineConfig) -> Plane | None:
    pc = cfg.filters.plane
    return find_support_plane(
        pts, pc, reference_point=None if pc.normal is None else region.bottom(pc.normal),
        part_point=(region.lo + region.hi) / 2)


def _ray_points(frames, c: _Combined, pixels, box, plane, T_bc, intrinsics,
                cfg: PipelineConfig, crop: ImageCrop | None = None) -> tuple[RayPoints, float]:
    """The mean of the frames consistent with each pixel's median (and how many frames each
    averages), the pixels' 4-neighbours and their rays, base frame; within the point budget,
    on a pixel stride (and the points' spacing in pixels: ``observe_budget.pixel_stride``)."""
    parts = [(c.median, pixels)]
    if c.sparse is not None:  # in the ROI and off the table, like the others
        extra_pts, extra = in_base(c.sparse, box, T_bc, c.few)
        extra = extra[plane_mask(extra_pts, plane, cfg.filters.plane.distance_m)]
        parts.append((c.sparse, extra))
    parts, stride = pixel_stride(parts, np.shape(frames[0])[1], crop,
                                  cfg.filters.budget.ray_points)
    n_dense = len(parts[0][1])
    means = [fr.consistent_mean(frames, f, cfg.frames.consistency_m, px, return_counts=True)
             for f, px in parts]
    measured = transform_points(T_bc, np.concatenate([m for m, _ in means]))
    returns = np.concatenate([n for _, n in means])
    ray_pixels = np.concatenate([px for _, px in parts])
    neighbours = neighbour_dirs = None
    if cfg.registration.rays.step_m > 0:  # what lies beside each: depth steps
        nb = fr.nearest_neighbours(frames, ray_pixels)  # (pixels, 4, 3); 0 pixels possible
        neighbours = transform_points(T_bc, nb.reshape(-1, 3)).reshape(nb.shape)
        K = intrinsics  # their pixel rays: the part, where the fit puts it, says
        # where each ends (a neighbour may have no return, or a jittered one)
        cx, cy = (K.cx, K.cy) if crop is None else crop.principal_point(K.cx, K.cy)
        nd = fr.neighbour_rays(np.shape(frames[0])[:2], ray_pixels, K.fx, K.fy, cx, cy)
        neighbour_dirs = nd @ T_bc[:3, :3].T
    log.debug("ray refinement: %d measured points, %d with fewer returns than the median "
              "needs", len(measured), len(measured) - n_dense)
    return RayPoints(measured, returns, neighbours, neighbour_dirs), stride


def _filtered(pts: np.ndarray, region: PartRegion, cfg: PipelineConfig,
              timer: StageTimer) -> tuple[np.ndarray, np.ndarray, float]:
    """The scene filters after the plane: (filtered points, the points before MLS, the voxel
    of the grid they were put on: metres, 0 for none)."""
    flt = cfg.filters
    voxel_m = 0.0
    raw = pts
    if flt.voxel.enabled:
        with timer.stage("voxel"):
            pts = voxel_downsample(pts, flt.voxel.size_m)
        voxel_m = flt.voxel.size_m
    if flt.budget.scene_points and len(pts) > flt.budget.scene_points:
        with timer.stage("budget"):
            pts, voxel_m = within_budget(raw, pts, voxel_m, flt.budget.scene_points)
    if flt.outliers.enabled:
        with timer.stage("outliers"):
            pts = remove_statistical_outliers(pts, flt.outliers.nb_neighbors,
                                              flt.outliers.std_ratio)
    unsmoothed = pts
    if flt.mls.enabled and len(pts):
        with timer.stage("mls"):
            m = flt.mls
            pts, _ = mls_smooth(pts, m.radius_m, m.order, m.max_neighbors, m.min_neighbors)
    if flt.clusters.enabled and len(pts):
        with timer.stage("clusters"):
            c = flt.clusters
            pts = keep_touching_clusters(pts, region.lo - c.touch_margin_m,
                                         region.hi + c.touch_margin_m, c.eps_m, c.min_points,
                                         c.min_cluster_points)
    return pts, unsmoothed, voxel_m


def _sensor(frames, median: np.ndarray, pixels: np.ndarray,
            cfg: PipelineConfig) -> SensorModel | None:
    """The sensor model measured on the frames' pixels in the part's region (``pixels``: flat
    indices into the organized ``median``, edges removed), cropped to their bounding box."""
    if not all(np.shape(f) == np.shape(median) for f in frames):
        return None
    h, w = np.shape(median)[:2]
    rows, cols = np.unravel_index(pixels, (h, w))
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    usable = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    usable[rows - r0, cols - c0] = True
    usable &= np.isfinite(np.asarray(median)[r0:r1, c0:c1, 2])
    rs, cs = central_window(usable, cfg.sensor.max_pixels)  # only those pixels copied
    Z = np.stack([np.asarray(f)[r0:r1, c0:c1, 2][rs, cs] for f in frames]).astype(np.float64)
    model = measure(Z, usable[rs, cs], cfg.sensor, windowed=True)
    if model is not None:
        log.info("sensor: noise %.3f mm, correlation %.2f px, static share %s, inflation "
                 "%.2f (%d pixels)", model.noise_m * 1e3, model.correlation_px,
                 "-" if model.static_share is None else f"{model.static_share:.2f}",
                 model.inflation, model.pixels)
    return model


def _voxel_spacing_px(points: np.ndarray, T_bc: np.ndarray, intrinsics, voxel_m: float
                      ) -> float:
    """How many pixels apart the points of a voxel grid of ``voxel_m`` lie: the fit weighs
    voxels, not pixels, where no per-pixel ray points were kept."""
    if not len(points) or intrinsics is None:
        return 1.0
    z = float(np.median((points - T_bc[:3, 3]) @ T_bc[:3, 2]))  # depth along the optical axis
    footprint = z / max(float(intrinsics.fx), 1e-9)
    return max(voxel_m / footprint, 1.0) if footprint > 0 else 1.0


def _up(plane: Plane | None, normal) -> np.ndarray:
    """The table's normal (base frame, unit) the global search turns the part about: the
    support plane's where one was found, else the configured one, else base z."""
    u = np.asarray(plane.normal if plane is not None else normal if normal is not None
                   else (0.0, 0.0, 1.0), dtype=np.float64)
    return u / np.linalg.norm(u)


def observe(frames: Sequence[np.ndarray], T_base_camera: np.ndarray | None, region: PartRegion,
            cfg: PipelineConfig, timer: StageTimer | None = None) -> Observation:
    """The ``Observation`` of one capture: ``frames`` organized (H, W, 3) or (N, 3), camera
    coordinates (metres) with ``T_base_camera``, else already in the base frame."""
    timer = timer or StageTimer()
    flt = cfg.filters
    T_bc = None if T_base_camera is None else np.asarray(T_base_camera, dtype=np.float64)
    rays_wanted = _wants_rays(frames, T_bc, region, cfg)
    need = min(cfg.frames.min_valid_frames, len(frames))
    with_sparse = rays_wanted and cfg.frames.ray_min_frames < need
    box = (roi_bounds(np.stack([region.lo, region.hi]), flt.roi.margin_m) if flt.roi.enabled
           else None)
    n_input = int(np.prod(np.shape(frames[0])[:-1])) if len(frames) else 0
    t0 = time.perf_counter()  # within the pixel budget: every k-th row and column
    decimated = pixel_grid(frames, T_bc, box, cfg)
    if decimated is not None:  # from here on a camera of the grid's pixels
        grid, cfg = decimated
        frames = grid.frames(frames)
        timer.ms["decimate"] = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()  # the part's region in the image: the per-pixel stages' area
    plan = crop_plan(frames, T_bc, box, cfg, need, with_sparse)
    if plan is not None:  # a stage only where it crops (placing it takes a few ms)
        timer.ms["crop"] = (time.perf_counter() - t0) * 1e3
    crop = None if plan is None else plan.crop
    if crop is not None:
        frames = crop.frames(frames)
    with timer.stage("median"):
        c = _combine(frames, cfg, with_sparse, need)
    if flt.edges.enabled and T_bc is not None and np.ndim(c.median) == 3:  # camera coords
        with timer.stage("edges"):
            c = _edges(c, cfg, plan)
    intrinsics = (plan.intrinsics if plan is not None else
                  intrinsics_for(cfg.model.camera, c.median if T_bc is not None else None))
    with timer.stage("to_base"):  # camera -> base frame, cropped early to the part's box
        pts, pixels = in_base(c.median, box, T_bc)
    sensor = SensorModel.prior(cfg.sensor)
    if cfg.sensor.measure and T_bc is not None and np.ndim(c.median) == 3 and len(pixels):
        with timer.stage("sensor"):
            sensor = _sensor(frames, c.median, pixels, cfg) or sensor
    plane = None
    if flt.plane.enabled and len(pts):  # the table under the part
        with timer.stage("plane"):
            plane = _support_plane(pts, region, cfg)
            above = plane_mask(pts, plane, flt.plane.distance_m)
            pts, pixels = pts[above], pixels[above]
    rays, stride = None, 1.0
    if rays_wanted:
        with timer.stage("mean"):
            rays, stride = _ray_points(frames, c, pixels, box, plane, T_bc, intrinsics, cfg,
                                       crop)
    pts, unsmoothed, voxel_m = _filtered(pts, region, cfg, timer)
    if sensor is not None and rays is not None and stride > 1:  # the rays k pixels apart
        sensor = sensor.for_spacing(stride)
    if sensor is not None and rays is None and voxel_m > 0 and T_bc is not None:
        sensor = sensor.for_voxels(_voxel_spacing_px(unsmoothed, T_bc, intrinsics, voxel_m))
    log.info("scene: %d pixels/points in, %d after filtering", n_input, len(pts))
    return Observation(pts, viewpoint=None if T_bc is None else T_bc[:3, 3],
                       up=_up(plane, flt.plane.normal),
                       rays=rays if rays is not None else RayPoints(unsmoothed), plane=plane,
                       frame=c.median if crop is None else crop.paste(c.median),
                       T_base_camera=T_bc, intrinsics=intrinsics,
                       sensor=sensor)

"""The information one camera's pixels carry about a part's pose, before anything is mounted.

The part at its pose is ray-cast without noise, only over the part's box as the image shows
it (every ``stride``-th pixel of it, each standing for ``stride``² pixels, so a 5 MP camera
costs what a small one does). Each pixel that sees the part measures its distance from the
surface with the camera's depth noise ``sigma_m(z, incidence)`` (the preset's noise curve,
scaled by a measured model's noise), times ``cos(incidence)`` along the normal. The frames it
returns in average the part of the variance that changes from frame to frame; the static share
does not average, and beyond ``floor_from_frames`` frames the fit counts the variance that does
not average away (``RaysConfig.frame_floor``), as the pipeline's uncertainty does. A pixel
returns less often at grazing incidence, and a triangulating camera also needs its second
imager and its projector to see the point (their shadows and their own grazing incidence).
The pixel adds ``J^T J / sigma_n^2`` with ``J = [h x n, n]`` (h from the part's centre), and
the inverse of the sum, multiplied by the information inflation of the noise's correlation
(``weldcorr.sensor.inflation_factor``: correlated pixels do not count as independent), is the
predicted covariance of the correction. Where the area the pipeline's per-pixel stages
process (the region of interest's crop, else the whole image) holds more pixels than
``[filters.budget] pixels``, they see every k-th row and column only
(``weldcorr.observe_budget.grid_for``): the pixels cast are those of that grid, a camera with
fx / k, cx / k ..., and the correlation is counted in the grid's pixels. Where the part has
more of those pixels than the ray fit's point budget (``[filters.budget] ray_points``), the fit
keeps one of every kr x kc of them; the information is that of the kept pixels and the
correlation is counted in their spacing, as the pipeline's observation does. Base frame,
metres, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import trimesh

from cad.placement import covariance_of
from weldcorr.plan.inputs import Limits, SensorSpec
from weldcorr.sensor import inflation_factor

#: Rays cast per pose at most (the stride over the part's box grows beyond it).
MAX_RAYS = 60_000
_SHADOW_TOLERANCE_M = 1e-3


@dataclass(frozen=True)
class PixelInformation:
    """What the pixels on the part carry: ``rows``/``cols`` (pixels of the grid the pipeline
    processes, every ``stride``-th; the image's own where ``grid_step`` is 1, else every
    ``grid_step``-th row and column of the image: the pixel budget), ``J`` (n, 6) and
    ``weight`` (n,) per pixel (1/sigma_n^2 times stride^2), the information ``H`` (6x6, twist
    about ``centre_m``), the ``inflation`` of the covariance, and ``in_view``: every vertex of
    the part in the image and in the working range. ``weight`` and ``H`` are those of the
    pixels the fit keeps (``ray_keep``: one of that many)."""

    rows: np.ndarray
    cols: np.ndarray
    J: np.ndarray
    weight: np.ndarray
    H: np.ndarray
    centre_m: np.ndarray
    inflation: float
    stride: int
    in_view: bool
    ray_keep: float = 1.0  # the fit keeps one of this many pixels (its point budget)
    grid_step: int = 1  # the pipeline keeps every this many rows and columns (pixel budget)

    @property
    def pixels(self) -> int:
        """Image pixels on the part that return (the sampled ones times stride^2, times
        grid_step^2)."""
        return int(np.count_nonzero(self.weight > 0)) * (self.stride * self.grid_step)**2

    def covariance(self) -> np.ndarray:
        """The predicted 6x6 covariance: inf in the rows and columns of coordinates that a
        direction the pixels do not hold moves."""
        return covariance_of(self.H) * self.inflation


def part_in_view(vertices_m: np.ndarray, T_base_camera: np.ndarray, intrinsics) -> bool:
    """Every vertex inside the image and within the working range (along its ray)."""
    T = np.asarray(T_base_camera, dtype=float)
    pc = (np.asarray(vertices_m, dtype=float) - T[:3, 3]) @ T[:3, :3]
    _, _, inside = intrinsics.project(pc)
    r = np.linalg.norm(pc, axis=1)
    return bool(inside.all() and ((r >= intrinsics.min_range_m)
                                  & (r <= intrinsics.max_range_m)).all())


def pixel_grid_at(vertices_m: np.ndarray, T_base_camera: np.ndarray, K, filters,
                  sensor: SensorSpec | None = None):
    """The grid (``weldcorr.filters.image_decimate.PixelGrid``) of every k-th row and column
    the pipeline's per-pixel stages run on for a part whose nominal vertices are
    ``vertices_m``, seen with intrinsics ``K`` from ``T_base_camera``, under ``filters`` (its
    region of interest, image crop, ``budget.pixels`` and ``budget.correlation_factor``, with
    ``sensor``'s correlation length as the pipeline's ``[sensor]`` prior; None: no prior):
    ``observe_budget.grid_for``, as ``observe`` decides it for a capture; None: every pixel."""
    from weldcorr.config.pipeline import PipelineConfig
    from weldcorr.filters.roi import roi_bounds
    from weldcorr.observe_budget import grid_for

    box = roi_bounds(vertices_m, filters.roi.margin_m) if filters.roi.enabled else None
    out = grid_for((K.height, K.width), np.asarray(T_base_camera, dtype=float), box,
                   PipelineConfig(filters=filters), K,
                   None if sensor is None else sensor.correlation_px,
                   None if sensor is None else sensor.independent_px)
    return None if out is None else out[0]


def _box(vertices_m: np.ndarray, T: np.ndarray, K) -> tuple[int, int, int, int] | None:
    """(u0, u1, v0, v1): the image box of the part's vertices in front of the camera, clipped."""
    pc = (vertices_m - T[:3, 3]) @ T[:3, :3]
    pc = pc[pc[:, 2] > 1e-3]
    if not len(pc):
        return None
    u = K.fx * pc[:, 0] / pc[:, 2] + K.cx
    v = K.fy * pc[:, 1] / pc[:, 2] + K.cy
    u0, u1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 2, K.width)
    v0, v1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 2, K.height)
    if u0 >= u1 or v0 >= v1:
        return None
    return u0, u1, v0, v1


def _ramp(incidence: np.ndarray, start_deg: float, full_deg: float) -> np.ndarray:
    start, full = math.radians(start_deg), math.radians(full_deg)
    if full <= start:
        return (incidence >= full).astype(float)
    return np.clip((incidence - start) / (full - start), 0.0, 1.0)


def _view_return(scene, T: np.ndarray, offset: tuple[float, float, float], points: np.ndarray,
                 normals: np.ndarray, noise) -> np.ndarray:
    """The chance a second view (imager or projector at ``offset``, camera frame) sees each
    point: 0 in its shadow, less at its own grazing incidence."""
    from cad.raycast import cast

    origin = T[:3, :3] @ np.asarray(offset, dtype=float) + T[:3, 3]
    d = points - origin
    dist = np.linalg.norm(d, axis=1)
    d /= np.maximum(dist, 1e-12)[:, None]
    t, _, _ = cast(scene, origin.astype(np.float32), d.astype(np.float32))
    seen = t >= dist - _SHADOW_TOLERANCE_M
    incidence = np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", normals, d)), 0.0, 1.0))
    return seen * (1.0 - _ramp(incidence, noise.grazing_start_deg, noise.grazing_full_deg))


def returns_per_pixel(scene, T: np.ndarray, points: np.ndarray, normals: np.ndarray,
                      incidence: np.ndarray, noise) -> np.ndarray:
    """The chance (0-1) each pixel seeing the part returns in one frame."""
    p = 1.0 - np.asarray(noise.dropout_probability(incidence), dtype=float)
    if hasattr(noise, "second_view_m"):  # triangulation: both views must see the point
        if noise.second_view_m is not None:
            p = p * _view_return(scene, T, noise.second_view_m, points, normals, noise)
        if noise.projector_m is not None:
            seen = _view_return(scene, T, noise.projector_m, points, normals, noise)
            p = p * (1.0 - noise.projector_shadow_drop * (1.0 - seen))
        p = p * (1.0 - noise.hole_rate)
    return np.clip(p, 0.0, 1.0)


def beside_step(scene, T: np.ndarray, K, rows: np.ndarray, cols: np.ndarray,
                normals: np.ndarray, plane_m: np.ndarray, step_m: float,
                support_z_m: float) -> np.ndarray:
    """Which pixels (``rows``, ``cols``; their hits' ``normals`` and the distances
    ``plane_m`` of the camera from their tangent planes, camera at ``T``) lie beside a depth
    step, as the ray fit judges them (``weldcorr.registration.rays.beside_step``): a
    4-neighbour pixel whose ray meets the part farther than the pixel's own plane, continued
    along it, by more than ``step_m``. A neighbour that misses the part sees the horizontal
    plane the part rests on (``support_z_m``, its lowest point), or nothing."""
    from cad.raycast import cast

    step = np.zeros(len(rows), dtype=bool)
    o = T[:3, 3]
    for du, dv in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        d = K.pixel_rays((cols + du).astype(float), (rows + dv).astype(float)) @ T[:3, :3].T
        t, _, _ = cast(scene, o.astype(np.float32), d.astype(np.float32))
        t = np.asarray(t, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            floor = np.where(d[:, 2] < 0, (support_z_m - o[2]) / d[:, 2], np.inf)
            t = np.where(np.isfinite(t), t, floor)
            beyond = t - plane_m / np.abs(np.einsum("ij,ij->i", normals, d))
        step |= ~(beyond <= step_m)  # NaN and inf too
    return step


def pixel_information(mesh: trimesh.Trimesh, C: np.ndarray, T_base_camera: np.ndarray,
                      preset, sensor: SensorSpec, frames: int, limits: Limits,
                      max_rays: int = MAX_RAYS) -> PixelInformation:
    """The information of the pixels of ``preset`` at ``T_base_camera`` about ``mesh`` (base
    frame, metres, nominal placement) moved by ``C`` (4x4): cast against the nominal mesh
    from the camera moved by ``C``^-1, which is the same geometry (one cached ray-casting
    scene for every pose)."""
    from cad.raycast import cast, raycasting_scene

    K, noise = preset.intrinsics, preset.noise
    C = np.asarray(C, dtype=float)
    T = np.asarray(T_base_camera, dtype=float)
    T_local = np.linalg.solve(C, T)  # the camera in the nominal part's frame
    V0 = np.asarray(mesh.vertices, dtype=float)
    V = V0 @ C[:3, :3].T + C[:3, 3]
    centre = V.mean(axis=0)
    in_view = part_in_view(V, T, K)
    # the pipeline's prior is a measured model (camera-check's): a preset's figures are none
    grid = pixel_grid_at(V0, T, K, limits.filters,
                         sensor if sensor.source == "measured" else None)
    k = 1 if grid is None else grid.step
    if grid is not None:  # the grid's pixels: a camera of their own, the correlation in them
        K = grid.intrinsics(K)
        sensor = replace(sensor, correlation_px=sensor.correlation_px / k,
                         independent_px=sensor.independent_px / k)
    empty = np.zeros(0)
    box = _box(V0, T_local, K)
    if box is None:
        return PixelInformation(empty.astype(int), empty.astype(int), np.zeros((0, 6)), empty,
                                np.zeros((6, 6)), centre, 1.0, 1, in_view, grid_step=k)
    u0, u1, v0, v1 = box
    stride = max(1, math.ceil(math.sqrt((u1 - u0) * (v1 - v0) / max_rays)))
    vv, uu = np.mgrid[v0:v1:stride, u0:u1:stride]
    rows, cols = vv.ravel(), uu.ravel()
    rays_cam = K.pixel_rays(cols.astype(float), rows.astype(float))
    dirs = rays_cam @ T_local[:3, :3].T
    scene = raycasting_scene([mesh])
    t, normals, _ = cast(scene, T_local[:3, 3].astype(np.float32), dirs.astype(np.float32))
    t = t.astype(float)
    hit = np.isfinite(t) & (t >= K.min_range_m) & (t <= K.max_range_m)
    n = normals[hit].astype(float)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    d, th = dirs[hit], t[hit]
    cos = np.abs(np.einsum("ij,ij->i", n, d))
    keep = cos > math.cos(math.radians(limits.max_incidence_deg))
    idx = np.flatnonzero(hit)[keep]
    n, d, th, cos = n[keep], d[keep], th[keep], cos[keep]
    if limits.step_m > 0 and len(idx):  # the ray fit leaves these pixels out
        flat = ~beside_step(scene, T_local, K, rows[idx], cols[idx], n, th * cos,
                            limits.step_m, float(V0[:, 2].min()))
        idx, n, d, th, cos = idx[flat], n[flat], d[flat], th[flat], cos[flat]
    incidence = np.arccos(np.clip(cos, 0.0, 1.0))
    z = th * rays_cam[idx, 2]  # depth along the optical axis
    points_local = T_local[:3, 3] + th[:, None] * d
    p_return = returns_per_pixel(scene, T_local, points_local, n, incidence, noise)
    # a pixel joins the fit when it returns in at least one frame; then it averages the
    # frames it returned in (their expected number, given one)
    seen = 1.0 - (1.0 - p_return) ** frames
    returns = frames * p_return / np.maximum(seen, 1e-12)
    s = sensor.static_share
    per_frame = (np.asarray(noise.sigma_m(z, incidence), dtype=float) * sensor.noise_scale
                 * cos) ** 2
    mean_var = per_frame * (s + (1.0 - s) / np.maximum(returns, 1.0))
    grow = np.maximum(1.0, 1.0 + limits.frame_floor * (returns - limits.floor_from_frames))
    var = mean_var * grow
    weight = np.where(seen > 1e-6, seen * stride**2 / np.maximum(var, 1e-18), 0.0)
    # back to the base frame: the part's pose C moves points and normals
    points = points_local @ C[:3, :3].T + C[:3, 3]
    n_base = n @ C[:3, :3].T
    J = np.hstack([np.cross(points - centre, n_base), n_base])
    H = J.T @ (J * weight[:, None])
    # the ray fit weighs single pixels (one frame too), on a stride beyond its point budget
    kept = ray_stride(int(np.count_nonzero(weight > 0)) * stride**2, limits.ray_budget)
    spacing = math.sqrt(kept)
    inflation = inflation_factor(sensor.correlation_px / spacing,
                                 sensor.independent_px / spacing)
    return PixelInformation(rows[idx], cols[idx], J, weight / kept, H / kept, centre,
                            inflation, stride, in_view, kept, k)


def ray_stride(pixels: int, budget: int) -> float:
    """How many pixels the ray fit keeps one of (kr x kc: every kc-th pixel of every kr-th
    row, the finest of 1 x 2, 2 x 2, 2 x 3, 3 x 3, ... that leaves at most ``budget``; 1 for
    no budget or few enough pixels), as the pipeline's observation strides them."""
    if budget <= 0 or pixels <= budget:
        return 1.0
    from weldcorr.observe_budget import strides

    return float(next(kr * kc for kr, kc in strides() if kr * kc * budget >= pixels))

"""Final refinement along the camera's rays: each measured point against the surface its ray meets.

A depth camera measures range along each pixel's ray; its noise lies along that ray and grows
steeply at grazing incidence (about 10 mm at 80 deg on a Kinect v2). Pairing a point with its
*closest* surface point (``surface.py``) then biases the fit: at grazing incidence the noise
moves a point mostly along the face, and whether its closest point stays inside the face or
falls on an edge, or on the next face of a concave corner, depends on the sign of its error. On
the simulated scenes the paired points lay 0.3-1.5 mm outside faces seen at 65-85 deg, while
pairing each point with the point where its own ray meets the surface leaves them unbiased
(within 0.05 mm up to 80 deg).

So here each scene point q, measured at range rho along the ray from ``viewpoint``, is paired
with the hit h of that ray on the mesh at the current pose, and the residual is its distance
from the tangent plane there, ``n . (h - q) = (rho - t_hit) cos(incidence)``. Its derivative
follows the hit as the surface moves (``[h x n, n]``). Each residual is weighted by the spread
of the residuals at its incidence (a robust spread per incidence band, measured from the data at
every iteration; from 74 deg on at least what a time-of-flight camera's growth law makes of
the bands below), then a Tukey kernel drops clutter in front of or behind the part. A point
that averages n frames (``returns``) counts n times a single frame: its residual is scaled by
sqrt(n) before the spread and the kernel (faces seen at grazing incidence return light in only
some frames; their pixels still carry information, as the bound in ``cad.placement`` counts
it). Points
beside a depth step (``beside_step``, when the caller passes what the camera saw beside each,
and with those neighbours' pixel rays where the part puts their ends) are left out: their
returns may mix in the far side. The step is Gauss-Newton on the pairs of
the current pose, re-paired at every pose, with the guards of the closest-point refinement
(clamped steps; a direction weak both per unit weight and per pair is frozen:
``_without_weak_in_both``). The information it reports for the uncertainty
(``information_along_rays``) leaves out every direction weak per unit weight, so that a
direction this step did not fit is never reported as held by these points.
"""

from __future__ import annotations

import logging

import numpy as np

from weldcorr.config.registration import Kernel, RaysConfig, SolverConfig
from weldcorr.observation import RayPoints
from weldcorr.registration import kernels
from weldcorr.registration.geometry import (
    cross_rows,
    radius_of_gyration,
    translation,
    twist_to_matrix,
)
from weldcorr.registration.surface import MeshSurface, clamped_step, held_projector, without_weak
from weldcorr.sensor import SensorModel

log = logging.getLogger(__name__)

#: Incidence band edges (deg) for the noise spread (see ``band_spread`` for sparse bands).
BAND_EDGES_DEG = (0.0, 45.0, 60.0, 68.0, 74.0, 78.0, 82.0, 86.0, 90.0)
MIN_BAND_POINTS = 30
#: Above this incidence (deg) the noise along the normal grows with incidence: no band starting
#: above it gets a spread below the band beneath it, however many points it has. (Below it the
#: normal noise of a time-of-flight camera can fall: range noise times cos; on the simulated
#: Kinect v2 it is lowest at 65-75 deg.)
GROWING_FROM_DEG = 74.0
MIN_SPARSE_POINTS = 5
#: How fast a time-of-flight camera's noise along the normal grows at grazing incidence:
#: range noise ``1 + K theta^2 / (pi/2 - theta)^2`` (in units of its value at normal
#: incidence) times ``cos(theta)``, the form Fankhauser et al. (2015) measured for the Kinect
#: v2, with K its ratio of the angular term to the rest at 0.8-0.9 m (0.06). At 0.7 m, the
#: default camera's distance, the simulated camera's ratio is 0.045: the floor then lies a
#: little above its noise, on the safe side (a larger predicted uncertainty).
GRAZING_GROWTH_K = 0.06
#: No band's spread below this share of the lowest-incidence band's (with ``MIN_BAND_POINTS``):
#: a band whose residuals are near zero because the pose error moves its faces along
#: themselves (clean or very precise data, millimetres off) would otherwise outweigh the
#: others, and the direction only they hold would look weak and be frozen. Below any camera's
#: ratio of the noise along the normal at an incidence to that at normal incidence (a ToF
#: camera's is at least about 0.6 by ``GRAZING_GROWTH_K``'s law; a triangulating camera's
#: grows), so measured spreads are used as they are.
MIN_SPREAD_SHARE = 0.25
#: Tukey scale in units of the band's spread (the usual 95 % efficiency constant).
TUKEY_SIGMAS = 4.685


def _hits(surface: MeshSurface, origin: np.ndarray, dirs: np.ndarray, T: np.ndarray):
    """Range along each unit ray (base frame) to the mesh moved by T, the hit points and the
    face normals (base frame); inf where the ray misses."""
    R, t = T[:3, :3], T[:3, 3]
    o_nom = R.T @ (origin - t)
    d_nom = dirs @ R
    t_hit, n_nom = surface.cast(o_nom, d_nom)
    return t_hit, n_nom @ R.T


def band_spread(r: np.ndarray, incidence_deg: np.ndarray, floor: float) -> np.ndarray:
    """Robust spread (1.4826 x median |r|, at least ``floor`` and ``MIN_SPREAD_SHARE`` of the
    lowest-incidence band's) of residuals per incidence band, for each residual.

    A band never gets less than the band below it (noise grows with incidence; points that
    look precise would otherwise be trusted too much): it takes the larger of its own spread
    (from ``MIN_SPARSE_POINTS`` on) and the lower band's, unless it holds ``MIN_BAND_POINTS``
    residuals and starts at or below ``GROWING_FROM_DEG``. Above that, a band is not trusted
    whatever its count: points paired with a face at grazing incidence that the fit has just
    moved onto them can look precise (with ``frames.ray_min_frames`` 1, on a ±150 mm tframe 32
    points at 82-86 deg showed 0.42 mm where the camera's noise is 1.5 mm, and their weight put
    the part 0.45 mm off with 0.07 mm predicted). Nor does it get less than the camera's growth
    law makes of the bands below (``_at_least_grazing_growth``).
    """
    edges = np.asarray(BAND_EDGES_DEG)
    band = np.clip(np.searchsorted(edges, incidence_deg, side="right") - 1, 0, len(edges) - 2)
    own = np.full(len(edges) - 1, np.nan)
    count = np.bincount(band, minlength=len(own))
    for b in np.flatnonzero(count >= MIN_SPARSE_POINTS):
        own[b] = max(1.4826 * float(np.median(np.abs(r[band == b]))), floor)
    if np.isnan(own).all():
        own[:] = max(1.4826 * float(np.median(np.abs(r))), floor) if len(r) else floor
    ref = np.flatnonzero((count >= MIN_BAND_POINTS) & np.isfinite(own))
    if len(ref):
        own = np.fmax(own, MIN_SPREAD_SHARE * own[ref[0]])
    sig = own.copy()
    for b in range(len(sig)):
        trusted = count[b] >= MIN_BAND_POINTS and edges[b] <= GROWING_FROM_DEG
        if trusted and not np.isnan(own[b]):
            continue
        below = sig[b - 1] if b > 0 else np.nan
        sig[b] = np.nanmax([own[b], below]) if not (np.isnan(own[b]) and np.isnan(below)) \
            else np.nan
    for b in reversed(range(len(sig) - 1)):  # no band below with data: take the one above
        if np.isnan(sig[b]):
            sig[b] = sig[b + 1]
    return _at_least_grazing_growth(sig, count, edges)[band]


def _grazing_growth(theta_deg: np.ndarray) -> np.ndarray:
    """Relative noise along the normal at incidence ``theta_deg`` (``GRAZING_GROWTH_K``)."""
    t = np.radians(np.minimum(theta_deg, 89.5))
    return (1.0 + GRAZING_GROWTH_K * t**2 / (np.pi / 2 - t) ** 2) * np.cos(t)


def _at_least_grazing_growth(sig: np.ndarray, count: np.ndarray,
                             edges: np.ndarray) -> np.ndarray:
    """Spreads per band, each band from ``GROWING_FROM_DEG`` on at least what the camera's
    growth law (``_grazing_growth``, band middles) makes of the highest band below it that
    holds ``MIN_BAND_POINTS``. The residuals of a face seen at grazing incidence say too little
    of its noise: those the jump-edge filter and the frames' consistency window let through
    are the ones that lay near their neighbours, and a face the fit has just moved onto them
    fits them well. On a tframe whose position across its web only the web's sides at 82-86 deg
    hold, the residuals there show 0.7-0.9 mm where the law gives 1.9 mm: without the floor
    the predicted uncertainty is then far too small."""
    mid = (edges[:-1] + edges[1:]) / 2
    ref = [b for b in range(len(sig)) if edges[b + 1] <= GROWING_FROM_DEG
           and count[b] >= MIN_BAND_POINTS and np.isfinite(sig[b])]
    if not ref:
        return sig
    r = ref[-1]
    floor = sig[r] * _grazing_growth(mid) / _grazing_growth(mid[r])
    grazing = edges[:-1] >= GROWING_FROM_DEG
    return np.where(grazing, np.fmax(sig, floor), sig)


def beside_step(neighbours: np.ndarray, origin: np.ndarray, hits: np.ndarray,
                normals: np.ndarray, step_m: float,
                predicted: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Which points lie beside a depth step: a neighbour farther than the point's own surface
    (the plane through its ray's hit ``hits`` with ``normals``), continued along the
    neighbour's ray from ``origin``, by more than ``step_m``. ``neighbours`` (N, k, 3) (NaN =
    none), everything in one frame, metres. ``predicted`` (optional): (rays (N, k, 3) unit,
    NaN = off the image; ranges (N, k), inf = a miss) of the neighbours' pixels to the part
    where the fit has put it; a neighbour is then also farther where its ray meets the part
    beyond the step, or misses the part without a return of its own.

    A time-of-flight pixel there can mix the far side into its return by any share: a small
    share keeps it on its own surface for every filter, yet moves it away from the camera,
    always the same way. One face seen at grazing incidence has far neighbours too, but on its
    own plane, so nothing is flagged there. The measured neighbour alone misses two cases the
    part's shape shows: a neighbour that returned nothing in any frame (a face beside it seen
    too obliquely), and one whose ray, jittered by a fraction of a pixel, met the near side in
    one frame (the nearest return stands for the neighbour).
    """
    plane = np.einsum("ij,ij->i", normals, hits - origin)  # n . (h - o)

    def excess(d_nb: np.ndarray, r_nb: np.ndarray) -> np.ndarray:
        """How far beyond the point's plane each neighbour lies along its ray (-inf: none)."""
        along = np.einsum("ij,ikj->ik", normals, d_nb)  # n . d_nb
        t_plane = plane[:, None] / along  # where the neighbour's ray meets the plane
        return np.where(t_plane > 0, r_nb - t_plane, -np.inf)  # -inf for NaN too

    with np.errstate(invalid="ignore", divide="ignore"):
        d_nb = neighbours - origin
        r_nb = np.linalg.norm(d_nb, axis=2)
        step = np.any(excess(d_nb / r_nb[..., None], r_nb) > step_m, axis=1)
        if predicted is not None:
            rays_nb, t_nb = predicted
            unseen = ~np.isfinite(r_nb) & np.isfinite(rays_nb).all(axis=2)
            beyond = excess(rays_nb, t_nb) > step_m  # inf range (a miss): beyond
            step |= np.any(np.where(np.isfinite(t_nb), beyond, unseen & beyond), axis=1)
        return step


class _Rays:
    """The measured points near the part as rays from the camera, and their pairing with the
    mesh at a pose (``pairs``)."""

    def __init__(self, surface: MeshSurface, points: RayPoints, viewpoint: np.ndarray,
                 T: np.ndarray, cfg: RaysConfig, kernel: Kernel):
        self.surface, self.cfg, self.kernel = surface, cfg, kernel
        self.o = np.asarray(viewpoint, dtype=float)
        scene_pts = points.points
        near = surface.near_mask(scene_pts, T, 2.0 * cfg.max_distance_m)
        Q = scene_pts[near]
        self.scale = np.ones(len(Q))  # sqrt(frames averaged): residual -> one frame's units
        if points.returns is not None:
            self.scale = np.sqrt(points.returns[near])
        self.NB = self.ND = None
        if points.neighbours is not None and cfg.step_m > 0:
            self.NB = points.neighbours[near]
            if points.neighbour_rays is not None:
                self.ND = points.neighbour_rays[near]
        d = Q - self.o
        self.rho = np.linalg.norm(d, axis=1)
        self.dirs = d / np.maximum(self.rho, 1e-12)[:, None]
        self.centre = surface.centre
        self.max_cos = np.cos(np.radians(cfg.max_incidence_deg))
        self.stepped: np.ndarray | None = None  # beside a depth step, judged at the first pose
        #: (J^T J, count) of the last ``normal_equations``' pairs with weight, unweighted
        self.kernel_information: tuple[np.ndarray, float] | None = None

    def __len__(self) -> int:
        return len(self.rho)

    def pairs(self, T: np.ndarray):
        """Pairs at pose T (base frame): indices, hit points (relative to ``centre``), normals,
        residuals n . (h - q) (> 0 when q lies behind), incidence (deg)."""
        o, dirs, rho, cfg = self.o, self.dirs, self.rho, self.cfg
        t_hit, n = _hits(self.surface, o, dirs, T)
        cos = -np.einsum("ij,ij->i", n, dirs)
        ok = np.isfinite(t_hit) & (cos > self.max_cos)
        ok &= np.abs(t_hit - rho) * np.maximum(cos, 1e-6) < cfg.max_distance_m
        if self.NB is not None:
            if self.stepped is None:  # judged once (the steps after it are < 1 mm)
                self.stepped = np.zeros(len(ok), dtype=bool)
                cand = np.flatnonzero(ok)
                hit = o + t_hit[cand, None] * dirs[cand]
                self.stepped[cand] = beside_step(self.NB[cand], o, hit, n[cand], cfg.step_m,
                                                 self._predicted(cand, T))
            ok &= ~self.stepped
        idx = np.flatnonzero(ok)
        h = o + t_hit[idx, None] * dirs[idx] - self.centre
        r = (rho[idx] - t_hit[idx]) * cos[idx]
        inc = np.degrees(np.arccos(np.clip(cos[idx], 0.0, 1.0)))
        return idx, h, n[idx], r, inc

    def _predicted(self, cand: np.ndarray, T: np.ndarray):
        """(rays, ranges to the mesh at T) of the candidates' neighbours' pixels, for
        ``beside_step``; None without ``neighbour_rays``."""
        if self.ND is None:
            return None
        rays = self.ND[cand]
        ranges = np.full(rays.shape[:2], np.inf)
        ask = np.isfinite(rays).all(axis=2)
        if ask.any():
            ranges[ask] = _hits(self.surface, self.o, rays[ask], T)[0]
        return rays, ranges

    def normal_equations(self, T: np.ndarray, with_floor: bool = False):
        """(H, g, h, weights, M) of the weighted pairs at pose T: each residual, in one frame's
        units (times sqrt(returns)), divided by its incidence band's spread, Tukey on top;
        None with fewer than 20 pairs. ``M`` (``with_floor``, else None) is that of the
        covariance ``H^-1 M H^-1`` when each point's variance, for n returns, is
        ``sigma^2 / n * max(1, 1 + frame_floor * (n - floor_from_frames))``; None too
        where no point's exceeds sigma^2 / n (the covariance is then H^-1, exactly)."""
        idx, h, n, r, inc = self.pairs(T)
        if len(idx) < 20:
            return None
        s = self.scale[idx]
        sig = band_spread(r * s, inc, self.cfg.min_sigma_m)
        w = kernels.weights(self.kernel, r * s / sig, TUKEY_SIGMAS) * (s / sig) ** 2
        J = np.hstack([cross_rows(h, n), n])  # d r / d(omega, v) as the hit follows the surface
        Jw = J * w[:, None]
        M = None
        if with_floor:
            cfg = self.cfg
            grow = np.maximum(1.0, 1.0 + cfg.frame_floor * (s**2 - cfg.floor_from_frames))
            if (grow > 1.0).any():
                M = J.T @ (Jw * grow[:, None])
        self.kernel_information = J.T @ (J * (w > 0)[:, None]), float(np.count_nonzero(w))
        return J.T @ Jw, Jw.T @ r, h, w, M


#: With a sensor model, the spread floor is at most this share of its measured noise (one
#: frame, one pixel): the configured floor (0.1 mm) lies above a structured-light camera's
#: 0.03-0.1 mm and would make its weights and predicted uncertainty pessimistic.
SENSOR_FLOOR_SHARE = 0.1


def with_sensor(cfg: RaysConfig, sensor: SensorModel | None) -> RaysConfig:
    """``cfg`` for a capture whose sensor model is ``sensor``: the spread floor
    (``min_sigma_m``) at most ``SENSOR_FLOOR_SHARE`` of its noise (unchanged without one, or
    where the noise is not measured)."""
    if sensor is None or not sensor.noise_m > 0:
        return cfg
    floor = min(cfg.min_sigma_m, SENSOR_FLOOR_SHARE * sensor.noise_m)
    return cfg if floor == cfg.min_sigma_m else cfg.model_copy(update={"min_sigma_m": floor})


def _ray_points(points: RayPoints | np.ndarray) -> RayPoints:
    return points if isinstance(points, RayPoints) else RayPoints(points)


def information_along_rays(surface: MeshSurface, points: RayPoints | np.ndarray,
                           viewpoint: np.ndarray, T: np.ndarray, cfg: RaysConfig,
                           solver: SolverConfig | None = None) -> np.ndarray | None:
    """The information matrix (6x6, twist about ``surface.centre``: rotation rad, translation
    m, base frame) the measured points carry about the pose T, weighted as the ray refinement
    weighs them (returns / spread^2 of their incidence band, Tukey). Its inverse is the
    covariance of the correction (``weldcorr.registration.uncertainty``). With ``returns``,
    points averaging more than ``cfg.floor_from_frames`` frames count with the variance
    that does not average away (``cfg.frame_floor``): the fit is not changed, only what it
    says of itself. A direction held
    with less than ``cfg.min_information``, or by fewer than ``cfg.min_held_pairs`` pairs'
    worth, gets none: the ray refinement leaves it
    where the earlier steps put it, so these points say nothing of its error (the matrix is
    then singular, and the uncertainty infinite). None with too few pairs."""
    points, solver = _ray_points(points), solver or SolverConfig()
    rays = _Rays(surface, points, viewpoint, T, cfg, solver.kernel)
    if len(rays) < 20:
        return None
    eq = rays.normal_equations(np.asarray(T, dtype=float),
                               cfg.frame_floor > 0 and points.returns is not None)
    if eq is None or np.count_nonzero(eq[3]) < 6:
        return None
    H, _, h, w, M = eq
    proj = held_projector(H, h, float(w.sum()), cfg.min_information, cfg.min_held_pairs,
                          float(np.count_nonzero(w)))
    if M is not None:  # the covariance H^-1 M H^-1 as an information matrix: H M^-1 H
        H = H @ np.linalg.solve(M, H)
        H = 0.5 * (H + H.T)
    return proj.T @ H @ proj


def refine_along_rays(
    surface: MeshSurface,
    points: RayPoints | np.ndarray,
    viewpoint: np.ndarray,
    T_init: np.ndarray,
    cfg: RaysConfig,
    solver: SolverConfig | None = None,
) -> tuple[np.ndarray, int, bool]:
    """Refine the correction T (4x4, base frame) by fitting each measured point to the surface
    its camera ray meets (the camera centre ``viewpoint``, base frame, metres).

    ``points`` are the points as measured (each on its pixel's ray: before smoothing; a plain
    (N, 3) array or ``RayPoints`` with their returns, neighbours and neighbours' rays): points
    beside a depth step of more than ``cfg.step_m`` (``beside_step``) are left out of the fit,
    and each point weighs as many frames as it averages. ``solver``: the shared solver settings
    (the robust kernel, convergence thresholds).
    The points near the part, and those beside a step, are chosen at the pose a round of
    Gauss-Newton steps starts from. A second round starts where the first ended, its points
    chosen anew there: chosen at a start a fraction of a millimetre off, the depth steps can
    hold the optimum off the true pose by about as much, and chosen anew at the pose the first
    round reached they no longer do. A fit still moving at the end of the first round
    (``cfg.iterations``) settles in the second the same way.
    Returns (T, iterations of both rounds, converged: whether the second round settled); T is
    unchanged with too few pairs.
    """
    T = np.asarray(T_init, dtype=float)
    points, solver = _ray_points(points), solver or SolverConfig()
    rays = _Rays(surface, points, viewpoint, T, cfg, solver.kernel)
    if len(rays) < 20:
        return T, 0, False
    T, it, converged, moving = _iterate(rays, T, cfg, solver)
    again = _Rays(surface, points, viewpoint, T, cfg, solver.kernel)
    if len(again) >= 20:  # once more from there, the points chosen anew
        if moving:
            log.debug("ray refinement: not settled after %d iterations, once more", it)
        T, more, converged, _ = _iterate(again, T, cfg, solver)
        it += more
    return T, it, converged


def _without_weak_in_both(H: np.ndarray, g: np.ndarray, P: np.ndarray, weight: float,
                          counted: tuple[np.ndarray, float] | None, min_information: float,
                          min_pairs: float = 0.0, n_pairs: float | None = None):
    """``surface.without_weak`` for the ray step: a direction gets no step only where it is weak
    both per unit weight (``H`` / ``weight``) and per pair (``counted``: J^T J of the pairs
    with weight, and their count).

    Per unit weight alone, a direction that a few faces hold at the pose the step starts from
    looks weaker the farther off that pose is along it: rays beside those faces meet them where
    the part is not, their band's spread grows with the pose error (1.3-1.6 mm on the 66-78
    deg plate ends of a bracket seen by a 0.1 mm structured-light camera 0.33 mm off along
    them), their weight falls by its square and the direction stays where the ICP put it.
    Counted per pair, 279 of 16,526 pairs hold it there (a handful of points still does not):
    the step moves along it and the band's spread falls to the camera's. What the step reports
    for the uncertainty (``information_along_rays``) is still judged per unit weight.
    Both tests also need ``min_pairs`` pairs' worth (``n_pairs``: the pairs with weight), as
    the uncertainty does."""
    if counted is None:
        return without_weak(H, g, P, weight, min_information, min_pairs, n_pairs)
    rg = max(radius_of_gyration(P), 1e-6)
    D = np.diag([1.0 / rg] * 3 + [1.0] * 3)
    D_inv = np.diag([rg] * 3 + [1.0] * 3)
    either = sum(D_inv @ held_projector(M, P, n, min_information, min_pairs, k) @ D
                 for M, n, k in ((H, weight, n_pairs), (*counted, counted[1])))
    lam, U = np.linalg.eigh(0.5 * (either + either.T))
    held = U[:, lam > 1e-6]
    proj = D @ held @ held.T @ D_inv
    weak = np.eye(6) - proj
    return proj.T @ H @ proj + weak.T @ weak * float(np.trace(H)), proj.T @ g


def _iterate(rays: _Rays, T: np.ndarray, cfg: RaysConfig, solver: SolverConfig):
    """Gauss-Newton steps of the ray fit from T (base frame) on ``rays``: (T, iterations,
    converged, moving), ``moving`` when ``cfg.iterations`` ran out before the steps
    settled."""
    S, S_inv = translation(-rays.centre), translation(rays.centre)
    Tc = S @ T @ S_inv
    it, converged = 0, False
    for it in range(1, cfg.iterations + 1):
        eq = rays.normal_equations(S_inv @ Tc @ S)
        if eq is None:
            return S_inv @ Tc @ S, it, False, False
        H, g, h, w, _ = eq
        used = int(np.count_nonzero(w))
        if used < 6:
            return S_inv @ Tc @ S, it, False, False
        if it == 1 and log.isEnabledFor(logging.DEBUG):
            sd = np.sqrt(np.abs(np.diag(np.linalg.pinv(H))))
            log.debug("ray refinement: %d pairs; standard error rot %s deg, trans %s mm", used,
                      np.round(np.degrees(sd[:3]), 4), np.round(sd[3:] * 1e3, 4))
        # normalized by the total weight (not the count): with weights 1/sigma^2 the
        # eigenvalues are then mean squared normal components, as in the surface step
        H, g = _without_weak_in_both(H, g, h, float(w.sum()), rays.kernel_information,
                                     cfg.min_information, cfg.min_held_pairs, float(used))
        # Gauss-Newton on the pairs of this pose, re-paired at the next: a cost test across
        # poses would compare different pairings (rays that change faces at edges jump).
        delta = clamped_step(-np.linalg.solve(H + 1e-9 * np.trace(H) * np.eye(6), g))
        Tc = twist_to_matrix(delta) @ Tc
        if (np.linalg.norm(delta[3:]) < solver.translation_epsilon_m
                and np.linalg.norm(delta[:3]) < solver.rotation_epsilon_rad):
            converged = True
            break
    log.debug("ray refinement: %d scene points near the part, %d iterations%s", len(rays), it,
              "" if converged else " (no convergence)")
    return S_inv @ Tc @ S, it, converged, not converged

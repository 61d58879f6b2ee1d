"""Final refinement against the CAD surface itself: scene points to the moved mesh.

The model samples are drawn as seen at one pose and are sparse, so a model-to-scene fit carries
their sampling and visibility. Here each filtered scene point near the part is paired with its
exact closest point on the mesh (Open3D ``RaycastingScene.compute_closest_points``) and the
robust point-to-plane distance to that triangle is minimized (Levenberg-Marquardt, the same
step as ``native``). Pairs are kept only where the scene point projects onto the inside of a
face (not beyond an edge), the face turns towards the camera at the current pose and is not
seen at grazing incidence, and the scene normal agrees with the face's.
"""

from __future__ import annotations

import logging

import numpy as np

from weldcorr.config.registration import SolverConfig, SurfaceConfig
from weldcorr.registration import kernels
from weldcorr.registration.geometry import radius_of_gyration, translation, twist_to_matrix
from weldcorr.registration.native import _normal_equations, _residuals, scene_normals

log = logging.getLogger(__name__)


class MeshSurface:
    """A triangle mesh (metres, nominal pose, base frame) ready for closest-point queries."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        import open3d as o3d

        V = np.asarray(vertices, dtype=np.float64)
        self.vertices = V  # nominal pose, base frame
        self.centre = V.mean(axis=0)  # queries in a centred frame keep float32 precise
        self._lo, self._hi = V.min(axis=0), V.max(axis=0)  # the box around the mesh
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor((V - self.centre).astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(np.asarray(faces, dtype=np.int32))
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(mesh)

    @classmethod
    def of(cls, mesh) -> MeshSurface:
        """From a ``MeshSurface``, a trimesh-like object (``.vertices``, ``.faces``) or a
        (vertices, faces) pair."""
        if isinstance(mesh, MeshSurface):
            return mesh
        if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
            return cls(mesh.vertices, mesh.faces)
        vertices, faces = mesh
        return cls(vertices, faces)

    def closest(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface points and their face normals (unit), for (N, 3) nominal-frame pts."""
        import open3d as o3d

        q = o3d.core.Tensor((pts - self.centre).astype(np.float32))
        ans = self._scene.compute_closest_points(q)
        c = ans["points"].numpy().astype(np.float64) + self.centre
        n = ans["primitive_normals"].numpy().astype(np.float64)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        return c, n

    def near_mask(self, pts: np.ndarray, T: np.ndarray, max_distance_m: float) -> np.ndarray:
        """Which points (N, 3, base frame) lie within ``max_distance_m`` of the mesh moved by T.

        A point outside the mesh's box grown by ``max_distance_m`` (and a margin far above
        the float32 rounding of the closest points) is farther than that: only the others are
        asked for their closest surface point, each answer that point's own, so the mask is
        the one asking every point gives."""
        R, t = T[:3, :3], T[:3, 3]
        q_nom = (pts - t) @ R
        pad = max_distance_m * (1.0 + 1e-6) + 1e-6
        outside = ((q_nom < self._lo - pad) | (q_nom > self._hi + pad)).any(axis=1)
        mask = np.zeros(len(q_nom), dtype=bool)
        ask = np.flatnonzero(~outside)
        if len(ask):
            q = q_nom.take(ask, axis=0)
            c, _ = self.closest(q)
            mask[ask] = np.linalg.norm(q - c, axis=1) < max_distance_m
        return mask

    def near(self, pts: np.ndarray, T: np.ndarray, max_distance_m: float) -> np.ndarray:
        """The points (N, 3, base frame) within ``max_distance_m`` of the mesh moved by T."""
        return pts[self.near_mask(pts, T, max_distance_m)]

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Range along unit rays from one ``origin`` (nominal frame) to the mesh (inf on a
        miss) and the hit faces' unit normals."""
        import open3d as o3d

        rays = np.empty((len(dirs), 6), dtype=np.float32)
        rays[:, :3] = origin - self.centre
        rays[:, 3:] = dirs
        ans = self._scene.cast_rays(o3d.core.Tensor(rays))
        n = ans["primitive_normals"].numpy().astype(np.float64)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        return ans["t_hit"].numpy().astype(np.float64), n


def _pairs(surface: MeshSurface, Q, QN, T, cfg: SurfaceConfig, max_angle_deg: float, viewpoint):
    """Mesh points, face normals (nominal frame) and indices of the scene points they pair with."""
    R, t = T[:3, :3], T[:3, 3]
    q_nom = (Q - t) @ R  # the scene seen in the part's nominal frame
    c, n = surface.closest(q_nom)
    d = q_nom - c
    along = np.einsum("ij,ij->i", d, n)
    ok = np.abs(along) < cfg.max_distance_m
    ok &= np.linalg.norm(d - along[:, None] * n, axis=1) < cfg.max_tangential_m
    if viewpoint is not None:  # faces turned to the camera, not grazing
        ray = viewpoint - Q
        nw = n @ R.T
        cos = np.einsum("ij,ij->i", nw, ray) / np.linalg.norm(ray, axis=1)
        ok &= cos > np.cos(np.radians(cfg.max_incidence_deg))
    if QN is not None:
        ok &= np.abs(np.einsum("ij,ij->i", n @ R.T, QN)) >= np.cos(
            np.radians(max_angle_deg))
    idx = np.flatnonzero(ok)
    return c[idx], n[idx], idx


#: Largest step per iteration (rad, m): a polish, not a search. A surface that leaves one
#: direction free (a plate turned about its normal) gives no restoring force there.
MAX_STEP_RAD, MAX_STEP_M = 0.005, 0.001


def clamped_step(delta: np.ndarray) -> np.ndarray:
    """The LM step (omega rad, v m) scaled down to at most ``MAX_STEP_RAD`` / ``MAX_STEP_M``."""
    scale = min(1.0, MAX_STEP_RAD / max(float(np.linalg.norm(delta[:3])), 1e-15),
                MAX_STEP_M / max(float(np.linalg.norm(delta[3:])), 1e-15))
    return delta * scale


def held_projector(H, P, n_used, min_information, min_pairs: float = 0.0,
                   n_pairs: float | None = None) -> np.ndarray:
    """6x6 projector onto the directions of ``H`` (twist: rotation rad, translation m) held
    with at least ``min_information``: rotations scaled by the radius of gyration of the paired
    points ``P``, eigenvalues divided by ``n_used``, the number of pairs or, for weighted pairs,
    the sum of their weights (as in ``quality.constraint_of_fit``). With ``min_pairs``, a
    direction also needs that many pairs' worth: its normalized eigenvalue times ``n_pairs``
    (the pairs with weight; default ``len(P)``), an absolute floor that a relative threshold
    alone misses when a handful of biased pairs holds a direction among thousands. The
    identity when every direction is held."""
    rg = max(radius_of_gyration(P), 1e-6)
    D = np.diag([1.0 / rg] * 3 + [1.0] * 3)
    w, U = np.linalg.eigh(D @ H @ D / max(n_used, 1))
    keep = w >= min_information
    if min_pairs > 0:
        keep &= w * (len(P) if n_pairs is None else n_pairs) >= min_pairs
    strong = U[:, keep]
    return D @ strong @ strong.T @ np.linalg.inv(D)  # in the unscaled coordinates


def without_weak(H, g, P, n_used, min_information, min_pairs: float = 0.0,
                 n_pairs: float | None = None):
    """H and g with the weakly held directions removed (no step there; see ``held_projector``):
    a direction below ``min_information`` is held only by outliers and clutter and keeps the
    ICP's value.
    """
    proj = held_projector(H, P, n_used, min_information, min_pairs, n_pairs)
    weak = np.eye(6) - proj
    return proj.T @ H @ proj + weak.T @ weak * float(np.trace(H)), proj.T @ g


def refine_to_surface(
    surface: MeshSurface,
    scene_pts: np.ndarray,
    T_init: np.ndarray,
    cfg: SurfaceConfig,
    solver: SolverConfig,
    viewpoint: np.ndarray | None = None,
) -> tuple[np.ndarray, int, bool]:
    """Refine the correction T (4x4, base frame) by scene-to-mesh point-to-plane LM.

    Returns (T, iterations, converged). Scene points farther than the coarse radius from the
    surface at ``T_init`` are dropped once; pairs are rebuilt every iteration.
    """
    T = np.asarray(T_init, dtype=float)
    Qw = surface.near(scene_pts, T, 2.0 * cfg.max_distance_m)
    if len(Qw) < 20:
        return T, 0, False
    QN = None
    if solver.normal_max_angle_deg < 90.0:
        QN = scene_normals(Qw, solver.normal_radius_m)
    # Centred frame (as in ``native``): rotation and translation steps well conditioned.
    centre = surface.centre
    S, S_inv = translation(-centre), translation(centre)
    Tc = S @ T @ S_inv
    view = None if viewpoint is None else np.asarray(viewpoint, dtype=float)
    kind, k = solver.kernel, cfg.kernel_scale_m
    lam = solver.lm_initial_lambda
    it = 0
    for it in range(1, cfg.iterations + 1):
        Tw = S_inv @ Tc @ S
        c, n, idx = _pairs(surface, Qw, QN, Tw, cfg, solver.normal_max_angle_deg, view)
        if len(idx) < 20:
            return Tw, it, False
        P, q = c - centre, Qw[idx] - centre
        p, nr, r, e = _residuals(P, n, q, Tc, 0.0)
        H, g, used = _normal_equations(p, nr, q, r, e, kind, k, 0.0)
        if used < 6:
            return Tw, it, False
        H, g = without_weak(H, g, P, used, cfg.min_information)
        base = kernels.cost(kind, r, k)
        diag = np.diag(np.diag(H)) + 1e-12 * np.eye(6)
        for _ in range(10):
            delta = clamped_step(-np.linalg.solve(H + lam * diag, g))
            T_new = twist_to_matrix(delta) @ Tc
            _, _, r_new, _ = _residuals(P, n, q, T_new, 0.0)
            if kernels.cost(kind, r_new, k) <= base:
                lam = max(lam / 3.0, 1e-9)
                break
            lam = max(lam * 5.0, 1e-6)
        else:
            return S_inv @ Tc @ S, it, True
        Tc = T_new
        if (np.linalg.norm(delta[3:]) < solver.translation_epsilon_m
                and np.linalg.norm(delta[:3]) < solver.rotation_epsilon_rad):
            break
    log.debug("surface refinement: %d scene points near the part, %d iterations", len(Qw), it)
    return S_inv @ Tc @ S, it, True


"""Points sampled from a mesh's surface (metres, the mesh's frame), with normals.

``sample_surface`` samples the whole surface, area-weighted; ``sample_visible`` only the
surface a camera sees at the nominal pose (hidden faces are a known cause of pose error).
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from cad.camera import Intrinsics
from cad.raycast import cast, raycasting_scene

#: Oversampling factor of the even-spacing option before Poisson-disk elimination.
EVEN_OVERSAMPLE = 3
#: Surfaces seen at a larger angle of incidence (deg) count as not visible: a time-of-flight
#: camera returns almost nothing there (Kinect v2 drops out from about 70-85 deg).
MAX_INCIDENCE_DEG = 80.0


def _uniform(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator
             ) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted uniform points and their face normals."""
    areas = mesh.area_faces
    cdf = np.cumsum(areas)
    faces = np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right")
    faces = np.minimum(faces, len(areas) - 1)
    tri = mesh.triangles[faces]
    r1, r2 = rng.random(n), rng.random(n)
    s1 = np.sqrt(r1)
    w = np.stack([1.0 - s1, s1 * (1.0 - r2), s1 * r2], axis=1)
    points = np.einsum("ij,ijk->ik", w, tri)
    return points, np.asarray(mesh.face_normals)[faces]


def _even(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator
          ) -> tuple[np.ndarray, np.ndarray]:
    """About evenly spaced points: Poisson-disk sample elimination (Open3D) of a seeded
    uniform oversampling, so the result is reproducible; exactly n returned."""
    import open3d as o3d

    pts, nrm = _uniform(mesh, n * EVEN_OVERSAMPLE, rng)
    legacy = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                       o3d.utility.Vector3iVector(mesh.faces))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.normals = o3d.utility.Vector3dVector(nrm)
    out = legacy.sample_points_poisson_disk(n, pcl=cloud)
    even = np.asarray(out.points)
    # take the normals of our own samples (Open3D keeps a subset of the input points)
    _, idx = cKDTree(pts).query(even)
    return pts[idx], nrm[idx]


def sample_surface(mesh: trimesh.Trimesh, n: int, seed: int = 0, even: bool = False
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points (n,3) and unit face normals (n,3) on the whole surface, metres.

    Area-weighted uniform and reproducible for a seed; ``even=True`` spreads the points
    about evenly (Poisson-disk elimination of an oversampling) so thin features are not
    under-sampled.
    """
    if n <= 0:
        raise ValueError(f"sample_surface: n must be positive, got {n}")
    rng = np.random.default_rng(seed)
    return _even(mesh, n, rng) if even else _uniform(mesh, n, rng)


def visible_mask(mesh: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray,
                 T_base_camera: np.ndarray, intrinsics: Intrinsics, margin_m: float = 0.01,
                 occluders: list[trimesh.Trimesh] | None = None,
                 max_incidence_deg: float = MAX_INCIDENCE_DEG) -> tuple[np.ndarray, np.ndarray]:
    """Which points (base frame) the camera sees, and their normals turned toward the camera.

    A point is visible if it projects into the image within range, its surface faces the
    camera (cosine > MIN_VISIBLE_COS) and the first hit of the ray toward it lies no more
    than ``margin_m`` in front of it. Watertight meshes use the signed normal (back faces
    are hidden); others are treated as two-sided and normals are flipped to the camera.
    """
    T = np.asarray(T_base_camera, dtype=np.float64)
    eye = T[:3, 3]
    to_pt = points - eye
    dist = np.linalg.norm(to_pt, axis=1)
    dirs = to_pt / dist[:, None]
    _, _, inside = intrinsics.project(to_pt @ T[:3, :3])
    in_range = (dist >= intrinsics.min_range_m) & (dist <= intrinsics.max_range_m)
    cos = -np.einsum("ij,ij->i", normals, dirs)
    two_sided = not mesh.is_watertight
    min_cos = math.cos(math.radians(max_incidence_deg))
    facing = (np.abs(cos) if two_sided else cos) > min_cos
    cand = np.flatnonzero(inside & in_range & facing)
    keep = np.zeros(len(points), dtype=bool)
    if len(cand):
        scene = raycasting_scene([mesh, *(occluders or [])])
        t, _, _ = cast(scene, np.broadcast_to(eye, (len(cand), 3)), dirs[cand])
        keep[cand] = t >= dist[cand] - margin_m - 1e-6  # float32 ray casting
    turned = np.where((cos < 0)[:, None], -normals, normals)
    return keep, turned


def sample_visible(mesh: trimesh.Trimesh, T_base_camera: np.ndarray, intrinsics: Intrinsics,
                   n: int, seed: int = 0, margin_m: float = 0.01, *,
                   max_incidence_deg: float = MAX_INCIDENCE_DEG
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points and normals (base frame, metres) on the surfaces the camera sees.

    Visibility is tested at the nominal pose by ray casting (Open3D RaycastingScene, cached
    per mesh) with a margin so that small displacements do not lose visible surface; normals
    face the camera. Returns fewer than n only if the visible surface is empty (then (0,3)).
    """
    if n <= 0:
        raise ValueError(f"sample_visible: n must be positive, got {n}")
    rng = np.random.default_rng(seed)
    pts_all, nrm_all = [], []
    m, tried, found = 3 * n, 0, 0
    for _ in range(4):  # oversample; draw more if the visible share is small
        pts, nrm = _uniform(mesh, m, rng)
        keep, turned = visible_mask(mesh, pts, nrm, T_base_camera, intrinsics, margin_m,
                                    max_incidence_deg=max_incidence_deg)
        pts_all.append(pts[keep])
        nrm_all.append(turned[keep])
        tried += m
        found += int(keep.sum())
        if found >= n:
            break
        share = max(found / tried, 0.02)
        m = int(min(50 * n, 1.2 * (n - found) / share) + 16)
    pts, nrm = np.concatenate(pts_all), np.concatenate(nrm_all)
    if len(pts) > n:
        idx = rng.choice(len(pts), size=n, replace=False)
        pts, nrm = pts[idx], nrm[idx]
    return pts, nrm

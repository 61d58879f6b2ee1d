"""The objects around a part in a simulated scene (base frame, metres): table, floor,
a toggle clamp touching the part, distractors on the table, an occluding panel."""

from __future__ import annotations

import math

import numpy as np
import trimesh

from cad.camera import WORK_AREA_CENTER_M, Intrinsics
from cad.raycast import cast, raycasting_scene
from cad.sampling import sample_surface

TABLE_SIZE_M = (1.4, 1.0, 0.04)
FLOOR_Z_M = -0.8


def _box(extents: tuple[float, float, float], centre: np.ndarray, yaw: float = 0.0
         ) -> trimesh.Trimesh:
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = centre
    return trimesh.creation.box(extents=extents, transform=T)


def table_meshes() -> list[trimesh.Trimesh]:
    """The table (top at z = 0, centred on the work area) and the floor below it."""
    cx, cy, _ = WORK_AREA_CENTER_M
    table = _box(TABLE_SIZE_M, np.array([cx, cy, -TABLE_SIZE_M[2] / 2]))
    floor = _box((4.0, 4.0, 0.02), np.array([cx, cy, FLOOR_Z_M - 0.01]))
    return [table, floor]


def _footprint(part: trimesh.Trimesh) -> tuple[np.ndarray, float]:
    """Centre (x, y) of the part's bounding box and the radius of its footprint (m)."""
    centre = part.bounds.mean(axis=0)[:2]
    radius = float(np.max(np.linalg.norm(part.vertices[:, :2] - centre, axis=1)))
    return centre, radius


def clamp_for(part: trimesh.Trimesh, rng: np.random.Generator) -> list[trimesh.Trimesh]:
    """A toggle clamp: a pad resting on the part's top surface, an arm, a post on the table."""
    pts, nrm = sample_surface(part, 4000, seed=int(rng.integers(2**31)))
    top = pts[:, 2].max()
    cand = pts[(nrm[:, 2] > 0.9) & (pts[:, 2] > top - 0.003)]
    if len(cand) == 0:  # no flat top: use the highest points
        cand = pts[pts[:, 2] > top - 0.003]
    centre, radius = _footprint(part)
    radial = np.linalg.norm(cand[:, :2] - centre, axis=1)
    outer = cand[radial >= np.quantile(radial, 0.66)]
    p = outer[rng.integers(len(outer))]
    d = p[:2] - centre
    if np.linalg.norm(d) < 1e-3:
        a = rng.uniform(0, 2 * math.pi)
        d = np.array([math.cos(a), math.sin(a)])
    d = d / np.linalg.norm(d)
    yaw = math.atan2(d[1], d[0])
    pad_h, arm_h = 0.015, 0.012
    pad = _box((0.025, 0.025, pad_h), np.array([p[0], p[1], p[2] + pad_h / 2]), yaw)
    post_xy = centre + d * (radius + 0.04)
    arm_len = float(np.linalg.norm(post_xy - p[:2]))
    arm_mid = (post_xy + p[:2]) / 2
    arm_z = p[2] + pad_h + arm_h / 2
    arm = _box((arm_len, 0.025, arm_h), np.array([arm_mid[0], arm_mid[1], arm_z]), yaw)
    post_top = arm_z + arm_h / 2
    post = _box((0.04, 0.04, post_top), np.array([post_xy[0], post_xy[1], post_top / 2]), yaw)
    return [pad, arm, post]


def distractors_for(part: trimesh.Trimesh, n: int, rng: np.random.Generator
                    ) -> list[trimesh.Trimesh]:
    """``n`` boxes and cylinders standing on the table, clear of the part and of each other."""
    centre, radius = _footprint(part)
    cx, cy, _ = WORK_AREA_CENTER_M
    half = np.array(TABLE_SIZE_M[:2]) / 2 - 0.05
    placed: list[tuple[np.ndarray, float]] = []
    meshes = []
    for _ in range(n):
        for _attempt in range(50):
            is_box = rng.random() < 0.5
            if is_box:
                ext = (rng.uniform(0.04, 0.15), rng.uniform(0.04, 0.15), rng.uniform(0.03, 0.12))
                r_obj = 0.5 * math.hypot(ext[0], ext[1])
            else:
                r_obj, height = rng.uniform(0.02, 0.05), rng.uniform(0.05, 0.15)
            a = rng.uniform(0, 2 * math.pi)
            dist = radius + r_obj + rng.uniform(0.08, 0.2)
            xy = centre + dist * np.array([math.cos(a), math.sin(a)])
            inside = bool(np.all(np.abs(xy - [cx, cy]) + r_obj < half))
            if inside and all(np.linalg.norm(xy - q) > r_obj + rq + 0.02 for q, rq in placed):
                break
        else:
            continue  # no room left on the table
        placed.append((xy, r_obj))
        if is_box:
            mesh = _box(ext, np.array([xy[0], xy[1], ext[2] / 2]), rng.uniform(0, math.pi))
        else:
            mesh = trimesh.creation.cylinder(radius=r_obj, height=height, sections=48)
            mesh.apply_translation([xy[0], xy[1], height / 2])
        meshes.append(mesh)
    return meshes


def occluder_for(part: trimesh.Trimesh, meshes: list[trimesh.Trimesh], share: float,
                 T_base_camera: np.ndarray, intrinsics: Intrinsics) -> list[trimesh.Trimesh]:
    """A panel between camera and part hiding about ``share`` of the part's pixels (from the
    image's left), 0.25 m in front of the part. Returns [] if the part is not in view."""
    T = np.asarray(T_base_camera, float)
    rays = intrinsics.pixel_rays()
    idx = next(i for i, m in enumerate(meshes) if m is part)
    t, _, gid = cast(raycasting_scene(meshes), np.broadcast_to(T[:3, 3], rays.shape),
                     rays @ T[:3, :3].T)
    on_part = np.isfinite(t) & (gid == idx)
    if not np.any(on_part):
        return []
    pix = np.flatnonzero(on_part)
    u, v = pix % intrinsics.width, pix // intrinsics.width
    z_part = float(np.median(t[on_part] * rays[on_part, 2]))
    z = max(z_part - 0.25, intrinsics.min_range_m + 0.05)
    u0, u1 = u.min() - 10, np.quantile(u, share)
    v0, v1 = v.min() - 10, v.max() + 10
    x0, x1 = (u0 - intrinsics.cx) / intrinsics.fx * z, (u1 - intrinsics.cx) / intrinsics.fx * z
    y0, y1 = (v0 - intrinsics.cy) / intrinsics.fy * z, (v1 - intrinsics.cy) / intrinsics.fy * z
    T_panel = np.eye(4)
    T_panel[:3, 3] = [(x0 + x1) / 2, (y0 + y1) / 2, z]
    panel = trimesh.creation.box(extents=(x1 - x0, y1 - y0, 0.01), transform=T @ T_panel)
    return [panel]

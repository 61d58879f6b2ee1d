"""Synthetic clouds for the registration tests: sampled meshes and analytic surfaces (metres)."""

from __future__ import annotations

import numpy as np
import trimesh

CAMERA = np.array([0.3, -0.4, 1.0])  # a camera above the table, looking at the origin


def bracket() -> trimesh.Trimesh:
    """A 240 x 140 mm base with a tower and a boss: fully constrained from above."""
    base = trimesh.creation.box((0.24, 0.14, 0.05))
    base.apply_translation((0.0, 0.0, 0.025))
    tower = trimesh.creation.box((0.06, 0.14, 0.08))
    tower.apply_translation((0.09, 0.0, 0.09))
    boss = trimesh.creation.cylinder(radius=0.025, height=0.06)
    boss.apply_translation((-0.05, 0.02, 0.08))
    return trimesh.util.concatenate([base, tower, boss])


def visible(mesh: trimesh.Trimesh, n: int, seed: int, noise_m: float = 0.0):
    """Surface samples the camera sees (facing it, not occluded), with depth noise along the ray."""
    p, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normals = mesh.face_normals[face]
    ray = CAMERA - p
    facing = np.flatnonzero(np.einsum("ij,ij->i", normals, ray) > 0.0)
    d = ray[facing] / np.linalg.norm(ray[facing], axis=1, keepdims=True)
    _, hit, _ = mesh.ray.intersects_location(p[facing] + d * 1e-4, d, multiple_hits=False)
    keep = np.setdiff1d(np.arange(len(facing)), hit)
    p, normals = p[facing[keep]], normals[facing[keep]]
    if noise_m > 0.0:
        rng = np.random.default_rng(seed)
        d = p - CAMERA
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        p = p + d * rng.normal(0.0, noise_m, (len(p), 1))
    return p, normals


def yaw_about(angle_rad: float, centre: np.ndarray, shift_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A correction C: rotation about the vertical through ``centre``, then a shift."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = centre - R @ centre + np.asarray(shift_m)
    return T


def scene_of(mesh: trimesh.Trimesh, C: np.ndarray, seed: int, noise_m: float = 0.0007,
             n: int = 30000) -> np.ndarray:
    """The camera's view of the mesh moved by C (different samples than the model's)."""
    moved = mesh.copy()
    moved.apply_transform(C)
    pts, _ = visible(moved, n, seed, noise_m)
    return pts


def vertex_errors(vertices: np.ndarray, C_true: np.ndarray, C_est: np.ndarray) -> np.ndarray:
    """Distance (m) between each vertex moved by the true and by the estimated correction."""
    a = vertices @ C_true[:3, :3].T + C_true[:3, 3]
    b = vertices @ C_est[:3, :3].T + C_est[:3, 3]
    return np.linalg.norm(a - b, axis=1)


def plane_patch(n: int, seed: int, size_m: float = 0.2, noise_m: float = 0.0):
    """A flat square patch in z = 0 with +z normals."""
    rng = np.random.default_rng(seed)
    p = np.column_stack([rng.uniform(-size_m / 2, size_m / 2, (n, 2)),
                         rng.normal(0.0, noise_m, n) if noise_m else np.zeros(n)])
    return p, np.tile([0.0, 0.0, 1.0], (n, 1))


def cylinder_section(n: int, seed: int, radius_m: float = 0.05, length_m: float = 0.3,
                     arc_rad: float = np.pi, noise_m: float = 0.0):
    """The upper ``arc_rad`` of an open cylinder with its axis along x, centred 0.1 m up."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-length_m / 2, length_m / 2, n)
    phi = rng.uniform(np.pi / 2 - arc_rad / 2, np.pi / 2 + arc_rad / 2, n)
    normals = np.column_stack([np.zeros(n), np.cos(phi), np.sin(phi)])
    r = radius_m + (rng.normal(0.0, noise_m, n) if noise_m else 0.0)
    p = np.column_stack([x, r * np.cos(phi), 0.1 + r * np.sin(phi)])
    return p, normals

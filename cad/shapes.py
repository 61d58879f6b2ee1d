"""Watertight solid primitives for the sample parts (metres or any unit, no shapely needed)."""

from __future__ import annotations

import numpy as np
import trimesh


def _ear_clip(poly: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles (index triples, CCW) of a simple CCW polygon (n,2) by ear clipping."""
    idx = list(range(len(poly)))
    tris: list[tuple[int, int, int]] = []

    def cross(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    while len(idx) > 3:
        for k in range(len(idx)):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = poly[i0], poly[i1], poly[i2]
            if cross(a, b, c) <= 1e-12:
                continue  # reflex or flat corner
            others = [j for j in idx if j not in (i0, i1, i2)]
            if any(cross(a, b, poly[j]) >= 0 and cross(b, c, poly[j]) >= 0
                   and cross(c, a, poly[j]) >= 0 for j in others):
                continue  # another vertex inside this ear
            tris.append((i0, i1, i2))
            idx.pop(k)
            break
        else:
            raise ValueError("polygon is not simple or not counter-clockwise")
    tris.append((idx[0], idx[1], idx[2]))
    return tris


def extrude(polygon: np.ndarray, length: float) -> trimesh.Trimesh:
    """Prism of a simple CCW polygon in the XY plane, extruded along +z from 0 to ``length``."""
    poly = np.asarray(polygon, dtype=np.float64)
    if np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]) < 0:
        poly = poly[::-1]
    n = len(poly)
    verts = np.vstack([np.c_[poly, np.zeros(n)], np.c_[poly, np.full(n, length)]])
    caps = np.array(_ear_clip(poly))
    faces = [caps[:, ::-1], caps + n]
    for i in range(n):
        j = (i + 1) % n
        faces.append(np.array([[i, j, j + n], [i, j + n, i + n]]))
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=True)
    mesh.fix_normals()
    return mesh


def ring_prism(outer: np.ndarray, inner: np.ndarray, length: float) -> trimesh.Trimesh:
    """Tube of a CCW outer loop and a CCW inner loop with the same vertex count, along +z."""
    outer, inner = np.asarray(outer, float), np.asarray(inner, float)
    n = len(outer)
    if len(inner) != n:
        raise ValueError("outer and inner loops need the same number of vertices")
    # vertex blocks: outer bottom, outer top, inner bottom, inner top
    verts = np.vstack([np.c_[outer, np.zeros(n)], np.c_[outer, np.full(n, length)],
                       np.c_[inner, np.zeros(n)], np.c_[inner, np.full(n, length)]])
    ob, ot, ib, it = 0, n, 2 * n, 3 * n
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[ob + i, ob + j, ot + j], [ob + i, ot + j, ot + i]]      # outer wall
        faces += [[ib + i, it + j, ib + j], [ib + i, it + i, it + j]]      # inner wall
        faces += [[ot + i, ot + j, it + j], [ot + i, it + j, it + i]]      # top cap
        faces += [[ob + i, ib + j, ob + j], [ob + i, ib + i, ib + j]]      # bottom cap
    mesh = trimesh.Trimesh(verts, np.array(faces), process=True)
    mesh.fix_normals()
    return mesh


def rect_tube(width: float, height: float, wall: float, length: float) -> trimesh.Trimesh:
    """Rectangular hollow section centred on the z axis, along +z from 0 to ``length``."""
    w, h = width / 2, height / 2
    outer = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
    inner = np.array([[-w + wall, -h + wall], [w - wall, -h + wall], [w - wall, h - wall],
                      [-w + wall, h - wall]])
    return ring_prism(outer, inner, length)


def round_tube(outer_d: float, wall: float, length: float, sections: int = 96) -> trimesh.Trimesh:
    """Round pipe centred on the z axis, along +z from 0 to ``length``."""
    a = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    circle = np.c_[np.cos(a), np.sin(a)]
    return ring_prism(circle * outer_d / 2, circle * (outer_d / 2 - wall), length)


def box(size: tuple[float, float, float], corner: tuple[float, float, float]) -> trimesh.Trimesh:
    """Axis-aligned box of ``size`` whose minimum corner is at ``corner``."""
    b = trimesh.creation.box(extents=size)
    b.apply_translation(np.asarray(corner, float) + np.asarray(size, float) / 2)
    return b

"""Cached Open3D ray-casting scenes built from trimesh meshes (metres)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
import open3d as o3d
import trimesh

_CACHE: OrderedDict[tuple, o3d.t.geometry.RaycastingScene] = OrderedDict()
_CACHE_SIZE = 16
_LOCK = threading.Lock()


def _key(meshes: Sequence[trimesh.Trimesh]) -> tuple:
    # trimesh's hash is of the array contents and cached until the arrays change.
    return tuple((id(m), hash(m)) for m in meshes)


def raycasting_scene(meshes: Sequence[trimesh.Trimesh]) -> o3d.t.geometry.RaycastingScene:
    """An Open3D RaycastingScene of ``meshes``; geometry id i is meshes[i].

    Cached (LRU, thread-safe) by mesh identity and content hash, so repeated renders and
    visibility queries of the same meshes skip building the BVH.
    """
    key = _key(meshes)
    with _LOCK:
        scene = _CACHE.get(key)
        if scene is not None:
            _CACHE.move_to_end(key)
            return scene
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(m.vertices, dtype=np.float32)),
                            o3d.core.Tensor(np.ascontiguousarray(m.faces, dtype=np.uint32)))
    with _LOCK:
        _CACHE[key] = scene
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return scene


def cast(scene: o3d.t.geometry.RaycastingScene, origins: np.ndarray,
         directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cast rays; returns float32 (t_hit (N,), normals (N,3)) and geometry ids (N,).

    ``origins`` is (N,3) or one (3,) point; t_hit is inf on a miss. Directions should be
    unit vectors so that t_hit is a distance in metres.
    """
    rays = np.empty((len(directions), 6), dtype=np.float32)
    rays[:, :3] = origins
    rays[:, 3:] = directions
    ans = scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
    return (ans["t_hit"].numpy(), ans["primitive_normals"].numpy(),
            ans["geometry_ids"].numpy())

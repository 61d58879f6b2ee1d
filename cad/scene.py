"""Simulated scenes with ground truth: table, part at C · nominal, distractors, clamp, frames.

Scene folder layout (the contract the pose core and benchmarks read)::

    frame_000.npy ...    (H, W, 3) float32, camera coordinates, metres, NaN = no return
    calibration.json     {"matrix": T_base_camera, 4x4 row-major, metres}
    ground_truth.json    {"matrix": C, 4x4}, measured = C · nominal, base frame
    scene.json           {"part", "model": "model.stl", "units": "mm", "frames", "seed", ...}
    model.stl            the part's nominal STL (mm, base frame)
"""

from __future__ import annotations

import json
import logging
import math
import shutil
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from cad.camera import (
    CAMERA_MODEL,
    WORK_AREA_CENTER_M,
    DepthCamera,
    Intrinsics,
    NoiseModel,
    default_camera_pose,
)
from cad.camera_presets import CameraPreset, camera_preset
from cad.errors import SceneError
from cad.mesh import as_pose, load_mesh
from cad.parts import ALL_PARTS, sample_part_path
from cad.scene_objects import clamp_for, distractors_for, occluder_for, table_meshes
from cad.triangulation_noise import TriangulationNoise

log = logging.getLogger(__name__)

SCENE_VERSION = 1


def displacement(dx_m: float, dy_m: float, dz_m: float, yaw_rad: float,
                 center_m: tuple[float, float, float] | np.ndarray = WORK_AREA_CENTER_M
                 ) -> np.ndarray:
    """C (4x4): rotate by ``yaw_rad`` about the vertical through ``center_m``, then translate."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    p = np.asarray(center_m, dtype=np.float64)
    C = np.eye(4)
    C[:3, :3] = R
    C[:3, 3] = p - R @ p + np.array([dx_m, dy_m, dz_m])
    return C


def random_displacement(rng: np.random.Generator, max_translation_m: float,
                        max_rotation_rad: float, *, max_z_m: float | None = None,
                        center_m: tuple[float, float, float] | np.ndarray = WORK_AREA_CENTER_M
                        ) -> np.ndarray:
    """A random C (4x4, base frame, metres): x, y uniform in ±max_translation_m, z in ±max_z_m
    (default min(5 % of max_translation_m, 2 mm)), yaw uniform in ±max_rotation_rad about the
    vertical through ``center_m`` (the sample parts' footprint centre by default)."""
    if max_translation_m < 0 or max_rotation_rad < 0:
        raise ValueError("random_displacement: bounds must be non-negative")
    zmax = min(0.05 * max_translation_m, 0.002) if max_z_m is None else max_z_m
    dx, dy = rng.uniform(-max_translation_m, max_translation_m, 2)
    dz = rng.uniform(-zmax, zmax) if zmax > 0 else 0.0
    yaw = rng.uniform(-max_rotation_rad, max_rotation_rad) if max_rotation_rad > 0 else 0.0
    return displacement(float(dx), float(dy), float(dz), float(yaw), center_m)


@dataclass
class Scene:
    """A loaded scene folder."""

    path: Path
    frames: list[np.ndarray]
    T_base_camera: np.ndarray
    C_true: np.ndarray
    model_path: Path
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def part(self) -> str:
        """Name of the part the scene claims to show."""
        return str(self.meta.get("part", ""))

    @property
    def intrinsics(self) -> Intrinsics:
        """The camera's intrinsics the frames were rendered with (Kinect v2 when not recorded)."""
        k = self.meta.get("intrinsics")
        return Intrinsics(**k) if isinstance(k, dict) else Intrinsics.kinect_v2()

    @property
    def noise(self) -> NoiseModel | TriangulationNoise:
        """The noise model the frames were rendered with (Kinect v2 when not recorded)."""
        n = self.meta.get("noise")
        if not isinstance(n, dict):
            return NoiseModel.kinect_v2()
        if self.meta.get("noise_kind") == "triangulation":
            return TriangulationNoise(**n)
        return NoiseModel(**n)

    @property
    def camera(self) -> str | None:
        """The camera preset the scene was rendered with (``cad.camera_presets``), if named."""
        c = self.meta.get("camera")
        return str(c) if c is not None else None


def _resolve_part(part: str | Path, units: str) -> tuple[str, Path, trimesh.Trimesh]:
    if isinstance(part, str) and part in ALL_PARTS:
        path = sample_part_path(part)
        return part, path, load_mesh(path, "mm")
    path = Path(part)
    if not path.exists() and isinstance(part, str) and "/" not in part and "." not in part:
        raise ValueError(f"unknown sample part {part!r} (known: {', '.join(ALL_PARTS)})")
    return path.stem, path, load_mesh(path, units)


def _write_json(path: Path, data: dict[str, Any]) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n")


def write_scene(out_dir: str | Path, part: str | Path = "bracket", C: np.ndarray | None = None,
                n_frames: int = 5, seed: int = 0,
                noise: NoiseModel | TriangulationNoise | str | None = None, *,
                units: str = "mm", T_base_camera: np.ndarray | None = None,
                intrinsics: Intrinsics | None = None, distractors: int = 2, clamp: bool = True,
                missing_part: bool = False, swap_part: str | None = None,
                occlusion: float = 0.0, camera_model: int = CAMERA_MODEL,
                camera: CameraPreset | str | None = None, more_frames: int = 0) -> Path:
    """Render a scene folder (layout in this module's docstring); returns its path.

    ``part`` is a sample part name or a mesh file (``units``, base frame, nominal placement);
    ``C`` (4x4, default identity) moves it: measured = C · nominal. ``missing_part`` leaves the
    part out, ``swap_part`` renders that other sample part instead, ``occlusion`` (0-1) hides
    about that share of the part behind a panel; ground_truth.json always holds C.
    ``camera_model`` picks the camera revision (``cad.camera.CAMERA_MODEL``; 1 reproduces scenes
    rendered before flying pixels were limited to real depth steps).
    ``camera`` renders with a preset of ``cad.camera_presets`` (its pixels and noise; ``noise``
    None keeps the preset's, "clean" takes it away); without one the camera is the Kinect v2
    with ``noise`` (default "kinect_v2") and ``intrinsics``, as always.
    ``more_frames`` renders that many frames after the ``n_frames``, each from a stream of its
    own: the first ``n_frames`` are those of the same call without them, bit for bit (a
    camera's further frames of the same scene, with the same frame-invariant pattern).
    """
    out = Path(out_dir)
    if n_frames < 1:
        raise ValueError(f"write_scene: n_frames must be at least 1, got {n_frames}")
    if more_frames < 0:
        raise ValueError(f"write_scene: more_frames must be >= 0, got {more_frames}")
    if not 0.0 <= occlusion < 1.0:
        raise ValueError(f"write_scene: occlusion must be in [0, 1), got {occlusion}")
    if swap_part is not None and swap_part not in ALL_PARTS:
        raise ValueError(f"unknown swap part {swap_part!r} (known: {', '.join(ALL_PARTS)})")
    preset = camera_preset(camera) if isinstance(camera, str) else camera
    if preset is not None:
        if intrinsics is not None and intrinsics != preset.intrinsics:
            raise ValueError("write_scene: give either a camera preset or intrinsics")
        noise_model = (preset.noise if noise is None else preset.clean().noise
                       if noise == "clean" else noise)
        if isinstance(noise_model, str):
            raise ValueError(f"write_scene: with a camera preset, noise is None, 'clean' or a "
                             f"noise model, got {noise_model!r}")
        intrinsics = preset.intrinsics
    else:
        noise = "kinect_v2" if noise is None else noise
        noise_model = NoiseModel.named(noise) if isinstance(noise, str) else noise
    C = np.eye(4) if C is None else as_pose(C, "C")
    T_bc = default_camera_pose() if T_base_camera is None else as_pose(T_base_camera,
                                                                       "T_base_camera")
    K = intrinsics or Intrinsics.kinect_v2()
    name, model_path, nominal = _resolve_part(part, units)

    layout_ss, frame_ss = _streams(seed, n_frames)
    # after the pattern's stream (n_frames + 1), which the first frames' pattern depends on
    frame_ss += np.random.SeedSequence(seed).spawn(n_frames + 2 + more_frames)[n_frames + 2:]
    rendered = None if missing_part else (swap_part or name)
    meshes = _layout(nominal, C, layout_ss, swap_part, missing_part, clamp, distractors,
                     occlusion, T_bc, K)

    # checks camera_model before writing
    if isinstance(noise_model, TriangulationNoise):
        pattern_ss = np.random.SeedSequence(seed).spawn(n_frames + 2)[-1]  # its own stream
        renderer = replace(preset, noise=noise_model).camera(pattern_seed=pattern_ss)
    else:
        renderer = DepthCamera(K, noise_model, camera_model)
    out.mkdir(parents=True, exist_ok=True)
    names = []
    for i, ss in enumerate(frame_ss):
        frame = renderer.render(meshes, T_bc, np.random.default_rng(ss))
        fname = f"frame_{i:03d}.npy"
        np.save(out / fname, frame)
        names.append(fname)
    if model_path.suffix.lower() == ".stl" and units == "mm":
        shutil.copyfile(model_path, out / "model.stl")
    else:
        nominal.copy().apply_scale(1e3).export(out / "model.stl", file_type="stl")
    _write_json(out / "calibration.json", {"matrix": T_bc.tolist()})
    _write_json(out / "ground_truth.json", {"matrix": C.tolist()})
    meta = {
        "version": SCENE_VERSION, "part": name, "model": "model.stl", "units": "mm",
        "frames": names, "seed": seed, "rendered_part": rendered, "missing_part": missing_part,
        "swapped_part": swap_part, "occlusion": occlusion, "distractors": distractors,
        "clamp": clamp, "source_model": str(model_path), "noise": asdict(noise_model),
        "intrinsics": asdict(K), "camera_model": camera_model,
    }
    if more_frames:
        meta["more_frames"] = more_frames
    if preset is not None:  # scenes of the default camera keep their bytes
        meta["camera"] = preset.name
        meta["camera_kind"] = preset.kind
        if isinstance(noise_model, TriangulationNoise):
            meta["noise_kind"] = "triangulation"
    _write_json(out / "scene.json", meta)
    log.info("scene %s: part %s (rendered %s), %d frames, seed %d", out, name, rendered,
             len(names), seed)
    return out


def _streams(seed: int, n_frames: int) -> tuple[np.random.SeedSequence,
                                               list[np.random.SeedSequence]]:
    """The random streams of a scene: its layout's, then one per frame's noise."""
    layout, *frames = np.random.SeedSequence(seed).spawn(n_frames + 1)
    return layout, frames


def _layout(nominal: trimesh.Trimesh, C: np.ndarray, layout_ss: np.random.SeedSequence,
            swap_part: str | None, missing_part: bool, clamp: bool, distractors: int,
            occlusion: float, T_bc: np.ndarray, K: Intrinsics) -> list[trimesh.Trimesh]:
    """Every mesh of a scene (base frame, metres): the table, the part as shown (at C; absent,
    or the swapped part), the clamp, the distractors and the occluder, laid out from the
    layout stream (``_streams``)."""
    layout_rng = np.random.default_rng(layout_ss)
    measured = nominal.copy().apply_transform(C)  # where the named part actually is
    shown = (load_mesh(sample_part_path(swap_part), "mm").apply_transform(C)
             if swap_part and not missing_part else measured)
    meshes = table_meshes()
    if not missing_part:
        meshes.append(shown)
    if clamp:
        meshes += clamp_for(measured, layout_rng)
    meshes += distractors_for(measured, distractors, layout_rng)
    if occlusion > 0 and not missing_part:
        meshes += occluder_for(shown, meshes, occlusion, T_bc, K)
    return meshes


def scene_meshes(scene: Scene) -> tuple[trimesh.Trimesh | None, list[trimesh.Trimesh]]:
    """The meshes a scene folder was rendered from, rebuilt from its scene.json: the named part
    at its true pose (None when it was left out or swapped) and every other mesh (table,
    clamp, distractors, occluder, a swapped-in part). Base frame, metres."""
    m = scene.meta
    nominal = load_mesh(scene.model_path, str(m.get("units", "mm")))
    missing, swap = bool(m.get("missing_part")), m.get("swapped_part")
    layout_ss, _ = _streams(int(m.get("seed", 0)), 0)  # the layout stream does not depend on it
    meshes = _layout(nominal, scene.C_true, layout_ss, swap, missing,
                     bool(m.get("clamp", True)), int(m.get("distractors", 2)),
                     float(m.get("occlusion", 0.0)), scene.T_base_camera, scene.intrinsics)
    table = len(table_meshes())
    if missing or swap:
        return None, meshes
    return meshes[table], meshes[:table] + meshes[table + 1:]


def _read_json(folder: Path, name: str) -> dict[str, Any]:
    path = folder / name
    if not path.is_file():
        raise SceneError(f"{folder}: missing {name}")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise SceneError(f"{path}: expected a JSON object")
    return data


def _matrix(folder: Path, name: str) -> np.ndarray:
    data = _read_json(folder, name)
    try:
        return as_pose(data["matrix"], f"{folder / name}")
    except KeyError as exc:
        raise SceneError(f"{folder / name}: no 'matrix' key") from exc
    except (ValueError, TypeError) as exc:
        raise SceneError(str(exc)) from exc


def load_scene(path: str | Path) -> Scene:
    """Load a scene folder written by write_scene; SceneError names what is missing or bad."""
    folder = Path(path)
    if not folder.is_dir():
        raise SceneError(f"{folder}: not a scene folder (no such directory)")
    meta = _read_json(folder, "scene.json")
    T_bc = _matrix(folder, "calibration.json")
    C = _matrix(folder, "ground_truth.json")
    names = meta.get("frames")
    if not isinstance(names, list) or not names:
        raise SceneError(f"{folder}/scene.json: 'frames' must be a non-empty list")
    frames = []
    for fname in names:
        fpath = folder / str(fname)
        if not fpath.is_file():
            raise SceneError(f"{folder}: missing frame {fname}")
        try:
            arr = np.load(fpath, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise SceneError(f"{fpath}: not a .npy array ({exc})") from exc
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise SceneError(f"{fpath}: expected (H, W, 3), got {arr.shape}")
        frames.append(arr)
    model = folder / str(meta.get("model", "model.stl"))
    if not model.is_file():
        raise SceneError(f"{folder}: missing model {model.name}")
    return Scene(folder, frames, T_bc, C, model, meta)

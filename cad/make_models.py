"""Generates the sample welded parts in cad/models/ (binary STL, millimetres, base frame).

Each part is built in its own frame (mm) from watertight solids, then placed at its nominal
position on the table: turned by a yaw (edges off the camera's image axes), its bounding box
centred on the work area centre (x = 800 mm, y = 0), resting on the table top (z = 0).
Run ``python -m cad.make_models`` to regenerate (deterministic output).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import trimesh

from cad.camera import WORK_AREA_CENTER_M
from cad.shapes import box, extrude, rect_tube, round_tube

MODELS_DIR = Path(__file__).resolve().parent / "models"

# Axis maps (rotation matrices, det +1): an extrusion along +z becomes one along x or y.
_Z_TO_X = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])   # (x,y,z) -> (z,x,y)
_Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _moved(mesh: trimesh.Trimesh, R: np.ndarray, t: tuple[float, float, float] = (0, 0, 0)
           ) -> trimesh.Trimesh:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return mesh.copy().apply_transform(T)


def bracket() -> trimesh.Trimesh:
    """Welded angle bracket: L-angle 200 x 120 x 110 mm, 10 mm plate, fillet bead, one gusset."""
    profile = np.array([[0, 0], [120, 0], [120, 10], [16, 10], [10, 16], [10, 110], [0, 110]],
                       dtype=float)  # (y, z): base leg along y, upright at y = 0..10, 6 mm bead
    angle = _moved(extrude(profile, 200.0), _Z_TO_X)
    gusset = np.array([[16, 10], [90, 10], [10, 90], [10, 16]], dtype=float)  # corner clipped
    gus = _moved(extrude(gusset, 8.0), _Z_TO_X, (45.0, 0.0, 0.0))  # off-centre: x = 45..53
    return trimesh.util.concatenate([angle, gus])


def tframe() -> trimesh.Trimesh:
    """T-joint frame: RHS 60x40x4 x 360 mm, branch RHS 40x40x4 x 180 mm at x = 120, end plates."""
    main = _moved(rect_tube(60.0, 40.0, 4.0, 360.0), _Z_TO_X, (0.0, 0.0, 20.0))
    branch = _moved(rect_tube(40.0, 40.0, 4.0, 180.0), _Z_TO_Y, (120.0, 30.0, 20.0))
    end_plate = box((8.0, 80.0, 60.0), (360.0, -40.0, 0.0))
    cap = box((46.0, 6.0, 44.0), (97.0, 210.0, 0.0))
    return trimesh.util.concatenate([main, branch, end_plate, cap])


def pipe() -> trimesh.Trimesh:
    """Pipe section: DN80 (88.9 x 5 mm), 400 mm long, lying on the table: nearly self-repeating."""
    return _moved(round_tube(88.9, 5.0, 400.0, sections=96), _Z_TO_X, (0.0, 0.0, 44.45))


#: name -> (builder, nominal yaw about z in degrees)
PARTS = {"bracket": (bracket, 25.0), "tframe": (tframe, -20.0), "pipe": (pipe, 35.0)}


def nominal(name: str) -> trimesh.Trimesh:
    """The part ``name`` at its nominal placement in the base frame (mm)."""
    build, yaw_deg = PARTS[name]
    mesh = build()
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    mesh.apply_transform(T)
    lo, hi = mesh.bounds
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    return mesh.apply_translation(np.asarray(WORK_AREA_CENTER_M) * 1e3 - centre)


def write_all(out_dir: Path = MODELS_DIR) -> list[Path]:
    """Write every sample part as binary STL (mm) into ``out_dir``; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in PARTS:
        path = out_dir / f"{name}.stl"
        nominal(name).export(path, file_type="stl")
        paths.append(path)
    return paths


if __name__ == "__main__":
    for p in write_all(Path(sys.argv[1]) if len(sys.argv) > 1 else MODELS_DIR):
        sys.stdout.write(f"{p}\n")

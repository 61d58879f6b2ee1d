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


def flange() -> trimesh.Trimesh:
    """Flange: DN100 pipe (114.3 x 6 mm, 150 mm tall) standing on a 200 x 200 x 12 mm square
    plate, off the plate's centre, with a 50 x 10 x 70 mm lug welded to its side."""
    plate = box((200.0, 200.0, 12.0), (-100.0, -100.0, 0.0))
    tube = round_tube(114.3, 6.0, 150.0, sections=96).apply_translation((-10.0, 8.0, 12.0))
    # the lug reaches 2 mm into the pipe wall, radially out along +x from the pipe's axis
    lug = box((50.0, 10.0, 70.0), (-10.0 + 57.15 - 2.0, 8.0 - 5.0, 12.0))
    return trimesh.util.concatenate([plate, tube, lug])


def _arch(r_in: float, r_out: float, length: float, sections: int = 48) -> trimesh.Trimesh:
    """Half ring (an arch over the y axis, z up) of radii r_in..r_out, extruded along x."""
    a = np.linspace(0.0, np.pi, sections + 1)
    outer = np.c_[r_out * np.cos(a), r_out * np.sin(a)]
    inner = np.c_[r_in * np.cos(a[::-1]), r_in * np.sin(a[::-1])]
    return _moved(extrude(np.vstack([outer, inner]), length), _Z_TO_X)


def tunnel() -> trimesh.Trimesh:
    """Tunnel section: half cylinder (252 mm outside diameter, 6 mm wall, 260 mm long) on two
    flat-bar feet (36 x 8 mm), with three 14 mm ribs (8 mm thick) unevenly along its length."""
    shell = _arch(120.0, 126.0, 260.0).apply_translation((0.0, 0.0, 8.0))
    ribs = [_arch(125.0, 140.0, 8.0).apply_translation((x, 0.0, 8.0)) for x in (18.0, 100.0, 170.0)]
    feet = [box((260.0, 36.0, 8.0), (0.0, y, 0.0)) for y in (-146.0, 110.0)]
    return trimesh.util.concatenate([shell, *ribs, *feet])


def channel() -> trimesh.Trimesh:
    """Channel: U section 120 x 60 mm (8 mm plate), 300 mm long, lying on its web, a stiffener
    plate across its inside 95 mm from the open end, and an end plate (130 x 70 mm) closing the
    other end, standing 5 mm out on each side and 10 mm above the flanges."""
    profile = np.array([[0, 0], [120, 0], [120, 60], [112, 60], [112, 8], [8, 8], [8, 60],
                        [0, 60]], dtype=float)  # (y, z): web on the table, flanges up
    u = _moved(extrude(profile, 300.0), _Z_TO_X)
    stiffener = box((8.0, 104.0, 44.0), (95.0, 8.0, 8.0))
    end_plate = box((8.0, 130.0, 70.0), (300.0, -5.0, 0.0))
    return trimesh.util.concatenate([u, stiffener, end_plate])


#: name -> (builder, nominal yaw about z in degrees)
PARTS = {"bracket": (bracket, 25.0), "tframe": (tframe, -20.0), "pipe": (pipe, 35.0),
         "flange": (flange, 15.0), "tunnel": (tunnel, -30.0), "channel": (channel, 55.0)}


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

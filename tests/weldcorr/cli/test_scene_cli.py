"""``weldcorr scene``: writes a loadable scene folder within the bounds; clear errors."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from cad.scene import load_scene
from weldcorr.cli import main


def test_scene_command_writes_a_scene_within_bounds(tmp_path, capsys):
    out = tmp_path / "scene"
    rc = main(["scene", "--part", "tframe", "--out", str(out), "--frames", "2", "--seed", "5",
               "--max-shift-mm", "30", "--max-rot-deg", "10", "--noise", "clean"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    scene = load_scene(out)
    assert len(scene.frames) == 2 and scene.part == "tframe" and scene.meta["seed"] == 5
    assert scene.meta["noise"]["sigma_c0_mm"] == 0.0
    C = scene.C_true
    yaw = math.degrees(math.atan2(C[1, 0], C[0, 0]))
    assert abs(yaw) <= 10.0 and math.isclose(yaw, summary["true_rot_deg"], abs_tol=1e-3)
    assert np.all(np.abs(summary["true_shift_mm"][:2]) <= 30.0)
    assert summary["scene"] == str(out)
    # another seed, another displacement
    out2 = tmp_path / "scene2"
    assert main(["scene", "--part", "tframe", "--out", str(out2), "--frames", "1",
                 "--seed", "6"]) == 0
    assert not np.allclose(load_scene(out2).C_true, C)


def test_scene_from_a_model_file_and_hard_options(tmp_path, capsys):
    from cad.parts import sample_part_path

    out = tmp_path / "s"
    rc = main(["scene", "--model", str(sample_part_path("bracket")), "--out", str(out),
               "--frames", "1", "--swap-part", "pipe", "--occlude", "0.3", "--no-clamp",
               "--distractors", "0"])
    assert rc == 0, capsys.readouterr().err
    meta = load_scene(out).meta
    assert meta["part"] == "bracket" and meta["swapped_part"] == "pipe"
    assert meta["occlusion"] == 0.3 and meta["clamp"] is False and meta["distractors"] == 0
    from cad.camera import CAMERA_MODEL

    assert meta["camera_model"] == CAMERA_MODEL
    old = tmp_path / "old"
    assert main(["scene", "--part", "bracket", "--out", str(old), "--frames", "1",
                 "--camera-model", "1"]) == 0
    assert load_scene(old).meta["camera_model"] == 1


@pytest.mark.parametrize("extra,msg", [
    (["--part", "nope"], "unknown part"),
    (["--part", "bracket", "--frames", "0"], "--frames"),
    (["--part", "bracket", "--max-shift-mm", "-1"], "--max-shift-mm"),
    (["--part", "bracket", "--max-rot-deg", "nan"], "--max-rot-deg"),
    (["--part", "bracket", "--noise", "lidar"], "--noise"),
    (["--part", "bracket", "--occlude", "1.5"], "--occlude"),
    (["--part", "bracket", "--swap-part", "nope"], "--swap-part"),
    (["--part", "bracket", "--camera-model", "9"], "--camera-model"),
    (["--part", "bracket", "--camera", "kinect_v3"],
     r"unknown camera preset \(known: kinect_v2, azure_kinect_nfov, d415, d435, zivid2_m70, "
     r"zivid2plus_m60\)"),
    (["--part", "bracket", "--camera", "d415", "--noise", "kinect_v2"], "only clean"),
    (["--part", "bracket", "--distance", "0"], "--distance"),
    (["--part", "bracket", "--tilt", "95"], "--tilt"),
    (["--part", "bracket", "--azimuth", "inf"], "--azimuth"),
    (["--model", "MISSING.stl"], "no such file"),
    (["--model", "BAD.stl"], "not a readable mesh|empty"),
    (["--model", "BIG.stl", "--model-units", "m"], "absurd"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, extra, msg):
    (tmp_path / "BAD.stl").write_bytes(b"solid x\nthis is not an stl\n")
    from cad.parts import sample_part_path

    (tmp_path / "BIG.stl").write_bytes(sample_part_path("pipe").read_bytes())
    extra = [str(tmp_path / e) if e.endswith(".stl") else e for e in extra]
    rc = main(["scene", *extra, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("weldcorr scene: error:")
    assert re.search(msg, err), err
    assert not (tmp_path / "out" / "scene.json").exists()


def test_refuses_a_non_empty_folder_without_force(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["scene", "--part", "pipe", "--out", str(out), "--frames", "1"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(["scene", "--part", "pipe", "--out", str(out), "--frames", "1", "--force"]) == 0
    assert (out / "keep.txt").read_text() == "mine" and (out / "scene.json").is_file()


def test_console_script_subprocess(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "weldcorr", "scene", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2 and "--part" in proc.stderr  # argparse: one of the two needed
    proc = subprocess.run([sys.executable, "-m", "weldcorr", "scene", "--part", "pipe", "--out",
                           str(tmp_path / "s"), "--frames", "1"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["part"] == "pipe"
    assert load_scene(tmp_path / "s").frames[0].shape == (424, 512, 3)


def _digests(folder):
    import hashlib

    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_default_camera_and_its_preset_render_the_same_frames(tmp_path, capsys):
    """``--camera kinect_v2`` and the default mounting spelled out change no frame's bytes; the
    folder without them is what the command always wrote (no camera key in scene.json)."""
    plain, named = tmp_path / "plain", tmp_path / "named"
    assert main(["scene", "--part", "bracket", "--out", str(plain), "--frames", "2",
                 "--seed", "4"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(["scene", "--part", "bracket", "--out", str(named), "--frames", "2",
                 "--seed", "4", "--camera", "kinect_v2", "--distance", "0.7", "--azimuth", "40",
                 "--tilt", "40"]) == 0
    second = json.loads(capsys.readouterr().out)
    a, b = _digests(plain), _digests(named)
    assert set(a) == set(b)
    assert all(a[k] == b[k] for k in a if k != "scene.json")
    assert "camera" not in first and second["camera"] == "kinect_v2"
    assert "camera" not in load_scene(plain).meta and load_scene(named).camera == "kinect_v2"


@pytest.mark.parametrize("preset,shape,frames", [("d435", (480, 848, 3), 5),
                                                  ("zivid2_m70", (1200, 1944, 3), 1)])
def test_camera_preset_and_mounting(tmp_path, capsys, preset, shape, frames):
    from cad.camera import default_camera_pose

    out = tmp_path / preset
    rc = main(["scene", "--part", "flange", "--out", str(out), "--camera", preset,
               "--distance", "0.8", "--azimuth", "200", "--tilt", "30", "--frames",
               str(frames)])
    assert rc == 0, capsys.readouterr().err
    scene = load_scene(out)
    assert scene.camera == preset and len(scene.frames) == frames
    assert scene.frames[0].shape == shape
    np.testing.assert_allclose(scene.T_base_camera, default_camera_pose(
        distance_m=0.8, azimuth_deg=200, tilt_deg=30))
    assert type(scene.noise).__name__ == "TriangulationNoise"
    assert np.isfinite(scene.frames[0][..., 2]).mean() > 0.3


def test_camera_preset_frames_default(tmp_path, capsys):
    out = tmp_path / "z"
    assert main(["scene", "--part", "bracket", "--out", str(out), "--camera", "zivid2_m70",
                 "--noise", "clean"]) == 0
    scene = load_scene(out)
    assert len(scene.frames) == 1  # a structured-light capture is one frame
    assert scene.meta["noise"]["sigma_ref_mm"] == 0.0


@pytest.mark.parametrize(("camera", "distance", "said"), [
    ("zivid2_m70", "3", "beyond its working range 0.3-1.2 m"),
    ("d415", "1.5", "within its working range"),
])
def test_a_preset_outside_its_mounting_range_is_noted(tmp_path, capsys, camera, distance, said):
    out = tmp_path / "far"
    assert main(["scene", "--part", "bracket", "--out", str(out), "--frames", "1",
                 "--camera", camera, "--distance", distance]) == 0
    err = capsys.readouterr().err
    assert f"--distance {distance} m is outside {camera}'s mounting range" in err and said in err
    assert load_scene(out).meta["camera"] == camera  # written all the same


def test_a_preset_inside_its_mounting_range_gets_no_note(tmp_path, capsys):
    assert main(["scene", "--part", "bracket", "--out", str(tmp_path / "s"), "--frames", "1",
                 "--camera", "d435"]) == 0  # the default distance, 0.7 m
    assert "note" not in capsys.readouterr().err

"""``weldcorr camera-check`` on simulated plates (real scene folders from ``cad``)."""

from __future__ import annotations

import numpy as np
import pytest

from cad.camera import default_camera_pose
from cad.scene import write_scene
from weldcorr.cli import main
from weldcorr.config.pipeline import load_pipeline_config


def _plate(tmp_path, preset: str, distance_m: float):
    """A scene folder of the bare table (a flat plate filling the view) seen by ``preset``."""
    T = default_camera_pose((0.8, 0.0, 0.0), distance_m, 5.0, 0.0)
    return write_scene(tmp_path / preset, missing_part=True, distractors=0, n_frames=3, seed=4,
                       camera=preset, T_base_camera=T)


@pytest.mark.parametrize(("preset", "distance_m", "correlated"),
                         [("d435", 0.5, True), ("kinect_v2", 0.6, False)])
def test_camera_check_measures_a_plate(tmp_path, capsys, preset, distance_m, correlated):
    folder = _plate(tmp_path, preset, distance_m)
    out = tmp_path / "sensor.toml"
    assert main(["camera-check", "--scene", str(folder), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "correlation length" in text and "static share" in text
    cfg = load_pipeline_config(out)  # a pipeline config the cell can use as it is
    corr = cfg.sensor.correlation_px
    if correlated:  # active stereo: the matching window correlates neighbouring pixels
        assert corr > 1.5
        assert "independent pixels" not in text
    else:  # time of flight: about one pixel
        assert corr <= 1.0
        assert "independent pixels" in text
    assert cfg.sensor.noise_mm > 0.1


def test_not_a_plate_is_refused(tmp_path, capsys):
    v, u = np.mgrid[0:200, 0:240].astype(float)
    z = 0.8 + 0.03 * np.sin(u / 8.0) * np.cos(v / 9.0)  # an egg crate, not a plate
    frame = np.stack([(u - 120) * z / 300.0, (v - 100) * z / 300.0, z], axis=-1)
    files = []
    for k in range(2):
        path = tmp_path / f"frame_{k}.npy"
        np.save(path, frame + np.random.default_rng(k).normal(0, 2e-4, frame.shape))
        files += ["--scene", str(path)]
    assert main(["camera-check", *files]) == 2
    assert "not a flat plate" in capsys.readouterr().err


def test_missing_input_is_a_clear_error(tmp_path, capsys):
    assert main(["camera-check", "--scene", str(tmp_path / "nothing")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_an_existing_out_file_is_kept_without_force(tmp_path, capsys):
    config = tmp_path / "pipeline.toml"
    config.write_text("[gates]\nmax_translation_mm = 40\n")
    argv = ["camera-check", "--scene", str(tmp_path / "any"), "--out", str(config)]
    assert main(argv) == 2
    assert "pass --force" in capsys.readouterr().err
    assert config.read_text() == "[gates]\nmax_translation_mm = 40\n"


def test_one_frame_writes_no_static_share_and_says_so(tmp_path, capsys):
    import tomllib

    T = default_camera_pose((0.8, 0.0, 0.0), 0.6, 5.0, 0.0)
    folder = write_scene(tmp_path / "one", missing_part=True, distractors=0, n_frames=1, seed=4,
                         camera="kinect_v2", T_base_camera=T)
    out = tmp_path / "sensor.toml"
    assert main(["camera-check", "--scene", str(folder), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "static share not measured from one frame, so not written" in printed
    sensor = tomllib.loads(out.read_text())["sensor"]
    assert "static_share" not in sensor and sensor["noise_mm"] > 0.1
    assert "static share not measured" in out.read_text()  # the file says why, too
    assert load_pipeline_config(out).sensor.static_share == 0.0  # the config's prior


def test_several_frames_write_the_measured_static_share(tmp_path, capsys):
    import tomllib

    folder = _plate(tmp_path, "kinect_v2", 0.6)
    out = tmp_path / "sensor.toml"
    assert main(["camera-check", "--scene", str(folder), "--out", str(out)]) == 0
    assert "not measured" not in capsys.readouterr().out
    share = tomllib.loads(out.read_text())["sensor"]["static_share"]
    assert 0.0 <= share < 0.5  # time of flight: fresh noise in every frame


@pytest.mark.parametrize(("out", "said"), [("missing/sensor.toml", "does not exist"),
                                           (".", "is a folder")])
def test_a_bad_out_is_refused_before_measuring(tmp_path, capsys, monkeypatch, out, said):
    monkeypatch.chdir(tmp_path)
    folder = _plate(tmp_path, "kinect_v2", 0.6)
    assert main(["camera-check", "--scene", str(folder), "--out", out, "--force"]) == 2
    captured = capsys.readouterr()
    assert said in captured.err and "Traceback" not in captured.err
    assert captured.out == ""  # nothing measured, nothing printed

"""``weldcorr plan`` end to end: sample parts, presets, real files; exit codes 0 and 2."""

from __future__ import annotations

import json

import numpy as np

from cad.camera import default_camera_pose
from weldcorr.cli import main


def test_plan_predicts_and_writes_the_picture(tmp_path, capsys):
    out = tmp_path / "plan"
    rc = main(["plan", "--part", "bracket", "--samples", "5", "--out", str(out), "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["camera"] == "kinect_v2" and data["samples"] == 5
    assert 0.0 <= data["accepted_share"] <= 1.0 and data["in_view_share"] == 1.0
    assert 0 < data["sigma_mm_median"] <= data["sigma_mm_p90"]
    assert data["nominal"]["in_view"] and data["nominal"]["pixels"] > 1000
    assert data["nominal"]["weak_direction"]
    assert json.loads((out / "plan.json").read_text()) == data
    assert (out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_text_names_the_weak_direction_and_advice(capsys):
    rc = main(["plan", "--part", "pipe", "--camera", "d435", "--distance", "1.1",
               "--samples", "3"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "weakest direction: rotation" in text
    assert "0 % predicted accepted" in text and "advice:" in text


def test_plan_from_a_calibration_file_and_gate_limits_from_a_config(tmp_path, capsys):
    calib = tmp_path / "calibration.json"
    T = default_camera_pose((0.8, 0.0, 0.05), 0.7, 40.0, 40.0)
    calib.write_text(json.dumps({"matrix": T.tolist()}))
    config = tmp_path / "pipeline.toml"
    config.write_text("[gates]\nmax_uncertainty_mm = 0.001\n")
    rc = main(["plan", "--part", "flange", "--calibration", str(calib), "--samples", "3",
               "--config", str(config), "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert np.allclose(data["mounting"]["T_base_camera"], T)
    assert data["limits"]["max_uncertainty_mm"] == 0.001
    assert data["accepted_share"] == 0.0 and data["in_view_share"] == 1.0


def test_plan_sweep_ranks_mountings(tmp_path, capsys):
    out = tmp_path / "sweep"
    rc = main(["plan", "--part", "tframe", "--camera", "zivid2_m70", "--sweep",
               "--azimuths", "0,180", "--tilts", "30", "--distances", "0.7,1.0",
               "--samples", "2", "--out", str(out), "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    rows = data["mountings"]
    assert len(rows) == 4
    shares = [r["accepted_share"] for r in rows]
    assert shares == sorted(shares, reverse=True)
    assert {(r["distance_m"], r["azimuth_deg"]) for r in rows} == {
        (0.7, 0.0), (0.7, 180.0), (1.0, 0.0), (1.0, 180.0)}
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"


def test_plan_bad_input_exits_2(tmp_path, capsys):
    cases = [
        (["--part", "bracket", "--camera", "kinect_v3"], "unknown camera preset"),
        (["--part", str(tmp_path / "none.stl")], "no such file"),
        (["--part", "bracket", "--distance", "0.3"], "not wholly in view"),
        (["--part", "bracket", "--calibration", str(tmp_path / "none.json")], "does not exist"),
        (["--part", "bracket", "--sensor", str(tmp_path / "none.toml")], "does not exist"),
        (["--part", "bracket", "--sweep", "--tilts", "x"], "--tilts"),
        (["--part", "bracket", "--samples", "0"], "--samples"),
    ]
    for args, message in cases:
        assert main(["plan", *args]) == 2, args
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (args, err)


def test_plan_with_a_measured_sensor_model(tmp_path, capsys):
    sensor = tmp_path / "sensor.toml"  # as weldcorr camera-check writes it
    sensor.write_text("# weldcorr camera-check: 5 frame(s) of a flat plate at 0.50-0.60 m\n"
                      "[sensor]\ncorrelation_px = 0.00\nnoise_mm = 5.0\nstatic_share = 0.0\n")
    rc = main(["plan", "--part", "bracket", "--camera", "d435", "--sensor", str(sensor),
               "--samples", "2", "--json"])
    assert rc == 0
    noisy = json.loads(capsys.readouterr().out)
    assert noisy["sensor"]["source"] == "measured" and noisy["sensor"]["noise_scale"] > 3
    assert noisy["nominal"]["inflation"] == 1.0  # measured: independent pixels
    rc = main(["plan", "--part", "bracket", "--camera", "d435", "--samples", "2", "--json"])
    assert rc == 0
    preset = json.loads(capsys.readouterr().out)
    assert preset["sensor"]["source"] == "preset" and preset["nominal"]["inflation"] > 10


def test_plan_takes_the_gate_limits_of_a_cell_config(tmp_path, capsys):
    cell = tmp_path / "cell.toml"
    cell.write_text('[parts.bracket]\nmodel = "sample:bracket"\n'
                    '[parts.bracket.pipeline.gates]\nmax_uncertainty_deg = 0.0001\n')
    rc = main(["plan", "--part", "bracket", "--samples", "2", "--config", str(cell), "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["limits"]["max_uncertainty_deg"] == 0.0001 and data["accepted_share"] == 0.0

"""weldcorr.plan.prediction, sweep and inputs on the sample parts and presets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from weldcorr.errors import InputError
from weldcorr.plan.inputs import (
    Limits,
    Tolerance,
    load_part,
    load_preset,
    load_sensor,
    mounting_from_placement,
    preset_sensor,
)
from weldcorr.plan.prediction import Plan, predict, sample_poses
from weldcorr.plan.sweep import Grid, parse_values, sweep


def _plan(part="bracket", preset="kinect_v2", distance=0.7, azimuth=40.0, tilt=40.0,
          samples=6, limits=None) -> Plan:
    p = load_preset(preset)
    return Plan(load_part(part), p, preset_sensor(p), mounting_from_placement(
        distance, azimuth, tilt), Tolerance(50, 15), samples, p.frames, 0, limits or Limits())


def test_the_default_camera_holds_the_bracket_within_the_gates():
    pred, info = predict(_plan())
    assert pred.nominal.in_view and pred.nominal.acceptable
    assert 0.005 < pred.nominal.sigma_mm < 0.14 and pred.nominal.sigma_deg < 0.04
    assert pred.accepted_share == 1.0 and pred.in_view_share == 1.0
    med, p90 = pred.sigma_quantiles("sigma_mm")
    assert med <= p90 and math.isfinite(p90)
    assert info.pixels > 1000
    again, _ = predict(_plan())  # seeded: the same poses, the same figures
    assert [p.sigma_mm for p in again.poses] == [p.sigma_mm for p in pred.poses]


def test_tighter_gate_limits_refuse_what_they_accepted():
    strict = Limits(max_uncertainty_mm=0.001)
    pred, _ = predict(_plan(limits=strict))
    assert pred.accepted_share == 0.0 and pred.in_view_share == 1.0


def test_a_farther_camera_holds_the_part_less_tightly():
    near, _ = predict(_plan(distance=0.7, samples=1))
    far, _ = predict(_plan(distance=1.3, samples=1))
    assert far.nominal.sigma_mm > 1.5 * near.nominal.sigma_mm
    assert far.nominal.pixels < near.nominal.pixels


def test_the_pipe_is_weakest_in_rotation_about_its_own_axis():
    pred, _ = predict(_plan(part="pipe", samples=1))
    V = pred.plan.part.vertices_m
    axis = np.linalg.svd(V - V.mean(axis=0), full_matrices=False)[2][0]  # the long axis
    w = pred.nominal.weak.twist[:3]
    assert "rotation" in pred.nominal.weak.name
    assert abs(w @ axis) / np.linalg.norm(w) > 0.95
    assert not pred.nominal.acceptable  # its sigma is far above the gates'


def test_a_camera_too_near_for_its_range_is_bad_input():
    with pytest.raises(InputError, match="not wholly in view"):
        predict(_plan(distance=0.3))


def test_poses_cover_the_tolerance_range():
    poses = sample_poses(Tolerance(50, 15), 200, 3)
    shifts = np.array([C[:2, 3] for C in poses])
    yaws = np.degrees([math.atan2(C[1, 0], C[0, 0]) for C in poses])
    assert np.abs(yaws).max() <= 15 and np.abs(yaws).max() > 12
    # the yaw turns about the work area's centre, so x/y move by up to 50 mm plus the turn
    assert np.abs(shifts).max() > 0.04


def test_sweep_ranks_mountings_best_first():
    plan = _plan(part="flange", preset="d435", samples=3)
    rows = sweep(plan, Grid((0.0, 180.0), (40.0,), (0.6, 1.2)))
    assert len(rows) == 4
    keys = [(-r.prediction.accepted_share, r.prediction.sigma_quantiles("sigma_mm")[1])
            for r in rows]
    assert keys == sorted(keys)
    near = [r for r in rows if r.distance_m == 0.6]
    far = [r for r in rows if r.distance_m == 1.2]
    assert min(r.prediction.nominal.sigma_mm for r in near) < min(
        r.prediction.nominal.sigma_mm for r in far)
    assert all(r.as_json()["tilt_deg"] == 40.0 for r in rows)


def test_parse_values():
    assert parse_values("0,90,180", "azimuths") == (0.0, 90.0, 180.0)
    assert parse_values("0:315:45", "azimuths") == tuple(float(a) for a in range(0, 360, 45))
    assert parse_values("0.6:0.9:0.15", "distances") == (0.6, 0.75, 0.9)
    for bad in ("a,b", "0:10", "10:0:5", "0:10:0"):
        with pytest.raises(InputError):
            parse_values(bad, "tilts")


def test_measured_sensor_scales_the_preset_noise(tmp_path):
    preset = load_preset("d415")
    sigma = preset.sigma_mm(0.55)
    path = tmp_path / "sensor.toml"
    path.write_text("# weldcorr camera-check: 5 frame(s) of a flat plate at 0.50-0.60 m\n"
                    f"[sensor]\ncorrelation_px = 3.00\nnoise_mm = {2 * sigma:.5f}\n"
                    "static_share = 0.250\n")
    spec = load_sensor(path, preset, None)
    assert spec.source == "measured" and spec.correlation_px == 3.0
    assert math.isclose(spec.noise_scale, 2.0, rel_tol=1e-3) and spec.static_share == 0.25
    noisy, _ = predict(Plan(load_part("flange"), preset, spec, mounting_from_placement(
        0.7, 200, 30), Tolerance(0, 0), 1, 5))
    plain, _ = predict(Plan(load_part("flange"), preset, preset_sensor(preset),
                            mounting_from_placement(0.7, 200, 30), Tolerance(0, 0), 1, 5))
    assert noisy.nominal.sigma_mm > plain.nominal.sigma_mm
    empty = tmp_path / "empty.toml"
    empty.write_text("[gates]\nmax_uncertainty_mm = 0.2\n")
    with pytest.raises(InputError, match="camera-check"):
        load_sensor(empty, preset, 0.7)


def test_bad_inputs_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="unknown camera preset"):
        load_preset("kinect_v3")
    with pytest.raises(InputError, match="no such file"):
        load_part(str(tmp_path / "none.stl"))
    bad = tmp_path / "bad.stl"
    bad.write_text("not a mesh")
    with pytest.raises(InputError):
        load_part(str(bad))
    with pytest.raises(InputError):
        Tolerance(-1, 15)
    with pytest.raises(InputError):
        mounting_from_placement(0.7, 40, 95)
    with pytest.raises(InputError):
        _plan(samples=0)


def test_marginal_poses_are_those_near_a_limit():
    pred, _ = predict(_plan(samples=4))
    worst_deg = max(p.sigma_deg for p in pred.poses)
    worst_mm = max(p.sigma_mm for p in pred.poses)
    # limits just above the worst pose: all acceptable, all within the fit's margin
    tight, _ = predict(_plan(samples=4, limits=Limits(max_uncertainty_mm=worst_mm * 1.01,
                                                       max_uncertainty_deg=worst_deg * 1.01)))
    assert tight.accepted_share == 1.0 and tight.marginal_share > 0
    loose, _ = predict(_plan(samples=4, limits=Limits(max_uncertainty_mm=worst_mm * 2,
                                                       max_uncertainty_deg=worst_deg * 2)))
    assert loose.accepted_share == 1.0 and loose.marginal_share == 0.0

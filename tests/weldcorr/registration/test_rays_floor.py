"""The spread floor of the ray fit: scaled to the measured sensor noise, and no band trusted
far above the lowest-incidence band."""

from __future__ import annotations

import numpy as np

from tests.weldcorr.registration.synthetic import CAMERA, bracket, vertex_errors, visible
from weldcorr.config.registration import RaysConfig
from weldcorr.registration.rays import (
    MIN_SPREAD_SHARE,
    SENSOR_FLOOR_SHARE,
    band_spread,
    refine_along_rays,
    with_sensor,
)
from weldcorr.registration.surface import MeshSurface
from weldcorr.sensor import SensorModel


def test_the_floor_follows_a_precise_sensor() -> None:
    cfg = RaysConfig()
    assert with_sensor(cfg, None) is cfg
    kinect_like = SensorModel(1.4e-3, 0.5, 1.0, 5000, 5)
    assert with_sensor(cfg, kinect_like).min_sigma_m == cfg.min_sigma_m
    precise = SensorModel(6e-5, 1.4, 1.0, 5000, 1)
    assert with_sensor(cfg, precise).min_sigma_m == SENSOR_FLOOR_SHARE * 6e-5
    assert with_sensor(cfg, precise).min_sigma_m < cfg.min_sigma_m


def test_no_band_far_more_precise_than_the_lowest_incidence_band() -> None:
    rng = np.random.default_rng(3)
    inc = np.concatenate([rng.uniform(0, 40, 500), rng.uniform(62, 66, 500)])
    r = np.concatenate([rng.normal(0, 1e-3, 500), rng.normal(0, 1e-8, 500)])
    sig = band_spread(r, inc, 1e-9)
    assert np.median(sig[:500]) > 5e-4
    assert sig[500:].min() >= MIN_SPREAD_SHARE * np.median(sig[:500]) * 0.999
    # spreads within that share are used as measured
    r2 = np.concatenate([rng.normal(0, 1e-3, 500), rng.normal(0, 0.5e-3, 500)])
    sig2 = band_spread(r2, inc, 1e-9)
    assert 0.35e-3 < np.median(sig2[500:]) < 0.65e-3


def test_clean_points_with_a_low_floor_still_settle() -> None:
    """3 mm off along z, noise-free: the side faces' residuals are zero. With a floor far
    below the top's residuals they would outweigh it and z would look weak and be frozen."""
    mesh = bracket()
    pts, _ = visible(mesh, 30000, 3)
    start = np.eye(4)
    start[2, 3] = 0.003
    T, iterations, converged = refine_along_rays(
        MeshSurface.of(mesh), pts, CAMERA, start, RaysConfig(iterations=3, min_sigma_m=1e-6))
    assert converged and iterations > 3
    assert vertex_errors(mesh.vertices, np.eye(4), T).max() < 2e-6


def test_a_precise_camera_is_predicted_by_its_own_noise_not_the_floor() -> None:
    """20 clouds of one pose with 0.03 mm range noise (structured light): with the floor from
    the sensor model the predicted RMS vertex error matches the scatter of the fits; with the
    configured 0.1 mm floor it is several times too large (about 7 here)."""
    from weldcorr.registration.geometry import transform
    from weldcorr.registration.rays import information_along_rays
    from weldcorr.registration.uncertainty import from_information

    mesh = bracket()
    surface, plain = MeshSurface.of(mesh), RaysConfig()
    cfg = with_sensor(plain, SensorModel(3e-5, 0.0, 1.0, 5000, 1))
    errs, pred, pred_plain = [], [], []
    for seed in range(20):
        pts, _ = visible(mesh, 4000, seed, noise_m=3e-5)
        T, _, _ = refine_along_rays(surface, pts, CAMERA, np.eye(4), cfg)
        errs.append(np.sqrt(np.mean(vertex_errors(mesh.vertices, np.eye(4), T) ** 2)))
        V = transform(T, mesh.vertices)
        pred.append(from_information(information_along_rays(surface, pts, CAMERA, T, cfg),
                                     surface.centre, V).vertex_rms_mm * 1e-3)
        pred_plain.append(from_information(
            information_along_rays(surface, pts, CAMERA, T, plain), surface.centre,
            V).vertex_rms_mm * 1e-3)
    measured = float(np.sqrt(np.mean(np.square(errs))))
    assert 0.7 < measured / float(np.mean(pred)) < 1.3, (measured, np.mean(pred))
    assert float(np.mean(pred_plain)) > 2 * measured

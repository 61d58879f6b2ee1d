"""The fitness-peak probes: a fit the data hold is a peak of fitness along its weakest
directions; one that slid along the part's length is not, and the probe says which way is up."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tests.weldcorr.registration.synthetic import scene_of, visible
from weldcorr.config.registration import RegistrationConfig
from weldcorr.model_view import ModelView
from weldcorr.neighbours import NearestIndex
from weldcorr.observation import Observation
from weldcorr.registration import align
from weldcorr.registration.geometry import translation
from weldcorr.registration.peak import fitness_peak, moved_along, probe_fit, rms_motion
from weldcorr.registration.quality import (
    constraint_of_fit,
    fitness_rmse,
    inlier_mask,
    inlier_share,
)
from weldcorr.registration.result import Constraint, FitnessPeak

TOL = 0.003  # the default fitness tolerance


@pytest.fixture(scope="module")
def bar():
    """A 300 x 40 x 20 mm bar: only its two small end faces hold it along x (its length)."""
    mesh = trimesh.creation.box((0.3, 0.04, 0.02))
    mesh.apply_translation((0.0, 0.0, 0.01))
    P, N = visible(mesh, 12000, seed=3)
    Q = scene_of(mesh, np.eye(4), seed=4, noise_m=0.0003)
    return P, N, NearestIndex(Q)


def _probe(P, N, tree, T, steps=(0.004, 0.008), directions=2) -> tuple[FitnessPeak, Constraint]:
    fitness, _, inliers, _ = fitness_rmse(P, N, tree, T, TOL)
    c = constraint_of_fit(P, N, T, inliers, 0.001)
    peak = fitness_peak(lambda T2: fitness_rmse(P, N, tree, T2, TOL)[0], T, fitness, c,
                        P @ T[:3, :3].T + T[:3, 3], steps, directions)
    return peak, c


def test_moved_along_translates_and_rotates_about_the_centre():
    T = translation(np.array([0.1, 0.0, 0.0]))
    moved = moved_along(T, np.array([0, 0, 0, 1.0, 0, 0]), 0.004, np.zeros(3), 0.1)
    np.testing.assert_allclose(moved[:3, 3], [0.104, 0.0, 0.0], atol=1e-12)
    centre = np.array([0.8, 0.0, 0.05])
    turned = moved_along(np.eye(4), np.array([0, 0, 1.0, 0, 0, 0]), 0.01, centre, 0.1)
    np.testing.assert_allclose(turned[:3, :3] @ centre + turned[:3, 3], centre, atol=1e-12)
    angle = np.arccos((np.trace(turned[:3, :3]) - 1) / 2)
    assert angle == pytest.approx(0.1)  # 10 mm at a 100 mm radius


def test_the_true_pose_is_a_peak(bar):
    P, N, tree = bar
    peak, c = _probe(P, N, tree, np.eye(4), directions=6)
    assert c.weak == ()
    assert peak.checked and peak.gain < -0.005, peak  # every probe, every direction, lowers it


def test_a_probe_moves_the_points_by_its_step(bar):
    P, _, _ = bar
    centre = P.mean(axis=0)
    roll = np.array([1.0, 0, 0, 0, 0, 0])  # about the bar's long axis: points near it move little
    per_unit = rms_motion(P, roll, centre, 0.09)
    T = moved_along(np.eye(4), roll, 0.004 / per_unit, centre, 0.09)
    moved = P @ T[:3, :3].T + T[:3, 3]
    assert np.sqrt(np.mean(np.sum((moved - P) ** 2, axis=1))) == pytest.approx(0.004, rel=0.02)


def test_a_fit_slid_along_the_length_is_not_a_peak_and_the_probe_points_back(bar):
    P, N, tree = bar
    slid = translation(np.array([0.006, 0.0, 0.0]))
    peak, c = _probe(P, N, tree, slid)
    assert peak.gain > 0.005, peak
    assert peak.direction == "translation along x"
    u = c.eigenvectors[:, 0]
    moved = P @ slid[:3, :3].T + slid[:3, 3]
    assert rms_motion(moved, u, c.centre_m, c.radius_m) == pytest.approx(1.0)  # a translation
    back = moved_along(slid, u, peak.step_m, c.centre_m, c.radius_m)
    assert abs(back[0, 3]) < 0.006  # the probe that raised fitness moved the bar back


def test_align_reports_the_peak_and_no_probes_when_switched_off(bar):
    P, N, tree = bar
    cfg = RegistrationConfig(global_init={"mode": "never"})
    result = align(ModelView(P, N), Observation(tree.data), cfg)
    assert result.peak.checked and result.peak.gain < 0.0
    off = align(ModelView(P, N), Observation(tree.data),
                RegistrationConfig(global_init={"mode": "never"}, peak={"steps_m": ()}))
    assert not off.peak.checked


def test_unknown_when_the_fit_is_not_finite(bar):
    P, N, tree = bar
    _, c = _probe(P, N, tree, np.eye(4))
    peak = fitness_peak(lambda T: 0.9, np.full((4, 4), np.nan), 0.9, c, P, (0.004,), 2)
    assert peak.checked and np.isnan(peak.gain)
    assert np.isnan(fitness_peak(lambda T: 0.9, np.eye(4), 0.9, Constraint.unknown(), P,
                                 (0.004,), 2).gain)
    assert peak.as_json() == {"gain": None, "step_mm": None, "direction": "unknown", "hidden": 0,
                              "probed": 0, "significance": None}


def test_steps_must_be_positive():
    with pytest.raises(ValueError):
        RegistrationConfig(peak={"steps_m": (0.004, -0.002)})


def test_probe_fitness_is_the_reported_fitness(bar):
    P, N, tree = bar
    for dx in (0.0, 0.002, 0.006):
        T = translation(np.array([dx, 0.001, 0.0]))
        assert inlier_share(P, tree, T, TOL) == fitness_rmse(P, N, tree, T, TOL)[0]


def test_probe_fit_counts_the_samples_each_probe_changes(bar):
    """The counts the gates judge the drop by: at the true pose every probe loses samples and
    gains few; along the bar's length (held only by its small end faces) a probe loses far
    fewer than across it, and the counts give the same gain as the shares."""
    P, N, tree = bar
    T = np.eye(4)
    _, _, inliers, _ = fitness_rmse(P, N, tree, T, TOL)
    c = constraint_of_fit(P, N, T, inliers, 0.001)
    moved = P @ T[:3, :3].T + T[:3, 3]
    peak = probe_fit(lambda T2: inlier_mask(P, tree, T2, TOL), T, inliers, c, moved,
                     (0.004, 0.008), 6)
    shares = fitness_peak(lambda T2: inlier_share(P, tree, T2, TOL), T, float(np.mean(inliers)),
                          c, moved, (0.004, 0.008), 6)
    assert peak.probed == len(P) and len(peak.probes) == 6 * 2 * 2
    assert peak.gain == pytest.approx(shares.gain)
    assert all(p.lost > 0 and p.drop > 0 for p in peak.probes), peak.probes
    least = peak.least_significant()
    assert least.significance == min(p.significance for p in peak.probes)
    assert least.direction == "translation along x"  # the bar's length: its weakest direction
    assert peak.as_json()["significance"] == pytest.approx(least.significance)

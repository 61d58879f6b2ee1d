"""Quality gates: every failed gate is listed with its figures; anything non-finite fails closed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from weldcorr.config.gates import GatesConfig
from weldcorr.gates import evaluate
from weldcorr.registration.result import Constraint, RegistrationResult

CENTRE = np.array([0.8, 0.0, 0.05])


def _constraint(values=(0.05, 0.1, 0.2, 0.3, 0.4, 0.5)) -> Constraint:
    return Constraint(tuple(values), np.eye(6), tuple(values), (), 0.1, 0.01)


def _result(T=None, fitness=0.95, rmse_m=0.0006, constraint=None) -> RegistrationResult:
    return RegistrationResult(np.eye(4) if T is None else T, fitness, rmse_m,
                              constraint or _constraint(), "native", 10, False, {}, True, CENTRE)


def _yaw_about_centre(deg: float, shift_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    a = math.radians(deg)
    R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = CENTRE - R @ CENTRE + np.asarray(shift_m)
    return T


def test_good_result_is_accepted():
    verdict = evaluate(_result(_yaw_about_centre(10.0, (0.03, -0.02, 0.0))), GatesConfig())
    assert verdict.accepted and verdict.reasons == ()


def test_translation_is_measured_at_the_part_centre():
    # 15 deg about the part centre 0.8 m from the base origin: C's own translation is ~209 mm,
    # but the part moves 0 mm; the gate must judge the part's motion.
    T = _yaw_about_centre(15.0)
    assert np.linalg.norm(T[:3, 3]) > 0.2
    assert evaluate(_result(T), GatesConfig(max_translation_mm=50)).accepted


def test_every_failed_gate_is_listed_with_figures():
    cfg = GatesConfig(max_translation_mm=50, max_rotation_deg=10, min_fitness=0.8,
                      max_rmse_mm=1.0, min_constraint=0.01)
    weak = Constraint((0.001, 0.1, 0.2, 0.3, 0.4, 0.5), np.eye(6), (0.0,) * 6,
                      ("rotation about x",), 0.1, 0.01)
    res = _result(_yaw_about_centre(20.0, (0.1, 0.0, 0.0)), fitness=0.5, rmse_m=0.002,
                  constraint=weak)
    verdict = evaluate(res, cfg)
    assert not verdict.accepted
    text = " | ".join(map(str, verdict.reasons))
    assert len(verdict.reasons) == 5, text
    assert [r.code for r in verdict.reasons] == ["translation_limit", "rotation_limit", "fitness",
                                                 "rmse", "weakly_constrained"]
    assert verdict.reasons[0].figures == {"value_mm": pytest.approx(100.0), "limit_mm": 50.0}
    assert "translation 100.0 mm" in text and "max 50 mm" in text
    assert "rotation 20.00 deg > max 10 deg" in text
    assert "fitness 0.500 < min 0.8" in text
    assert "inlier RMSE 2.00 mm > max 1 mm" in text
    assert "rotation about x (0.0010)" in text


@pytest.mark.parametrize(
    ("kwargs", "expected", "code"),
    [
        ({"T": np.full((4, 4), np.nan)}, "not a finite 4x4", "no_correction"),
        ({"fitness": float("nan")}, "fitness is not a number", "fitness"),
        ({"rmse_m": float("nan")}, "RMSE is not a number", "rmse"),
        ({"constraint": Constraint.unknown()}, "constraint is unknown", "weakly_constrained"),
        ({"T": np.diag([1.0, 1.0, -1.0, 1.0])}, "not orthonormal", "not_rigid"),
    ],
)
def test_non_finite_or_invalid_figures_fail_closed(kwargs, expected, code):
    verdict = evaluate(_result(**kwargs), GatesConfig())
    assert not verdict.accepted
    assert any(expected in r.message and r.code == code for r in verdict.reasons), \
        verdict.reasons


def test_default_config_is_used_when_none_given():
    assert not evaluate(_result(fitness=0.1)).accepted


def _plate_with_end_faces(n_face: int):
    """A 200 x 200 mm plate whose in-plane position is held only by two 5 mm high end faces."""
    from tests.weldcorr.registration.synthetic import plane_patch

    pts, normals = plane_patch(3000, 1)
    rng = np.random.default_rng(5)
    t, z = rng.uniform(-0.1, 0.1, (2, n_face)), rng.uniform(0.0, 0.005, (2, n_face))
    wall_x = np.column_stack([np.full(n_face, 0.1), t[0], z[0]])
    wall_y = np.column_stack([t[1], np.full(n_face, 0.1), z[1]])
    pts = np.vstack([pts, wall_x, wall_y])
    normals = np.vstack([normals, np.tile([1.0, 0.0, 0.0], (n_face, 1)),
                         np.tile([0.0, 1.0, 0.0], (n_face, 1))])
    return pts, normals


def _judged(pts, normals):
    from weldcorr.config.registration import RegistrationConfig
    from weldcorr.registration.quality import constraint_of_fit

    c = constraint_of_fit(pts, normals, np.eye(4), np.ones(len(pts), bool),
                          RegistrationConfig().quality.weak_constraint)
    return c, evaluate(_result(constraint=c), GatesConfig())


def test_default_threshold_accepts_end_faces_with_half_a_percent_of_the_points():
    # On the ±150 mm scenes a large yaw hides most end faces: normalized information 0.002-0.01
    # along the part, errors below 1 mm. The default must accept that ...
    c, verdict = _judged(*_plate_with_end_faces(15))
    assert 0.001 < c.min_eigenvalue < 0.01
    assert verdict.accepted, verdict.reasons


def test_default_threshold_rejects_a_cylinder_about_its_axis():
    # ... and still reject a surface that slides freely (the sample pipe).
    from tests.weldcorr.registration.synthetic import cylinder_section

    c, verdict = _judged(*cylinder_section(3000, 1))
    assert not verdict.accepted
    assert any("rotation about x" in r.message and "translation along x" in r.message
               for r in verdict.reasons)
    assert set(c.weak) == {"rotation about x", "translation along x"}


def test_free_space_gate_rejects_a_pose_the_camera_sees_through():
    cfg = GatesConfig()
    assert evaluate(_result(), cfg, free_space=0.02).accepted
    verdict = evaluate(_result(), cfg, free_space=0.083)
    assert not verdict.accepted
    assert [(r.code, r.message) for r in verdict.reasons] == [
        ("see_through", "the camera sees through 8.3 % of the part where the pose puts it "
                        "(> max 5 %)")]
    # not checked (no organized frame, calibration or mesh): the gate does not apply
    assert evaluate(_result(), cfg, free_space=None).accepted
    assert evaluate(_result(), cfg, free_space=float("nan")).accepted
    assert not evaluate(_result(), GatesConfig(max_free_space=0.01), free_space=0.02).accepted


def test_peak_gate_refuses_a_fit_that_a_probe_improves():
    from dataclasses import replace

    from weldcorr.registration.result import FitnessPeak

    held = replace(_result(), peak=FitnessPeak(-0.012, 0.004, "translation along x"))
    assert evaluate(held, GatesConfig()).accepted
    slid = replace(_result(), peak=FitnessPeak(0.0063, -0.008, "translation along x"))
    verdict = evaluate(slid, GatesConfig())
    assert not verdict.accepted and len(verdict.reasons) == 1
    assert "not a peak of fitness" in verdict.reasons[0].message
    assert verdict.reasons[0].code == "not_a_peak"
    text = verdict.reasons[0].message
    assert "8 mm" in text and "translation along x" in text
    assert "+0.0063" in text and "at least 0.001" in text
    flat = replace(_result(), peak=FitnessPeak(0.0, 0.008, "rotation about z"))
    assert not evaluate(flat, GatesConfig()).accepted  # a probe that loses nothing: not held
    barely = replace(_result(), peak=FitnessPeak(-0.0005, 0.004, "translation along x"))
    assert not evaluate(barely, GatesConfig()).accepted
    assert evaluate(barely, GatesConfig(min_fitness_drop=0.0)).accepted  # the threshold is read
    assert not evaluate(flat, GatesConfig(min_fitness_drop=0.0)).accepted  # 0: strictly lower
    unknown = evaluate(replace(_result(), peak=FitnessPeak.unknown()), GatesConfig())
    assert not unknown.accepted and "fitness peak is unknown" in unknown.reasons[0].message
    assert evaluate(replace(_result(), peak=FitnessPeak.not_checked()), GatesConfig()).accepted


def test_uncertainty_gate_refuses_a_pose_the_data_hold_too_loosely():
    from dataclasses import replace

    from weldcorr.registration.uncertainty import Uncertainty

    cfg = GatesConfig(max_uncertainty_mm=0.15, max_uncertainty_deg=0.06)
    tight = replace(_result(), uncertainty=Uncertainty(0.02, 0.08, 0.11))
    assert evaluate(tight, cfg).accepted
    loose = evaluate(replace(_result(), uncertainty=Uncertainty(0.071, 0.22, 0.29)), cfg)
    assert not loose.accepted and len(loose.reasons) == 1
    assert loose.reasons[0].message.startswith("uncertain:")
    assert loose.reasons[0].code == "uncertain"
    assert "0.220 mm RMS over the part (max 0.15 mm)" in loose.reasons[0].message
    assert "0.071 deg (max 0.06 deg)" in loose.reasons[0].message
    only_mm = evaluate(replace(_result(), uncertainty=Uncertainty(0.02, 0.16, 0.2)), cfg)
    assert not only_mm.accepted and "deg" not in only_mm.reasons[0].message
    assert evaluate(replace(_result(), uncertainty=Uncertainty(0.02, 0.16, 0.2)),
                    GatesConfig(max_uncertainty_mm=0.2)).accepted  # the limit is read
    free = evaluate(replace(_result(), uncertainty=Uncertainty(math.inf, math.inf, math.inf)), cfg)
    assert not free.accepted and "do not hold every direction" in free.reasons[0].message
    assert free.reasons[0].code == "unheld"
    unknown = evaluate(replace(_result(), uncertainty=Uncertainty.unknown()), cfg)
    assert not unknown.accepted and "uncertainty of the correction is unknown" in [
        r.message for r in unknown.reasons]
    # not computed (no mesh or no camera: no fit along the rays): the gate does not apply
    assert evaluate(replace(_result(), uncertainty=Uncertainty.not_checked()), cfg).accepted


def test_uncertain_only_names_a_refusal_that_more_frames_may_lift():
    from dataclasses import replace

    from weldcorr.registration.uncertainty import Uncertainty

    cfg = GatesConfig(max_uncertainty_mm=0.15, max_uncertainty_deg=0.06, max_free_space=0.05)
    loose = Uncertainty(0.071, 0.22, 0.29)
    only = evaluate(replace(_result(), uncertainty=loose), cfg)
    assert not only.accepted and only.uncertain_only
    assert evaluate(replace(_result(), uncertainty=Uncertainty(0.02, 0.08, 0.11)), cfg
                    ).uncertain_only is False  # accepted: nothing to lift
    # another gate failing as well, or a figure that is not finite: more frames are no cure
    also_fitness = evaluate(replace(_result(fitness=0.3), uncertainty=loose), cfg)
    assert len(also_fitness.reasons) == 2 and not also_fitness.uncertain_only
    seen_through = evaluate(replace(_result(), uncertainty=loose), cfg, free_space=0.2)
    assert len(seen_through.reasons) == 2 and not seen_through.uncertain_only
    for u in (Uncertainty(math.inf, math.inf, math.inf), Uncertainty.unknown()):
        v = evaluate(replace(_result(), uncertainty=u), cfg)
        assert not v.accepted and not v.uncertain_only


def _partly_hidden(fitness: float, visible: float, hidden: float) -> RegistrationResult:
    import dataclasses

    return dataclasses.replace(_result(fitness=fitness), visible_fitness=visible,
                               hidden_share=hidden)


def test_fitness_behind_a_clamp_is_judged_over_what_the_camera_can_see():
    # a correct structured-light fit with 18 % of its samples behind a clamp: 0.62 over all,
    # 0.75 over the visible ones
    res = _partly_hidden(0.62, 0.75, 0.18)
    assert evaluate(res, GatesConfig()).accepted
    off = evaluate(res, GatesConfig(max_hidden_share=0.0))
    assert [r.code for r in off.reasons] == ["fitness"]
    # visible samples matched too poorly: refused, saying over what share it was judged
    low = evaluate(_partly_hidden(0.55, 0.66, 0.18), GatesConfig())
    assert [r.code for r in low.reasons] == ["fitness"]
    assert low.reasons[0].figures["hidden_share"] == 0.18
    assert "82 %" in low.reasons[0].message


def test_a_part_half_hidden_is_judged_over_all_its_samples():
    # half behind a panel: whatever the visible half matches, the fitness over all counts
    res = _partly_hidden(0.46, 0.92, 0.5)
    verdict = evaluate(res, GatesConfig())
    assert [r.code for r in verdict.reasons] == ["fitness"]
    assert "hidden_share" not in verdict.reasons[0].figures
    # just over the share: the same
    assert not evaluate(_partly_hidden(0.6, 0.85, 0.26), GatesConfig()).accepted
    # a non-finite visible fitness falls back to the fitness (which fails closed when NaN)
    assert not evaluate(_partly_hidden(float("nan"), 0.9, 0.1), GatesConfig()).accepted
    assert not evaluate(_partly_hidden(0.6, float("nan"), 0.1), GatesConfig()).accepted

"""Gates that follow the capture's measured noise ("auto" limits) and the advice on refusals."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from weldcorr.advice import advise
from weldcorr.config.gates import GatesConfig
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.gate_limits import GateLimits, effective_noise_mm
from weldcorr.gates import evaluate
from weldcorr.reasons import Advice, Reason, ReasonCode
from weldcorr.registration.result import Constraint, FitnessPeak, Probe, RegistrationResult
from weldcorr.registration.uncertainty import Uncertainty
from weldcorr.sensor import SensorModel

CENTRE = np.array([0.8, 0.0, 0.05])


def _sensor(noise_mm: float, frames: int = 5, static: float | None = 0.0,
            inflation: float = 1.0, by_range=((0.9, 0.0012),)) -> SensorModel:
    return SensorModel(noise_mm * 1e-3, 0.5, inflation, 5000, frames,
                       static_share=static, noise_by_range=by_range)


KINECT = _sensor(1.35)  # the Kinect v2 at 0.7 m, 5 frames
ZIVID = _sensor(0.06, frames=1, static=None, inflation=1.0)  # structured light, one frame
STEREO = _sensor(3.0, static=0.45, inflation=24.0)  # a far active stereo camera


def _result(rmse_m=0.0004, constraint=None, peak=None, uncertainty=None) -> RegistrationResult:
    c = constraint or Constraint((0.05, 0.1, 0.2, 0.3, 0.4, 0.5), np.eye(6), (0.1,) * 6, (),
                                 0.1, 0.001, n_points=3000, centre_m=CENTRE)
    return RegistrationResult(np.eye(4), 0.95, rmse_m, c, "native", 10, False, {}, True, CENTRE,
                              peak or FitnessPeak.not_checked(),
                              uncertainty or Uncertainty.not_checked())


def _peak(*probes: tuple[int, int], probed: int = 3000) -> FitnessPeak:
    ps = tuple(Probe(0.004 * (-1) ** i, "rotation about z", lost, gained)
               for i, (lost, gained) in enumerate(probes))
    worst = max(ps, key=lambda p: -p.drop)
    return FitnessPeak(-worst.drop / probed, worst.step_m, worst.direction, probed=probed,
                       probes=ps)


def test_defaults_are_auto_and_explicit_values_still_apply():
    cfg = GatesConfig()
    assert (cfg.max_rmse_mm, cfg.min_constraint, cfg.min_fitness_drop) == ("auto",) * 3
    fixed = GatesConfig(max_rmse_mm=1.0, min_constraint=0.002, min_fitness_drop=0.001)
    for sensor in (None, KINECT, ZIVID, STEREO):
        lim = GateLimits.of(fixed, sensor, 1000)
        assert (lim.max_rmse_mm, lim.min_constraint, lim.min_fitness_drop) == (1.0, 0.002, 0.001)
    # a pipeline config file may spell them either way
    assert PipelineConfig.model_validate({"gates": {"max_rmse_mm": "auto"}}).gates == cfg
    with pytest.raises(ValueError):
        GatesConfig(max_rmse_mm="tight")
    with pytest.raises(ValueError):
        GatesConfig(min_fitness_drop=1.5)


def test_without_a_sensor_model_auto_is_the_fixed_limits_of_before():
    lim = GateLimits.of(GatesConfig(), None, 2000)
    assert (lim.max_rmse_mm, lim.min_constraint, lim.min_fitness_drop) == (2.5, 0.001, None)


def test_rmse_limit_follows_the_measured_noise():
    cfg = GatesConfig()
    assert GateLimits.of(cfg, KINECT).max_rmse_mm == 2.5  # 2 x 1.35 mm, capped
    assert GateLimits.of(cfg, ZIVID).max_rmse_mm == pytest.approx(1.0)  # the floor
    assert GateLimits.of(cfg, _sensor(0.8)).max_rmse_mm == pytest.approx(1.6)
    precise = _result(rmse_m=0.0012)  # 1.2 mm: fine for a Kinect, not for a 0.06 mm camera
    assert evaluate(precise, cfg, sensor=KINECT).accepted
    v = evaluate(precise, cfg, sensor=ZIVID)
    assert [r.code for r in v.reasons] == [ReasonCode.RMSE]
    assert v.reasons[0].figures["limit_mm"] == pytest.approx(1.0)
    assert v.reasons[0].figures["noise_mm"] == pytest.approx(0.06)
    assert Advice.CHECK_CALIBRATION in v.reasons[0].advice


def test_constraint_limit_falls_for_a_camera_that_holds_the_part_tightly():
    cfg = GatesConfig()
    assert GateLimits.of(cfg, KINECT, 3000).min_constraint == 0.001
    assert GateLimits.of(cfg, STEREO, 3000).min_constraint == 0.001  # never above the fixed one
    assert GateLimits.of(cfg, ZIVID, 3000).min_constraint == cfg.constraint_floor
    mid = _sensor(0.4, frames=1, static=None)
    expected = 0.001 * (effective_noise_mm(mid) / 0.55) ** 2
    assert GateLimits.of(cfg, mid, 3000).min_constraint == pytest.approx(expected)
    # fewer matched samples carry less information: the limit rises with 1 / n
    assert GateLimits.of(cfg, mid, 2000).min_constraint == pytest.approx(1.5 * expected)
    weak = Constraint((0.0005, 0.1, 0.2, 0.3, 0.4, 0.5), np.eye(6), (0.1,) * 6, (), 0.1, 0.001,
                      n_points=3000, centre_m=CENTRE)
    assert not evaluate(_result(constraint=weak), cfg, sensor=KINECT).accepted
    assert evaluate(_result(rmse_m=0.0001, constraint=weak), cfg, sensor=ZIVID).accepted
    pipe = replace(weak, eigenvalues=(0.00004, 0.1, 0.2, 0.3, 0.4, 0.5))
    # below the floor: always weak
    v = evaluate(_result(rmse_m=0.0001, constraint=pipe), cfg, sensor=ZIVID)
    assert [r.code for r in v.reasons] == [ReasonCode.WEAKLY_CONSTRAINED]
    assert v.reasons[0].advice[0] is Advice.OTHER_ANGLE


def test_effective_noise_averages_only_what_changes_between_frames():
    assert effective_noise_mm(None) is None
    assert effective_noise_mm(_sensor(1.0, frames=4)) == pytest.approx(0.5)
    assert effective_noise_mm(_sensor(1.0, frames=4, static=1.0)) == pytest.approx(1.0)
    assert effective_noise_mm(_sensor(1.0, frames=1, inflation=4.0)) == pytest.approx(2.0)


def test_probe_significance_counts_the_samples_that_changed():
    assert Probe(0.004, "x", 9, 0).significance == pytest.approx(3.0)
    assert Probe(0.004, "x", 30, 21).significance == pytest.approx(9 / math.sqrt(51))
    assert Probe(0.004, "x", 0, 0).significance == 0.0
    assert Probe(0.004, "x", 1, 5).drop == -4


def test_peak_gate_judges_the_drop_against_its_count_noise():
    cfg = GatesConfig()
    # a precise camera: 5 samples lost, none gained on every probe; 0.0017 of 3000 samples,
    # 2.2 standard deviations: held
    held = _result(peak=_peak((5, 0), (6, 0), (8, 0), (9, 1)))
    assert evaluate(held, cfg).accepted
    # a noisy camera: the same net 5 of 3000 with 40 samples changing either way: not held
    loose = _result(peak=_peak((25, 20), (30, 10), (40, 5), (35, 2)))
    v = evaluate(loose, cfg)
    assert [r.code for r in v.reasons] == [ReasonCode.NOT_A_PEAK]
    f = v.reasons[0].figures
    assert (f["lost"], f["gained"], f["probed"]) == (25, 20, 3000)
    assert f["significance"] == pytest.approx(5 / math.sqrt(45))
    assert "loses 25 and gains 20 of 3000 samples" in v.reasons[0].message
    assert v.reasons[0].advice[0] is Advice.OTHER_ANGLE
    assert "rotation about z" in v.reasons[0].help
    # a probe that gains, or one that changes nothing: refused whatever the significance
    assert not evaluate(_result(peak=_peak((0, 4), (9, 0))), cfg).accepted
    assert not evaluate(_result(peak=_peak((0, 0), (9, 0))), GatesConfig(
        peak_significance=0.0)).accepted
    # the significance limit is read
    assert evaluate(loose, GatesConfig(peak_significance=0.5)).accepted
    # an explicit min_fitness_drop applies the fixed rule to the largest gain, as before
    assert not evaluate(held, GatesConfig(min_fitness_drop=0.002)).accepted
    assert evaluate(loose, GatesConfig(min_fitness_drop=0.001)).accepted
    # a peak without counts (probes measured as shares): the fixed 0.001
    shares = _result(peak=FitnessPeak(-0.0005, 0.004, "translation along x"))
    assert not evaluate(shares, cfg).accepted


def _uncertain(sensor, mm=0.3, deg=0.05) -> Reason:
    v = evaluate(_result(rmse_m=0.0001, uncertainty=Uncertainty(deg, mm, 2 * mm)), GatesConfig(),
                 sensor=sensor)
    assert [r.code for r in v.reasons] == [ReasonCode.UNCERTAIN]
    return v.reasons[0]


def test_an_uncertain_refusal_says_what_would_help():
    far = _uncertain(_sensor(1.7, by_range=((1.0, 0.0012), (1.2, 0.0018))))
    assert far.advice == (Advice.MORE_FRAMES, Advice.NEARER_CAMERA)
    assert "10 frames instead of 5" in far.help and "1.80 mm at 1.20 m" in far.help
    # a time-of-flight camera whose noise hardly changes over the part's depth: not nearer
    tof = _uncertain(_sensor(1.45, by_range=((0.7, 0.00140), (0.9, 0.00148))))
    assert tof.advice == (Advice.MORE_FRAMES,)
    # far noisier than the reference: nearer, whatever the quartiles say
    assert Advice.NEARER_CAMERA in _uncertain(STEREO).advice
    assert "what would help: more frames" in far.text
    # noise the same in every frame: more frames would not help, a nearer camera would
    static = _uncertain(_sensor(3.0, static=0.95, inflation=20.0))
    assert static.advice == (Advice.NEARER_CAMERA,)
    # precise pixels, noise fixed in every frame: only another angle helps
    precise = _uncertain(_sensor(0.1, static=1.0))
    assert precise.advice == (Advice.OTHER_ANGLE,)
    # one frame whose noise was never compared over frames: more frames may average it
    assert Advice.MORE_FRAMES in _uncertain(ZIVID).advice
    # only the rotation over its limit: another angle as well
    assert Advice.OTHER_ANGLE in _uncertain(KINECT, mm=0.1, deg=0.06).advice


def test_every_refusal_carries_advice_in_json_and_text():
    v = evaluate(replace(_result(rmse_m=0.003), fitness=0.3, T=np.full((4, 4), np.nan)),
                 GatesConfig(), free_space=0.5, sensor=KINECT)
    assert v.reasons and all(r.advice and r.help for r in v.reasons)
    for r in v.reasons:
        data = r.as_json()
        assert data["advice"] == [a.value for a in r.advice] and data["help"] == r.help
        back = Reason.from_json(data)
        assert back.advice == r.advice and back.help == r.help
    codes = {r.code: r.advice for r in v.reasons}
    assert codes[ReasonCode.FITNESS] == (Advice.CHECK_PART,)
    assert codes[ReasonCode.SEE_THROUGH] == (Advice.CHECK_PART,)
    # a reason stored before advice existed still loads
    old = Reason.from_json({"code": "fitness", "message": "fitness 0.3 < min 0.7"})
    assert old.advice == () and old.text == old.message
    assert advise(old).advice == (Advice.CHECK_PART,)  # before registration: check the part
    with pytest.raises(ValueError):
        Reason(ReasonCode.FITNESS, "x", advice=("buy_a_new_camera",))


def test_probe_tolerance_follows_the_point_noise():
    from weldcorr.config.registration import PeakConfig
    from weldcorr.gate_limits import point_noise_mm
    from weldcorr.registration.peak import probe_tolerance_m

    auto = PeakConfig()
    assert auto.tolerance_m == "auto"
    assert probe_tolerance_m(auto, 0.003, None) == 0.003  # no noise known: the fitness one
    assert probe_tolerance_m(auto, 0.003, KINECT) == 0.003  # 6 x 0.60 mm, capped
    assert probe_tolerance_m(auto, 0.003, ZIVID) == pytest.approx(0.0015)  # the floor
    mid = _sensor(0.5, frames=1, static=None)
    assert point_noise_mm(mid) == pytest.approx(0.5)
    assert probe_tolerance_m(auto, 0.003, mid) == pytest.approx(0.003)
    assert probe_tolerance_m(auto, 0.003, _sensor(0.3, frames=1)) == pytest.approx(0.0018)
    # correlation does not widen a point's distance from the surface; the frames average it
    assert point_noise_mm(STEREO) == pytest.approx(3.0 * math.sqrt(0.45 + 0.55 / 5))
    assert probe_tolerance_m(PeakConfig(tolerance_m=0.002), 0.003, ZIVID) == 0.002
    with pytest.raises(ValueError):
        PeakConfig(tolerance_m=0.0)

"""Typed refusal reasons: validated when built, JSON round trip, the retry's decision by code."""

import math

import pytest

from weldcorr.reasons import Reason, ReasonCode, codes, messages, uncertain_only


def test_a_reason_is_validated_and_frozen():
    r = Reason("fitness", "fitness 0.500 < min 0.7", {"value": 0.5, "limit": 0.7})
    assert r.code is ReasonCode.FITNESS and str(r) == "fitness 0.500 < min 0.7"
    with pytest.raises(ValueError):
        Reason("no_such_code", "text")
    with pytest.raises(ValueError):
        Reason(ReasonCode.FITNESS, "")
    with pytest.raises(AttributeError):
        r.code = ReasonCode.RMSE  # type: ignore[misc]
    with pytest.raises(TypeError):
        r.figures["value"] = 1.0  # type: ignore[index]


def test_json_form_round_trips_and_writes_non_finite_figures_as_null():
    r = Reason(ReasonCode.NOT_A_PEAK, "not a peak", {"gain": math.nan, "step_mm": 8.0})
    data = r.as_json()
    assert data == {"code": "not_a_peak", "message": "not a peak",
                    "figures": {"gain": None, "step_mm": 8.0}, "advice": [], "help": ""}
    back = Reason.from_json(data)
    assert back.code is r.code and back.message == r.message and math.isnan(back.figures["gain"])


def test_uncertain_only_decides_by_code_on_objects_and_json():
    u = Reason(ReasonCode.UNCERTAIN, "held to 0.2 mm")
    f = Reason(ReasonCode.FITNESS, "fitness 0.4 < min 0.7")
    assert uncertain_only([u]) and uncertain_only([u.as_json()])
    assert not uncertain_only([]) and not uncertain_only([u, f])
    assert not uncertain_only([Reason(ReasonCode.UNHELD, "uncertain: not every direction")])
    assert codes([f.as_json(), u]) == [ReasonCode.FITNESS, ReasonCode.UNCERTAIN]
    assert messages([u, f.as_json(), "stored as text"]) == [u.message, f.message, "stored as text"]

"""weldcorr.reasons.retry_helps: when the cell's retry takes more frames ([retry] when)."""

from typing import get_args

import pytest

from weldcorr.config.cell import RetryConfig
from weldcorr.reasons import RETRY_WHEN, Advice, Reason, ReasonCode, retry_helps


def _uncertain(*advice: Advice) -> Reason:
    return Reason(ReasonCode.UNCERTAIN, "predicted standard error 0.2 mm (max 0.14 mm)",
                  advice=advice)


def test_more_frames_help_retries_only_where_the_advice_is_more_frames():
    frames = _uncertain(Advice.MORE_FRAMES, Advice.OTHER_ANGLE)
    nearer = _uncertain(Advice.NEARER_CAMERA, Advice.OTHER_ANGLE)
    fitness = Reason(ReasonCode.FITNESS, "fitness 0.5 < min 0.7",
                     advice=(Advice.CHECK_PART,))
    assert retry_helps([frames], "more_frames_help")
    assert not retry_helps([nearer], "more_frames_help")
    assert not retry_helps([_uncertain()], "more_frames_help")  # stored without advice
    assert retry_helps([nearer], "uncertain") and retry_helps([_uncertain()], "uncertain")
    for when in RETRY_WHEN:  # never where another gate failed too, nor without a refusal
        assert not retry_helps([frames, fitness], when)
        assert not retry_helps([], when)
    # the JSON form as results are stored and bench rows keep them
    assert retry_helps([frames.as_json()], "more_frames_help")
    assert not retry_helps([nearer.as_json()], "more_frames_help")
    with pytest.raises(ValueError, match="more_frames_help"):
        retry_helps([frames], "always")


def test_the_config_offers_the_policies_the_function_knows():
    assert set(get_args(RetryConfig.model_fields["when"].annotation)) == set(RETRY_WHEN)
    assert RetryConfig().when in RETRY_WHEN
    with pytest.raises(ValueError):
        RetryConfig(when="always")

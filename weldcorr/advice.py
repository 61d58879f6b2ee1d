"""What would help a refused capture: ``advise(reason, result, sensor)`` adds to a refusal reason
the typed advice (``weldcorr.reasons.Advice``) and one line of it in words, decided from the
figures behind the refusal and the capture's sensor model.

- ``uncertain``: ``more_frames`` where more frames average a real part of the noise (the share
  of it that changes between frames; a one-frame camera whose frames were never compared may);
  ``nearer_camera`` where the capture's noise per point is above the Kinect v2's at 0.7 m and
  either grows at least in proportion to the range over the part's depth (triangulating
  cameras: as the range squared) or is over twice that reference; ``other_angle`` where
  neither applies (the pixels are precise, but they do not see what holds the pose) or the
  rotation alone is uncertain.
- ``unheld``, ``weakly_constrained``, ``not_a_peak``: ``other_angle``, naming the direction the
  camera does not see held (the faces that hold it, or clamps out of their way); with a noisy
  capture also ``nearer_camera``.
- ``rmse``: ``check_calibration`` (the scene lies farther from the model than the noise
  explains: calibration, model units or revision), and ``check_part``.
- ``part_missing``, ``fitness``, ``see_through``, ``translation_limit``, ``rotation_limit``,
  ``no_correction``, ``uncertainty_unknown``: ``check_part`` (missing, another part, hidden,
  moved beyond the limits, outside the region of interest).
- ``not_rigid``: ``check_calibration``.
- ``search_cut``: ``check_part`` (a part in place is usually found early), in words also that
  a larger ``global_init.max_search_s`` gives the search more time.
"""

from __future__ import annotations

import dataclasses
import math

from weldcorr.gate_limits import REFERENCE_NOISE_MM, effective_noise_mm
from weldcorr.reasons import Advice, Reason, ReasonCode
from weldcorr.sensor import SensorModel

Code = ReasonCode

#: More frames help where doubling them would leave at most this share of the variance.
MORE_FRAMES_GAIN = 0.8
#: A capture this many times noisier per point than the Kinect v2 at 0.7 m is told to bring
#: the camera nearer whatever its noise does over the part's depth.
NOISY = 2.0

_CHECK_PART = ("check the part: missing, another part, hidden behind something, moved beyond "
               "the limits or outside the region of interest")
_CHECK_CALIBRATION = ("check the camera's calibration and the model (its units, its "
                      "revision): the scene lies farther from the model than the noise explains")


def _frames_help(sensor: SensorModel | None) -> str | None:
    """Why more frames would help, or None where they would hardly average the noise."""
    if sensor is None:
        return "more frames (they average the part of the noise that changes between frames)"
    frames = max(int(sensor.frames), 1)
    if sensor.static_share is None:  # one frame, or frames never compared
        return "more frames (a single frame's noise has not been averaged)"
    s = sensor.static_share
    now, doubled = s + (1 - s) / frames, s + (1 - s) / (2 * frames)
    if now <= 0 or doubled / now > MORE_FRAMES_GAIN:
        return None
    return (f"more frames ({2 * frames} frames instead of {frames} leave "
            f"{100 * doubled / now:.0f} % of the noise variance; {100 * s:.0f} % of it is the "
            "same in every frame)")


def _grows_with_range(sensor: SensorModel) -> bool:
    """Whether the capture's own noise grows at least in proportion to the range (from its
    nearest to its farthest range quartile): then a nearer camera lowers it."""
    by = sensor.noise_by_range
    if len(by) < 2 or by[0][0] <= 0 or by[0][1] <= 0:
        return False
    (z0, s0), (z1, s1) = by[0], by[-1]
    return z1 > z0 and s1 / s0 >= z1 / z0


def _nearer_help(sensor: SensorModel | None) -> str | None:
    """Why a nearer camera would help, or None where the capture's noise is already low or
    hardly changes with the range (a time-of-flight camera within its working range)."""
    eff = effective_noise_mm(sensor)
    if sensor is None or eff is None or eff <= REFERENCE_NOISE_MM:
        return None
    if eff <= NOISY * REFERENCE_NOISE_MM and not _grows_with_range(sensor):
        return None
    far = ""
    if sensor.noise_by_range:
        z, sigma = sensor.noise_by_range[-1]
        far = f", {sigma * 1e3:.2f} mm at {z:.2f} m"
    return (f"a nearer camera (this capture's noise is {sensor.noise_m * 1e3:.2f} mm one "
            f"frame{far}; it grows with the range)")


def _angle_help(direction: str) -> str:
    return (f"another camera angle that sees the faces holding {direction}, or clamps out "
            "of their way")


def _weak_direction(reason: Reason, result) -> str:
    """The direction a reason is about, in words (the weakest of the fit where none is named)."""
    if reason.code is Code.NOT_A_PEAK:
        least = result.peak.least_significant()
        if least is not None:
            return least.direction
        if result.peak.direction not in ("none", "unknown", "not checked"):
            return result.peak.direction
    weak = tuple(result.constraint.weak)
    if weak and weak[0] != "unknown":
        return weak[0]
    from weldcorr.registration.quality import name_direction

    vectors = result.constraint.eigenvectors
    try:
        if math.isfinite(float(vectors[0, 0])):
            return name_direction(vectors[:, 0])
    except (IndexError, TypeError, ValueError):
        pass
    return "the pose's weakest direction"


def _plan(reason: Reason, result, sensor: SensorModel | None) -> list[tuple[Advice, str]]:
    code = reason.code
    if code is Code.UNCERTAIN:
        out = []
        frames, nearer = _frames_help(sensor), _nearer_help(sensor)
        if frames:
            out.append((Advice.MORE_FRAMES, frames))
        if nearer:
            out.append((Advice.NEARER_CAMERA, nearer))
        only_rotation = (reason.figures.get("value_mm", 0.0) <= reason.figures.get(
            "limit_mm", math.inf))
        if not out or only_rotation:
            out.append((Advice.OTHER_ANGLE, _angle_help(_weak_direction(reason, result))))
        return out
    if code in (Code.UNHELD, Code.WEAKLY_CONSTRAINED, Code.NOT_A_PEAK):
        direction = _weak_direction(reason, result)
        if reason.message == "fit constraint is unknown":
            return [(Advice.CHECK_PART, _CHECK_PART)]
        out = [(Advice.OTHER_ANGLE, _angle_help(direction))]
        nearer = _nearer_help(sensor)
        if nearer:
            out.append((Advice.NEARER_CAMERA, nearer))
        return out
    if code is Code.RMSE:
        return [(Advice.CHECK_CALIBRATION, _CHECK_CALIBRATION), (Advice.CHECK_PART, _CHECK_PART)]
    if code is Code.NOT_RIGID:
        return [(Advice.CHECK_CALIBRATION, _CHECK_CALIBRATION)]
    if code is Code.SEARCH_CUT:
        return [(Advice.CHECK_PART, _CHECK_PART + " (or give the global search more time: "
                 "global_init.max_search_s)")]
    return [(Advice.CHECK_PART, _CHECK_PART)]


def advise(reason: Reason, result=None, sensor: SensorModel | None = None) -> Reason:
    """``reason`` with its advice and help (the ones it has are kept where it has some).
    ``result``: the ``RegistrationResult`` judged (None: a refusal before registration)."""
    if reason.advice:
        return reason
    plan = [(Advice.CHECK_PART, _CHECK_PART)] if result is None else _plan(reason, result,
                                                                         sensor)
    return dataclasses.replace(reason, advice=tuple(a for a, _ in plan),
                               help="; or ".join(h for _, h in plan))


__all__ = ["advise"]

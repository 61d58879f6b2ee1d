"""Typed refusal reasons: why the pose core or its quality gates refused a correction.

Each refusal is a ``Reason``: a ``ReasonCode`` that programs decide by (the service's retry,
the benchmarks), a message written for the integrator, and the figures behind it (the measured
value and its limit, in the units their names carry). ``weldcorr align --json`` and the HTTP
responses carry them as ``{"code": ..., "message": ..., "figures": {...}}``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from types import MappingProxyType


class ReasonCode(StrEnum):
    """Why a correction was refused (the values are the JSON ``code`` strings)."""

    #: too few scene points after filtering: the part is missing or outside the region of interest
    PART_MISSING = "part_missing"
    #: the registration gave no finite 4x4 correction
    NO_CORRECTION = "no_correction"
    #: the correction's rotation is not orthonormal with determinant +1
    NOT_RIGID = "not_rigid"
    #: the correction moves the part's centre farther than ``gates.max_translation_mm``
    TRANSLATION_LIMIT = "translation_limit"
    #: the correction turns the part more than ``gates.max_rotation_deg``
    ROTATION_LIMIT = "rotation_limit"
    #: fitness below ``gates.min_fitness``, or not a number
    FITNESS = "fitness"
    #: inlier RMSE above ``gates.max_rmse_mm``, or not a number
    RMSE = "rmse"
    #: a pose direction carries less information than ``gates.min_constraint``, or it is unknown
    WEAKLY_CONSTRAINED = "weakly_constrained"
    #: a probe along a weak direction does not lower fitness enough, or the fit could not be probed
    NOT_A_PEAK = "not_a_peak"
    #: the predicted standard error is over ``gates.max_uncertainty_mm`` / ``_deg`` (more frames
    #: of the same scene may be accepted: the service's retry acts on this code alone)
    UNCERTAIN = "uncertain"
    #: the measured points leave a direction of the pose unheld (infinite predicted error)
    UNHELD = "unheld"
    #: the predicted standard error could not be computed
    UNCERTAINTY_UNKNOWN = "uncertainty_unknown"
    #: the camera sees through more of the part than ``gates.max_free_space`` where the pose puts it
    SEE_THROUGH = "see_through"
    #: the global search stopped at ``global_init.max_search_s`` with starts left untried (a
    #: pose the gates accept may not have been reached)
    SEARCH_CUT = "search_cut"


class Advice(StrEnum):
    """What would help a refused capture (the values are the JSON ``advice`` strings): decided
    by the gates from the figures behind the refusal (``weldcorr.advice``)."""

    #: more frames of the same scene average the part of the noise that changes between frames
    MORE_FRAMES = "more_frames"
    #: the camera's noise grows with the range: a nearer camera (or one less far off) holds the
    #: part more tightly
    NEARER_CAMERA = "nearer_camera"
    #: the camera does not see the faces that hold a direction of the pose (the message names
    #: it): another viewing angle, or clamps out of the way of those faces
    OTHER_ANGLE = "other_angle"
    #: the part is missing, another part, hidden, moved beyond the limits or outside the
    #: region of interest: check the fixture and the part
    CHECK_PART = "check_part"
    #: the scene lies farther from the model than the camera's noise explains: check the
    #: camera's calibration and the model (units, revision)
    CHECK_CALIBRATION = "check_calibration"


def _figure(value: object) -> float | None:
    """A JSON-safe figure: None for NaN / inf."""
    x = float(value)  # type: ignore[arg-type]
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class Reason:
    """One refusal: ``code`` (decide by this), ``message`` (for people), ``figures`` (numbers
    behind it, e.g. ``{"value_mm": 212.3, "limit_mm": 200.0}``). Validated when built."""

    code: ReasonCode
    message: str
    figures: Mapping[str, float] = field(default_factory=dict)
    advice: tuple[Advice, ...] = ()
    help: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "code", ReasonCode(self.code))  # ValueError for an unknown code
        if not isinstance(self.message, str) or not self.message:
            raise ValueError("a refusal reason needs a message")
        figures = {str(k): float(v) for k, v in dict(self.figures).items()}
        object.__setattr__(self, "figures", MappingProxyType(figures))
        advice = tuple(dict.fromkeys(Advice(a) for a in self.advice))  # ValueError: unknown
        object.__setattr__(self, "advice", advice)
        if not isinstance(self.help, str):
            raise ValueError("a refusal reason's help must be text")

    def __str__(self) -> str:
        return self.message

    @property
    def text(self) -> str:
        """The message with what would help (the human text of a refusal)."""
        return f"{self.message}; what would help: {self.help}" if self.help else self.message

    def as_json(self) -> dict:
        """``{"code", "message", "figures", "advice", "help"}``; non-finite figures are written
        as null; ``advice`` the codes of what would help, ``help`` the same in words."""
        return {"code": self.code.value, "message": self.message,
                "figures": {k: _figure(v) for k, v in self.figures.items()},
                "advice": [a.value for a in self.advice], "help": self.help}

    @classmethod
    def from_json(cls, data: Mapping) -> Reason:
        """The inverse of ``as_json`` (a null figure comes back as NaN; a reason stored
        without advice has none)."""
        figures = {k: math.nan if v is None else v for k, v in (data.get("figures") or {}).items()}
        return cls(ReasonCode(data["code"]), str(data["message"]), figures,
                   tuple(data.get("advice") or ()), str(data.get("help") or ""))


def messages(reasons: Iterable[Reason | Mapping | str]) -> list[str]:
    """The messages of ``Reason`` objects, of their JSON form, or of plain strings (results
    stored before reasons had codes)."""
    return [r if isinstance(r, str) else r.message if isinstance(r, Reason) else
            str(r.get("message", "")) for r in reasons]


def codes(reasons: Iterable[Reason | Mapping]) -> list[ReasonCode]:
    """The codes of ``Reason`` objects or of their JSON form."""
    return [r.code if isinstance(r, Reason) else ReasonCode(r["code"]) for r in reasons]


def uncertain_only(reasons: Iterable[Reason | Mapping]) -> bool:
    """Whether a refusal has reasons and every one is ``uncertain``: the correction is held less
    precisely than the limits, and by nothing else (more frames of the same scene may pass)."""
    found = codes(reasons)
    return bool(found) and all(c is ReasonCode.UNCERTAIN for c in found)


#: When the cell's retry takes more frames (``[retry] when``): ``more_frames_help`` where the
#: uncertain refusal's advice includes ``more_frames``; ``uncertain`` on every refusal that is
#: only uncertain.
RETRY_WHEN = ("more_frames_help", "uncertain")


def _advice(reason: Reason | Mapping) -> tuple[Advice, ...]:
    if isinstance(reason, Reason):
        return reason.advice
    return tuple(Advice(a) for a in reason.get("advice") or ())


def retry_helps(reasons: Iterable[Reason | Mapping], when: str) -> bool:
    """Whether the cell's retry takes more frames after a refusal with these ``reasons``
    (``Reason`` objects or their JSON form): refused only as uncertain and, with ``when`` =
    ``more_frames_help``, advised more frames (a reason stored without advice is not).
    ``ValueError`` for a ``when`` not in ``RETRY_WHEN``."""
    if when not in RETRY_WHEN:
        raise ValueError(f"unknown retry policy {when!r}; use one of {', '.join(RETRY_WHEN)}")
    found = list(reasons)
    if not uncertain_only(found):
        return False
    return when == "uncertain" or any(Advice.MORE_FRAMES in _advice(r) for r in found)

"""Request (``...In``) and response (``...Out``) models of the HTTP API."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

#: Largest id a request may name (record ids are SQLite integers, below 2**63).
MAX_ID = 2**62


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CaptureIn(_In):
    frames: int | None = Field(default=None, ge=1, le=50, description="default: camera.frames")


class CaptureOut(BaseModel):
    id: int
    created_at: float = Field(description="UNIX time, s")
    requested_by: str
    source: str
    n_frames: int
    shape: list[int]
    complete: bool = Field(default=True, description="false: the service stopped while its "
                           "frames were written (it cannot be aligned)")
    frames_kept: bool = Field(default=True, description="false: incomplete, or its frames were "
                              "deleted by retention (`purge_reason`; the record stays)")
    purge_reason: str | None = None
    request_id: str | None = Field(default=None, description="the HTTP request that made it")


class AlignmentIn(_In):
    capture_id: int = Field(ge=1, le=MAX_ID)
    part: str | None = Field(default=None, max_length=128, description="default: default_part")


class SendOut(BaseModel):
    id: int
    alignment_id: int
    capture_id: int
    requested_by: str
    started_at: float
    finished_at: float | None
    ok: bool | None
    controller: str
    mode: str
    correction: dict[str, float] = Field(description="x y z mm, a b c deg, as written")
    seq: int | None = Field(description="CORR_SEQ after the write")
    read_back: dict[str, str] | None = Field(description="what the controller read back")
    error: str | None
    step: str | None
    answer: str | None
    provenance: dict[str, Any] | None = Field(
        default=None, description="software, config hash and the alignment's provenance")
    request_id: str | None = Field(default=None, description="the HTTP request that made it")


class AlignmentOut(BaseModel):
    id: int
    capture_id: int
    part: str
    created_at: float
    requested_by: str
    accepted: bool
    send_state: Literal["not_sent", "sending", "sent", "failed"]
    result: dict[str, Any] = Field(description="the `weldcorr align --json` object")
    preview_url: str
    sends: list[SendOut]
    provenance: dict[str, Any] | None = Field(
        default=None, description="software version, config, pipeline, model file and "
        "calibration hashes (SHA-256)")
    request_id: str | None = Field(default=None, description="the HTTP request that made it")


class CycleIn(_In):
    frames: int | None = Field(default=None, ge=1, le=50)
    part: str | None = Field(default=None, max_length=128)
    send: bool = Field(default=False, description="send when the gates accept")


class ReasonOut(BaseModel):
    code: str = Field(description="why, for programs: uncertain, weakly_constrained, not_a_peak, "
                      "see_through, fitness, translation_limit, part_missing, ... "
                      "(docs/pipeline.md#refusal-reasons)")
    message: str = Field(description="why, for people")
    figures: dict[str, float | None] = Field(
        default_factory=dict, description="the figures behind it (value, limit; units in the "
        "names), null where not finite")
    advice: list[str] = Field(
        default_factory=list, description="what would help, for programs: more_frames, "
        "nearer_camera, other_angle, check_part, check_calibration (docs/pipeline.md#advice)")
    help: str = Field(default="", description="what would help, for people")


class RetryRoundOut(BaseModel):
    capture_id: int = Field(description="the capture whose alignment was refused as uncertain")
    alignment_id: int
    reasons: list[ReasonOut] = Field(description="why that alignment was refused")
    frames_added: int = Field(description="frames this round took after it")


class RetryOut(BaseModel):
    capture_id: int = Field(description="the first capture, refused only as uncertain")
    alignment_id: int
    frames_added: int = Field(description="frames taken after it in all rounds; `capture` "
                              "holds them all")
    reasons: list[ReasonOut] = Field(description="why the first alignment was refused")
    rounds: list[RetryRoundOut] = Field(
        default_factory=list, description="each round of more frames, in order (`[retry] "
        "rounds`): the alignment it followed and what it took")


class CycleOut(BaseModel):
    capture: CaptureOut
    alignment: AlignmentOut
    sent: bool
    send: SendOut | None
    note: str
    retry: RetryOut | None = Field(
        default=None, description="set when the first alignment was refused only as uncertain "
        "and `capture` / `alignment` are those with more frames (`[retry]`)")


class HistoryOut(BaseModel):
    data: list[AlignmentOut]
    count: int


class ControllerOut(BaseModel):
    address: str
    reachable: bool
    version: str | None
    checked_at: float | None
    last_ok_read_at: float | None
    values: dict[str, str]
    error: str | None
    variables: list[str] = Field(description="the only variables this service writes")
    mode: str


class StatusOut(BaseModel):
    cell: str
    camera: dict[str, Any]
    controller: ControllerOut
    busy: bool
    parts: list[str]
    default_part: str
    last_correction: SendOut | None
    counts: dict[str, int]
    principal: str
    role: str
    calibration: dict[str, Any] | None = None  # age and last drift check


class HealthOut(BaseModel):
    status: Literal["ok"]
    version: str

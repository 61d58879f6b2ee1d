"""The cell's retry in the camera benchmark: more frames of the same scene when uncertain.

A cycle of the cell (``weldcorr.service.cycle``) whose correction is refused only as uncertain
(``AlignmentResult.uncertain_only``: the uncertainty gate the only one failed, its figures
finite) and, with ``[retry] when = "more_frames_help"``, advised more frames, takes ``[retry]
frames`` more frames of the same scene and aligns all of them together under the ``[retry]``
uncertainty limits (``weldcorr.assembly.retry_pipeline``, every other setting as the first
alignment's), up to ``[retry] rounds`` times while ``should_retry`` the result; the last
alignment is the cycle's result. ``bench.camera_bench`` does the same with ``RetryConfig``'s
defaults. The more frames come from the scene's seed after the first ones
(``cad.scene.write_scene(..., more_frames=...)``: the first frames bit for bit, the stereo and
structured-light pattern the same, new per-frame noise), as the camera would give them;
``MoreFrames`` checks that the first frames are unchanged.

A row keeps the first alignment's figures at its top level (plan's prediction, made for the
preset's frames, is compared with them) and the cycle's in ``final``: the last alignment's
figures (``RESULT_KEYS``), the frames it used, each round's figures in ``rounds``, and the
times: ``retry_ms`` the retry's alignments together, ``total_ms`` / ``total_cached_ms`` the
first alignment's plus the retry's (the cycle's alignment time). ``final_view`` is a row as
the cell ends it, the view the acceptance criteria judge.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from bench.covariance_check import error_twist, mahalanobis
from bench.pose_bench import (
    TARGET_MAX_MM,
    TARGET_MEAN_MM,
    TARGET_ROT_DEG,
    rotation_error_deg,
    vertex_errors_mm,
)
from weldcorr.assembly import retry_pipeline
from weldcorr.config.cell import RetryConfig
from weldcorr.reasons import retry_helps

#: The cell's defaults (``[retry]`` of a cell configuration that does not set it).
RETRY = RetryConfig()
#: The figures of one alignment, at a row's top level (the first) and in ``final`` (the last).
RESULT_KEYS = ("accepted", "in_target", "uncertain_only", "reasons", "mean_mm", "max_mm",
               "rot_deg", "sigma_mm", "sigma_deg", "d2", "total_ms", "total_cached_ms")


def score(res: Any, V_mm: np.ndarray, C_true: np.ndarray, truth_present: bool) -> dict:
    """One alignment's figures against the truth (``RESULT_KEYS``): the errors of the part's
    vertices, in target or not, the predicted sigma and the squared Mahalanobis distance of
    the true error (None without a finite covariance), the reasons, the times."""
    err = vertex_errors_mm(V_mm, C_true, res.correction)
    rot = rotation_error_deg(C_true, res.correction)
    in_target = bool(truth_present and err.mean() <= TARGET_MEAN_MM
                     and err.max() <= TARGET_MAX_MM and rot <= TARGET_ROT_DEG)
    d2 = None
    u = res.uncertainty
    if (u.covariance is not None and u.centre_m is not None
            and np.isfinite(u.covariance).all() and np.isfinite(res.correction).all()):
        try:
            d2 = float(mahalanobis(error_twist(C_true, res.correction, np.asarray(u.centre_m)),
                                   np.asarray(u.covariance))[0])
        except np.linalg.LinAlgError:
            d2 = None
    total = float(res.timings_ms.get("total", math.nan))
    return {"accepted": bool(res.accepted), "in_target": in_target,
            "uncertain_only": bool(res.uncertain_only),
            "reasons": [r.as_json() for r in res.reasons],
            "mean_mm": float(err.mean()), "max_mm": float(err.max()), "rot_deg": float(rot),
            "sigma_mm": float(u.vertex_rms_mm), "sigma_deg": float(u.rotation_deg), "d2": d2,
            "total_ms": total,
            "total_cached_ms": total - float(res.timings_ms.get("model", 0.0))}


def should_retry(res: Any, retry: RetryConfig = RETRY) -> bool:
    """What the cycle retries (``CellCycle.retry_frames``): refused, only as uncertain, and
    retried by ``retry.when`` (``weldcorr.reasons.retry_helps``: with ``more_frames_help`` only
    where the advice is more frames)."""
    return (not res.accepted and bool(res.uncertain_only)
            and retry_helps(res.reasons, retry.when))


class MoreFrames:
    """The scene's camera asked for more frames of the same scene, like a source's ``more``.

    ``render(k)`` renders the scene with ``k`` frames after its first ones and returns all of
    them; the first call renders as many as the retry can ask for (``most``) once. ``take(n)``
    returns the next ``n`` after the first frames and those taken so far. A rendering whose
    first frames differ from ``first`` (the frames the first alignment saw) raises
    ``RuntimeError``: the retry would not be the same scene."""

    def __init__(self, render: Callable[[int], list[np.ndarray]], first: Sequence[np.ndarray],
                 most: int) -> None:
        self._render = render
        self._first = list(first)
        self._most = most
        self._frames: list[np.ndarray] | None = None
        self._taken = 0

    def take(self, n: int) -> list[np.ndarray]:
        if self._frames is None:
            frames = list(self._render(self._most))
            k = len(self._first)
            if len(frames) != k + self._most or not all(
                    np.array_equal(a, b, equal_nan=True)
                    for a, b in zip(frames[:k], self._first, strict=True)):
                raise RuntimeError("more frames: the scene rendered again does not start with "
                                   "the frames of the first alignment")
            self._frames = frames[k:]
        if self._taken + n > len(self._frames):
            raise ValueError(f"more frames: {n} asked, {len(self._frames) - self._taken} left")
        out = self._frames[self._taken:self._taken + n]
        self._taken += n
        return out


def run_retry(first_res: Any, frames: Sequence[np.ndarray], more: MoreFrames,
              align: Callable[[list[np.ndarray], Any], Any], cfg: Any,
              retry: RetryConfig = RETRY) -> list[tuple[int, Any]]:
    """The cycle's rounds after ``first_res`` (the alignment of ``frames`` under ``cfg``):
    while ``should_retry`` the last result, ``retry.frames`` more frames, all
    aligned together by ``align(frames, config)`` under ``retry_pipeline(cfg, retry)``; at
    most ``retry.rounds`` rounds. Returns (frames used, result) per round, none when the first
    result is accepted or refused for another reason."""
    if retry.frames == 0:
        return []
    cfg_retry = retry_pipeline(cfg, retry)
    seen = list(frames)
    last = first_res
    rounds: list[tuple[int, Any]] = []
    for _ in range(retry.rounds):
        if not should_retry(last, retry):
            break
        seen += more.take(retry.frames)
        last = align(seen, cfg_retry)
        rounds.append((len(seen), last))
    return rounds


def final_columns(first: dict, rounds: list[dict], first_frames: int) -> dict:
    """A row's ``final``: the last alignment's figures (the first's when nothing was retried),
    the frames it used, the rounds, the retry's time and the cycle's (module docstring)."""
    last = rounds[-1] if rounds else first
    retry_ms = float(sum(r["total_ms"] for r in rounds))
    return {**{k: last[k] for k in RESULT_KEYS}, "frames": last.get("frames", first_frames),
            "rounds": rounds, "retry_ms": retry_ms,
            "total_ms": first["total_ms"] + retry_ms,
            "total_cached_ms": first["total_cached_ms"] + float(
                sum(r["total_cached_ms"] for r in rounds))}


def final_view(row: dict) -> dict:
    """The row as the cell's cycle ends it: its ``final`` figures over the first alignment's
    (a row of a run without the retry as it is)."""
    return {**row, **row["final"]} if "final" in row else row


def retry_meta(retry: RetryConfig = RETRY) -> dict:
    """The retry settings a run records beside its arguments."""
    return retry.model_dump()


def verdict(row: dict) -> str:
    """ACC (in target), ACC-WRONG (accepted outside it, or an adversarial scene) or ref."""
    if not row["accepted"]:
        return "ref"
    return "ACC" if row["in_target"] and row["set"] != "adversarial" else "ACC-WRONG"


def retry_note(row: dict) -> str:
    """The retry's rounds of a row for the bench's scene line ("" when none)."""
    rounds = row.get("final", {}).get("rounds", [])
    return "".join(f" | {r['frames']} frames {verdict({**row, **r})} mean {r['mean_mm']:.3f} "
                   f"{r['total_ms'] / 1e3:.2f} s" for r in rounds)

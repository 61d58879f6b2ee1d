"""Write a pose correction so that the robot can never act on a half-written or unverified one.

Protocol (both modes), each step named as it appears in :class:`CorrectionError`:

1. ``clear_valid``  write ``FALSE`` into the valid flag, read it back, read the counter;
2. ``read_seq``     the counter must be an INT;
3. ``write``        ``reals``: six REAL writes; ``frame``: one FRAME write (one assignment);
4. ``verify``       read every written variable back and compare within float32 tolerance
                    (plus the controller's printing, at most MAX_PRINT_TOL);
5. ``increment_seq`` write seq + 1 (wrapping to 1 after the INT maximum) and read it back;
6. ``set_valid``    write ``TRUE`` into the valid flag and read it back.

A failure at any step raises :class:`CorrectionError` naming the step, the variable and what the
controller answered; the valid flag stays cleared (after a failure at ``set_valid`` it is cleared
again, best effort). The KRL side waits for ``CORR_VALID`` and a new ``CORR_SEQ`` before applying
the correction with the ``:`` operator (docs/kvp.md).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Literal

from kvp_client import values as kv
from kvp_client.client import KvpClient
from kvp_client.errors import CorrectionError, KvpError, ValueFormatError

logger = logging.getLogger(__name__)

#: Relative spacing of 32-bit floats (2**-23) and the slack allowed on it.
FLOAT32_EPS = 2.0**-23
#: Absolute floor of the comparison (mm or degrees), for values at or near zero.
ABS_TOL = 1e-6
#: When the controller prints fewer digits than float32 carries, accept half a unit of its last
#: printed digit, but never more than this (mm or degrees): coarser print fails verification.
MAX_PRINT_TOL = 5e-3


@dataclass(frozen=True, slots=True)
class Correction:
    """A correction at the robot boundary: translation in mm, KUKA A/B/C rotation in degrees."""

    x_mm: float
    y_mm: float
    z_mm: float
    a_deg: float
    b_deg: float
    c_deg: float

    def __post_init__(self) -> None:
        for name in ("x_mm", "y_mm", "z_mm", "a_deg", "b_deg", "c_deg"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueFormatError(f"correction {name} = {v!r} is not a finite number")

    def as_frame(self) -> kv.Frame:
        return kv.Frame(self.x_mm, self.y_mm, self.z_mm, self.a_deg, self.b_deg, self.c_deg)

    def values(self) -> tuple[float, float, float, float, float, float]:
        return (self.x_mm, self.y_mm, self.z_mm, self.a_deg, self.b_deg, self.c_deg)


@dataclass(frozen=True, slots=True)
class CorrectionVariables:
    """Names of the KRL variables a correction is written to (from the cell configuration)."""

    mode: Literal["reals", "frame"] = "reals"
    x: str = "TRANSLX"
    y: str = "TRANSLY"
    z: str = "TRANSLZ"
    a: str = "ROTATEA"
    b: str = "ROTATEB"
    c: str = "ROTATEC"
    frame: str = "CORR_FRAME"
    valid: str = "CORR_VALID"
    seq: str = "CORR_SEQ"

    def __post_init__(self) -> None:
        if self.mode not in ("reals", "frame"):
            raise ValueError(f"correction mode must be 'reals' or 'frame', not {self.mode!r}")
        names = [self.valid, self.seq]
        names += [self.frame] if self.mode == "frame" else list(self.reals())
        if len({n.upper() for n in names}) != len(names) or not all(names):
            raise ValueError(f"correction variable names must be distinct and non-empty: {names}")

    def reals(self) -> tuple[str, str, str, str, str, str]:
        return (self.x, self.y, self.z, self.a, self.b, self.c)


@dataclass(frozen=True, slots=True)
class CorrectionReport:
    """What was written and read back. ``read_back`` maps each variable to the controller's text."""

    seq: int
    read_back: dict[str, str]
    mode: str
    elapsed_ms: float = 0.0
    sent: dict[str, str] = field(default_factory=dict)


def real_matches(sent: float, read_text: str) -> bool:
    """True when the controller's text equals ``sent`` stored as float32 (within its printing)."""
    got = kv.parse_real(read_text)
    mantissa = read_text.strip().upper().split("E")[0]
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    exponent = int(read_text.strip().upper().split("E")[1]) if "E" in read_text.upper() else 0
    print_tol = 0.5 * 10.0 ** (exponent - decimals)
    # the two errors add up: float32 storage, then the controller's rounding when printing
    tol = max(4 * FLOAT32_EPS * abs(sent), ABS_TOL) + min(print_tol, MAX_PRINT_TOL)
    return abs(got - sent) <= tol


class _Steps:
    """Runs batches of operations, turning every failure into a CorrectionError naming the step."""

    def __init__(self, client: KvpClient) -> None:
        self.client = client
        self.read_back: dict[str, str] = {}

    async def run(self, step: str, ops: list[tuple[str, str | None]]) -> list[str]:
        """Send ``ops`` (name, value or None for a read) as one batch; the read texts, in order.

        Raises CorrectionError on the first failed write, failed or empty read, or lost batch.
        """
        try:
            replies = await self.client.exchange(ops)
        except KvpError as exc:
            first = ops[0][0]
            raise CorrectionError(step, first, _answer(exc), str(exc)) from exc
        texts = []
        for (name, value), reply in zip(ops, replies, strict=True):
            if value is not None:
                if not reply.ok:
                    raise CorrectionError(
                        step,
                        name,
                        reply.value,
                        f"write of {value!r} answered with the failure tail",
                    )
                continue
            if not reply.ok:
                raise CorrectionError(
                    step, name, reply.value, "read answered with the failure tail"
                )
            if reply.value == "":
                raise CorrectionError(
                    step,
                    name,
                    "",
                    "read returned an empty value (not declared "
                    "GLOBAL, or the server lost its link to the controller)",
                )
            self.read_back[name] = reply.value
            texts.append(reply.value)
        return texts

    async def write_verified(self, step: str, name: str, text: str, expect: str) -> str:
        """Write and read back in one batch; the read must equal ``expect`` (case-insensitive)."""
        ops = [(name, text), (name, None)]
        (got,) = await self.run(step, ops)
        if got.strip().upper() != expect:
            raise CorrectionError(step, name, got, f"read back {got!r}, expected {expect!r}")
        return got


def _answer(exc: KvpError) -> str:
    answer = getattr(exc, "answer", None)
    if answer is not None:
        return str(answer)
    return f"no valid answer ({type(exc).__name__})"


async def write_correction(
    client: KvpClient,
    correction: Correction,
    variables: CorrectionVariables | None = None,
) -> CorrectionReport:
    """Write ``correction`` (mm, deg) through ``client`` into ``variables``; verified, fail closed.

    Four batches (each one round trip against a v9 server): clear and check the flag and read the
    counter; write and read back the values; increment the counter; set the flag.
    """
    v = variables or CorrectionVariables()
    async with client.transaction_lock:
        return await _write_correction(client, correction, v)


async def _write_correction(
    client: KvpClient, correction: Correction, v: CorrectionVariables
) -> CorrectionReport:
    steps = _Steps(client)
    t0 = time.perf_counter()
    logger.info("correction start mode=%s %s", v.mode, correction)
    valid_may_be_set = False
    try:
        # 1+2: clear the flag, check it, read the counter (reads are harmless in the same batch)
        valid_text, seq_text = await steps.run(
            "clear_valid", [(v.valid, "FALSE"), (v.valid, None), (v.seq, None)]
        )
        if valid_text.strip().upper() != "FALSE":
            raise CorrectionError("clear_valid", v.valid, valid_text, "read back is not FALSE")
        try:
            seq = kv.parse_int(seq_text)
        except ValueFormatError as exc:
            raise CorrectionError("read_seq", v.seq, seq_text, "not an INT") from exc

        # 3+4: write the values and read every one back
        if v.mode == "frame":
            targets = {v.frame: correction.as_frame().to_krl()}
        else:
            targets = {
                n: kv.format_real(x) for n, x in zip(v.reals(), correction.values(), strict=True)
            }
        ops: list[tuple[str, str | None]] = list(targets.items())
        ops += [(name, None) for name in targets]
        try:
            got = await steps.run("write", ops)
        except CorrectionError as exc:
            if exc.detail.startswith("read"):  # the writes went through, a read-back failed
                raise CorrectionError("verify", exc.variable, exc.answer, exc.detail) from exc
            raise
        if v.mode == "frame":
            _verify_frame(v.frame, correction, got[0])
        else:
            for name, x, text in zip(v.reals(), correction.values(), got, strict=True):
                try:
                    ok = real_matches(x, text)
                except ValueFormatError as exc:
                    raise CorrectionError("verify", name, text, "not a REAL") from exc
                if not ok:
                    raise CorrectionError("verify", name, text, f"read back differs from {x!r}")

        # 5: a new sequence number, checked
        new_seq = seq + 1 if seq < kv.INT_MAX else 1
        await steps.write_verified("increment_seq", v.seq, kv.format_int(new_seq), str(new_seq))
        # 6: only now the flag
        valid_may_be_set = True
        await steps.write_verified("set_valid", v.valid, "TRUE", "TRUE")
    except CorrectionError as exc:
        logger.error(
            "correction FAILED at %s on %s: controller answered %r (%s)",
            exc.step,
            exc.variable,
            exc.answer,
            exc.detail,
        )
        if valid_may_be_set:
            await _clear_best_effort(client, v.valid)
        raise
    except BaseException:
        if valid_may_be_set:
            await _clear_best_effort(client, v.valid)
        raise
    elapsed = (time.perf_counter() - t0) * 1e3
    logger.info("correction done mode=%s seq=%d in %.2f ms", v.mode, new_seq, elapsed)
    return CorrectionReport(new_seq, dict(steps.read_back), v.mode, elapsed, targets)


def _verify_frame(name: str, correction: Correction, got: str) -> None:
    try:
        frame = kv.Frame.parse(got)
    except ValueFormatError as exc:
        raise CorrectionError("verify", name, got, "not a FRAME") from exc
    _, items = kv.parse_struct(got)
    for key, sent in zip("XYZABC", correction.values(), strict=True):
        if not real_matches(sent, items[key]):
            raise CorrectionError(
                "verify",
                f"{name}.{key}",
                got,
                f"{key} read back {getattr(frame, key.lower())!r}, sent {sent!r}",
            )


async def _clear_best_effort(client: KvpClient, valid: str) -> None:
    try:
        await client.write(valid, "FALSE")
    except KvpError as exc:
        logger.error("could not clear %s after a failed correction: %s", valid, exc)

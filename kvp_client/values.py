"""KRL values as text: format for writing, parse what the controller prints.

Writing: INT as decimal digits, REAL as a plain decimal with ``.`` (never an exponent, NaN or Inf,
independent of the locale), BOOL ``TRUE``/``FALSE``, strings in double quotes, ENUM ``#NAME`` and
structures in the write form ``{X 1.5, Y -2.0, ...}``. Parsing accepts what the controller prints:
exponents (``2.22039314E-12``), trailing zeros (``244.000``) and the type prefix of structures
(``{FRAME: X 0.0, ...}``). Positions are mm, orientations degrees (KUKA A about Z, B about Y,
C about X).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields
from decimal import Decimal
from typing import ClassVar, Self

from kvp_client.errors import ValueFormatError

INT_MIN, INT_MAX = -(2**31), 2**31 - 1
#: Largest finite 32-bit float: KRL REAL is single precision.
REAL_MAX = 3.4028234663852886e38

_INT_RE = re.compile(r"[+-]?\d+")
_REAL_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NAME_RE = re.compile(r"[A-Za-z_$][A-Za-z0-9_$]*")


def format_int(value: int) -> str:
    """KRL INT text (32-bit signed)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueFormatError(f"INT value must be int, not {type(value).__name__}")
    if not INT_MIN <= value <= INT_MAX:
        raise ValueFormatError(f"INT value {value} is outside the 32-bit range of KRL INT")
    return str(value)


def parse_int(text: str) -> int:
    """Parse KRL INT text."""
    t = text.strip()
    if not _INT_RE.fullmatch(t):
        raise ValueFormatError(f"not a KRL INT: {text!r}")
    return int(t)


def format_real(value: float) -> str:
    """KRL REAL text: shortest round-trip decimal, ``.`` separator, no exponent; finite only."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueFormatError(f"REAL value must be a number, not {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueFormatError(f"REAL value {v} is not finite (KRL has no NaN/Inf)")
    if abs(v) > REAL_MAX:
        raise ValueFormatError(f"REAL value {v} exceeds the 32-bit float range of KRL REAL")
    text = format(Decimal(repr(v)), "f")
    if "." not in text:
        text += ".0"
    return text


def parse_real(text: str) -> float:
    """Parse KRL REAL text as the controller prints it (exponent and trailing zeros allowed)."""
    t = text.strip()
    if not _REAL_RE.fullmatch(t):
        raise ValueFormatError(f"not a KRL REAL: {text!r}")
    value = float(t)
    if not math.isfinite(value):  # "1E999": KRL has no Inf
        raise ValueFormatError(f"KRL REAL {text!r} is out of range")
    return value


def format_bool(value: bool) -> str:
    """KRL BOOL text."""
    if not isinstance(value, bool):
        raise ValueFormatError(f"BOOL value must be bool, not {type(value).__name__}")
    return "TRUE" if value else "FALSE"


def parse_bool(text: str) -> bool:
    """Parse ``TRUE``/``FALSE`` (case-insensitive, as KRL)."""
    t = text.strip().upper()
    if t == "TRUE":
        return True
    if t == "FALSE":
        return False
    raise ValueFormatError(f"not a KRL BOOL: {text!r}")


def format_string(value: str) -> str:
    """KRL string (CHAR array) text in double quotes; ASCII without quotes or control characters."""
    if not isinstance(value, str):
        raise ValueFormatError(f"string value must be str, not {type(value).__name__}")
    if '"' in value or not value.isascii() or any(ord(c) < 0x20 or ord(c) == 0x7F for c in value):
        raise ValueFormatError(f"string {value!r} must be ASCII without '\"' or control characters")
    return f'"{value}"'


def parse_string(text: str) -> str:
    """Parse a quoted KRL string as read from ``NAME[]``."""
    t = text.strip()
    if len(t) < 2 or t[0] != '"' or t[-1] != '"':
        raise ValueFormatError(f"not a quoted KRL string: {text!r}")
    return t[1:-1]


@dataclass(frozen=True, slots=True)
class KrlEnum:
    """A KRL ENUM value, e.g. ``KrlEnum("T1")`` <-> ``#T1``."""

    name: str

    def __post_init__(self) -> None:
        if not _NAME_RE.fullmatch(self.name):
            raise ValueFormatError(f"not a KRL ENUM name: {self.name!r}")

    def to_krl(self) -> str:
        return f"#{self.name}"

    @classmethod
    def parse(cls, text: str) -> KrlEnum:
        t = text.strip()
        if not t.startswith("#"):
            raise ValueFormatError(f"not a KRL ENUM (missing '#'): {text!r}")
        return cls(t[1:].upper())


_STRUCT_RE = re.compile(r"\{\s*(?:([A-Za-z_$][A-Za-z0-9_$]*)\s*:)?(.*)\}", re.DOTALL)


def parse_struct(text: str) -> tuple[str | None, dict[str, str]]:
    """Split ``{TYPE: K v, K v}`` (prefix optional) into (TYPE or None, {K: v}), keys upper."""
    m = _STRUCT_RE.fullmatch(text.strip())
    if not m:
        raise ValueFormatError(f"not a KRL structure: {text!r}")
    type_name = m.group(1).upper() if m.group(1) else None
    body = m.group(2).strip()
    items: dict[str, str] = {}
    if body:
        for part in body.split(","):
            kv = part.strip().split(None, 1)
            if len(kv) != 2 or not _NAME_RE.fullmatch(kv[0]):
                raise ValueFormatError(f"bad component {part.strip()!r} in {text!r}")
            key = kv[0].upper()
            if key in items:
                raise ValueFormatError(f"component {key} twice in {text!r}")
            items[key] = kv[1].strip()
    return type_name, items


def format_struct(type_name: str | None, items: dict[str, str]) -> str:
    """Inverse of :func:`parse_struct` (write form when ``type_name`` is None)."""
    body = ", ".join(f"{k} {v}" for k, v in items.items())
    return f"{{{type_name}: {body}}}" if type_name else f"{{{body}}}"


class _Struct:
    """Shared format/parse of KRL structures made of REAL (float) and INT (int) components."""

    KRL_TYPE: ClassVar[str]

    def components(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if v is None:
                continue
            out[f.name.upper()] = (
                format_int(v) if f.type in ("int", "int | None") else format_real(v)
            )
        return out

    def to_krl(self) -> str:
        """Write form, all components present (partial aggregates depend on previous state)."""
        return format_struct(None, self.components())

    def to_read_form(self) -> str:
        """The form the controller prints, with the type prefix."""
        return format_struct(self.KRL_TYPE, self.components())

    @classmethod
    def parse(cls, text: str) -> Self:
        """Parse read form (``{FRAME: ...}``) or write form; a prefix, when present, must match."""
        type_name, items = parse_struct(text)
        if type_name is not None and type_name != cls.KRL_TYPE:
            raise ValueFormatError(f"expected a {cls.KRL_TYPE}, got {type_name}: {text!r}")
        kwargs: dict[str, float | int | None] = {}
        known = {f.name.upper(): f for f in fields(cls)}  # type: ignore[arg-type]
        extra = set(items) - set(known)
        if extra:
            raise ValueFormatError(f"unknown {cls.KRL_TYPE} components {sorted(extra)} in {text!r}")
        for key, f in known.items():
            if key not in items:
                if "None" in str(f.type):
                    kwargs[f.name] = None
                    continue
                raise ValueFormatError(f"{cls.KRL_TYPE} component {key} missing in {text!r}")
            raw = items[key]
            kwargs[f.name] = parse_int(raw) if f.type.startswith("int") else parse_real(raw)
        return cls(**kwargs)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueFormatError(f"{self.KRL_TYPE}.{f.name.upper()} = {v} is not finite")


# The structures share their component groups through dataclass inheritance (fields() keeps the
# order: bases first), so each group is declared once.
@dataclass(frozen=True, slots=True)
class _Cartesian(_Struct):
    """X, Y, Z in mm; A, B, C in degrees (A about Z, B about Y, C about X)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    a: float = 0.0
    b: float = 0.0
    c: float = 0.0


@dataclass(frozen=True, slots=True)
class _Configured(_Cartesian):
    """Cartesian plus the status S and turn T (optional)."""

    s: int | None = None
    t: int | None = None


@dataclass(frozen=True, slots=True)
class _RobotAxes(_Struct):
    """Robot axes A1..A6 in degrees (or mm for linear axes)."""

    a1: float = 0.0
    a2: float = 0.0
    a3: float = 0.0
    a4: float = 0.0
    a5: float = 0.0
    a6: float = 0.0


@dataclass(frozen=True)
class _ExternalAxes:
    """External axes E1..E6 (mm or degrees; optional). Mixed in first, so they come last."""

    e1: float | None = None
    e2: float | None = None
    e3: float | None = None
    e4: float | None = None
    e5: float | None = None
    e6: float | None = None


@dataclass(frozen=True, slots=True)
class Frame(_Cartesian):
    """KRL FRAME: x, y, z in mm; a, b, c in degrees (A about Z, B about Y, C about X)."""

    KRL_TYPE: ClassVar[str] = "FRAME"


@dataclass(frozen=True, slots=True)
class Pos(_Configured):
    """KRL POS: a FRAME plus the status S and turn T (optional)."""

    KRL_TYPE: ClassVar[str] = "POS"


@dataclass(frozen=True, slots=True)
class E6Pos(_ExternalAxes, _Configured):
    """KRL E6POS: POS plus external axes E1..E6 (mm or degrees; optional)."""

    KRL_TYPE: ClassVar[str] = "E6POS"


@dataclass(frozen=True, slots=True)
class E6Axis(_ExternalAxes, _RobotAxes):
    """KRL E6AXIS: robot axes A1..A6 and external axes E1..E6 (degrees or mm; E optional)."""

    KRL_TYPE: ClassVar[str] = "E6AXIS"


STRUCT_TYPES: dict[str, type[_Struct]] = {c.KRL_TYPE: c for c in (Frame, Pos, E6Pos, E6Axis)}

KrlValue = bool | int | float | str | KrlEnum | Frame | Pos | E6Pos | E6Axis


def format_value(value: KrlValue) -> str:
    """KRL text for a Python value: bool, int, float, str (quoted), KrlEnum or a structure."""
    if isinstance(value, bool):
        return format_bool(value)
    if isinstance(value, int):
        return format_int(value)
    if isinstance(value, float):
        return format_real(value)
    if isinstance(value, str):
        return format_string(value)
    return value.to_krl()

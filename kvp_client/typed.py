"""Typed calls on top of ``read``/``write``: Python values in, KRL text on the wire."""

from __future__ import annotations

from typing import TypeVar

from kvp_client import values as kv
from kvp_client.values import KrlValue, format_value

__all__ = ["KrlValue", "TypedCalls", "format_value"]

S = TypeVar("S", kv.Frame, kv.Pos, kv.E6Pos, kv.E6Axis)


class TypedCalls:
    """Mixin for a client with ``async read(name) -> str`` and ``async write(name, text)``."""

    async def read(self, name: str, *, timeout_s: float | None = None) -> str:
        raise NotImplementedError

    async def write(self, name: str, value: str, *, timeout_s: float | None = None) -> str:
        raise NotImplementedError

    async def read_int(self, name: str) -> int:
        return kv.parse_int(await self.read(name))

    async def read_real(self, name: str) -> float:
        return kv.parse_real(await self.read(name))

    async def read_bool(self, name: str) -> bool:
        return kv.parse_bool(await self.read(name))

    async def read_string(self, name: str) -> str:
        """Read a CHAR array; pass ``NAME`` or ``NAME[]``."""
        return kv.parse_string(await self.read(name if name.endswith("[]") else name + "[]"))

    async def read_enum(self, name: str) -> kv.KrlEnum:
        return kv.KrlEnum.parse(await self.read(name))

    async def read_struct(self, name: str, cls: type[S]) -> S:
        return cls.parse(await self.read(name))

    async def read_frame(self, name: str) -> kv.Frame:
        return kv.Frame.parse(await self.read(name))

    async def write_value(self, name: str, value: KrlValue) -> str:
        """Write a typed value (bool, int, float, str, KrlEnum, Frame, Pos, E6Pos, E6Axis)."""
        return await self.write(name, format_value(value))

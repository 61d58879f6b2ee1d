"""A small synchronous facade over :class:`KvpClient` for scripts.

It runs the asyncio client on a private event loop (``asyncio.Runner``) in the calling thread, so it
must not be used from inside a running event loop. The loop only runs during a call: keep-alive
reads do not happen between calls, but a connection idle past ``stale_after_s`` is replaced
before use.
"""

from __future__ import annotations

import asyncio
from types import TracebackType
from typing import Any, Self

from kvp_client import values as kv
from kvp_client.client import KvpClient
from kvp_client.correction import (
    Correction,
    CorrectionReport,
    CorrectionVariables,
    write_correction,
)
from kvp_client.typed import KrlValue


class SyncKvpClient:
    """Blocking client: ``with SyncKvpClient("127.0.0.1", 7000) as c: c.read("$OV_PRO")``."""

    def __init__(self, host: str, port: int = 7000, **kwargs: Any) -> None:
        if kwargs.get("keepalive_s"):
            raise ValueError("keepalive_s needs a running event loop; use KvpClient for that")
        self._runner = asyncio.Runner()
        self._client = KvpClient(host, port, **kwargs)

    @property
    def client(self) -> KvpClient:
        return self._client

    def _run(self, coro: Any) -> Any:
        return self._runner.run(coro)

    def connect(self) -> None:
        self._run(self._client.connect())

    def close(self) -> None:
        try:
            self._run(self._client.close())
        finally:
            self._runner.close()

    def __enter__(self) -> Self:
        try:
            self.connect()
        except BaseException:
            self._runner.close()
            raise
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def read(self, name: str, *, timeout_s: float | None = None) -> str:
        return self._run(self._client.read(name, timeout_s=timeout_s))

    def write(self, name: str, value: str, *, timeout_s: float | None = None) -> str:
        return self._run(self._client.write(name, value, timeout_s=timeout_s))

    def write_value(self, name: str, value: KrlValue) -> str:
        return self._run(self._client.write_value(name, value))

    def ping(self) -> str | None:
        return self._run(self._client.ping())

    def read_int(self, name: str) -> int:
        return self._run(self._client.read_int(name))

    def read_real(self, name: str) -> float:
        return self._run(self._client.read_real(name))

    def read_bool(self, name: str) -> bool:
        return self._run(self._client.read_bool(name))

    def read_frame(self, name: str) -> kv.Frame:
        return self._run(self._client.read_frame(name))

    def write_correction(
        self, correction: Correction, variables: CorrectionVariables | None = None
    ) -> CorrectionReport:
        return self._run(write_correction(self._client, correction, variables))

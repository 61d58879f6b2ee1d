"""Asyncio KUKAVARPROXY client.

Rules it keeps (see ``../shared/kvp-protocol.md``):

- every call has a deadline (``timeout_s``); after a timeout, an id or mode mismatch, a malformed
  reply or a cancelled call the connection is closed and the next call opens a fresh one -- it never
  "reads the next reply";
- ids increment and wrap at 65536 and every reply's id is checked;
- a read answering success with an empty value raises :class:`EmptyRead`; a failure tail raises
  :class:`ReadFailed` / :class:`WriteFailed` naming the variable and the value;
- EOF before the first reply of a connection is :class:`ClientLimitReached` (the 10-client limit);
- reconnection with exponential backoff; a connection idle for ``stale_after_s`` (the server drops
  idle clients after 30 s) is replaced before use, and ``keepalive_s`` reads a variable while idle;
- one request in flight per connection (a lock), unless ``pipelining=True``: then requests of many
  tasks share the connection, demultiplexed by id, with at most ``max_in_flight_bytes`` unanswered
  on the wire (the server's 2048-byte read never splits a request). Only for servers that echo ids.

Every write is logged (INFO, logger ``kvp_client.client``: address, id, name, value) before it is
sent; a failure tail or a write left without answer is logged again as a WARNING.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Iterable
from types import TracebackType
from typing import Self

from kvp_client._connection import Connection, Pending, Trace
from kvp_client.errors import (
    ClientLimitReached,
    ConnectionLost,
    EmptyRead,
    KvpError,
    KvpTimeout,
    ReadFailed,
    RemoteProtocolError,
    WriteFailed,
)
from kvp_client.protocol import ID_MODULO, MAX_REQUEST_BYTES, ReadRequest, Reply, WriteRequest
from kvp_client.typed import TypedCalls

logger = logging.getLogger(__name__)


class KvpClient(TypedCalls):
    """Client of one KUKAVARPROXY server (``host``:``port``, default 7000). Times in seconds."""

    def __init__(
        self,
        host: str,
        port: int = 7000,
        *,
        timeout_s: float = 1.0,
        connect_timeout_s: float = 2.0,
        connect_attempts: int = 3,
        backoff_initial_s: float = 0.05,
        backoff_max_s: float = 2.0,
        probe: bool = True,
        stale_after_s: float | None = 25.0,
        keepalive_s: float | None = None,
        keepalive_variable: str = "$OV_PRO",
        pipelining: bool = False,
        batching: bool = True,
        max_in_flight_bytes: int = MAX_REQUEST_BYTES,
        first_id: int = 1,
        trace: Trace | None = None,
    ) -> None:
        if timeout_s <= 0 or connect_timeout_s <= 0:
            raise ValueError("timeouts must be positive")
        if connect_attempts < 1:
            raise ValueError("connect_attempts must be at least 1")
        self.host = host
        self.port = port
        self.timeout_s = timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.connect_attempts = connect_attempts
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.probe = probe
        self.stale_after_s = stale_after_s
        self.keepalive_s = keepalive_s
        self.keepalive_variable = keepalive_variable
        self.pipelining = pipelining
        self.batching = batching
        self.max_in_flight_bytes = max(max_in_flight_bytes, 64)
        self.trace = trace
        self._next_id = first_id % ID_MODULO
        self._conn: Connection | None = None
        self._lock = asyncio.Lock()  # one request in flight (non-pipelined)
        self._connect_lock = asyncio.Lock()
        #: Held by ``write_correction`` for its whole sequence: corrections never interleave.
        self.transaction_lock = asyncio.Lock()
        self._backoff_s = 0.0
        self._next_attempt_at = 0.0
        self._user_closed = False
        self._keepalive_task: asyncio.Task[None] | None = None
        self.connections_opened = 0

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def connected(self) -> bool:
        return self._conn is not None and not self._conn.closed

    # lifecycle ---
    async def connect(self) -> None:
        """Open the connection (``connect_timeout_s``, retries with backoff); probe it with PING."""
        self._user_closed = False
        async with self._connect_lock:
            await self._ensure_connected_unlocked()
        if self.keepalive_s and self._keepalive_task is None:
            self._keepalive_task = asyncio.create_task(self._keepalive(), name="kvp-keepalive")

    async def close(self) -> None:
        """Close the connection and stop the keep-alive; later calls raise until ``connect()``."""
        self._user_closed = True
        task, self._keepalive_task = self._keepalive_task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self._conn is not None:
            conn, self._conn = self._conn, None
            conn.close("closed by the client")

    async def __aenter__(self) -> Self:
        await self.connect()
        return self

    async def __aexit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    # raw calls ---
    async def read(self, name: str, *, timeout_s: float | None = None) -> str:
        """Text of variable ``name``; EmptyRead on success+empty, ReadFailed on a failure tail."""
        reply = await self.request(ReadRequest(self._take_id(), name), timeout_s)
        return _check_read(name, reply)

    async def write(self, name: str, value: str, *, timeout_s: float | None = None) -> str:
        """Write KRL text ``value`` into ``name``; returns the echo. WriteFailed on a failure tail.

        The echo proves nothing about what was stored: read the variable back to verify.
        """
        request = WriteRequest(self._take_id(), name, value)
        self._log_write(request)
        try:
            reply = await self.request(request, timeout_s)
        except KvpError as exc:
            self._log_write(request, f"no answer: {exc}")
            raise
        return self._checked_write(name, value, reply)

    async def ping(self, *, timeout_s: float | None = None) -> str | None:
        """``"PONG"`` from a v9 server, None from an older one (success + empty)."""
        reply = await self.request(ReadRequest(self._take_id(), "PING"), timeout_s)
        return reply.value or None

    async def read_many(self, names: Iterable[str], *, timeout_s: float | None = None) -> list[str]:
        """Read several variables; one batch on the wire when pipelining, else one by one."""
        names = list(names)
        requests = [ReadRequest(self._take_id(), n) for n in names]
        replies = await self._batch(requests, timeout_s)
        return [_check_read(n, r) for n, r in zip(names, replies, strict=True)]

    async def write_many(
        self, items: Iterable[tuple[str, str]], *, timeout_s: float | None = None
    ) -> list[str]:
        """Write (name, text) pairs in order; returns the echoes; raises the first failure."""
        items = list(items)
        requests = [WriteRequest(self._take_id(), n, v) for n, v in items]
        for r in requests:
            self._log_write(r)
        replies = await self._batch(requests, timeout_s)
        return [self._checked_write(n, v, r) for (n, v), r in zip(items, replies, strict=True)]

    async def exchange(
        self, ops: Iterable[tuple[str, str | None]], *, timeout_s: float | None = None
    ) -> list[Reply]:
        """Send (name, value) ops -- value None for a read -- as one batch; return the raw replies.

        In order, on one connection. Sent back to back when the server echoes ids (it answered PING
        with PONG) or with ``pipelining``; one by one otherwise. The caller checks ``ok`` and empty
        values; connection failures, timeouts and echoes that differ raise.
        """
        requests = [
            ReadRequest(self._take_id(), n) if v is None else WriteRequest(self._take_id(), n, v)
            for n, v in ops
        ]
        for r in requests:
            if isinstance(r, WriteRequest):
                self._log_write(r)
        replies = await self._batch(requests, timeout_s)
        for r, reply in zip(requests, replies, strict=True):
            if isinstance(r, WriteRequest) and reply.value != r.value:
                self._checked_write(r.name, r.value, reply)  # raises, closes the connection
            if isinstance(r, WriteRequest) and not reply.ok:
                self._log_write(r, "FAILED on the controller (failure tail)")
        return replies

    def _log_write(self, r: WriteRequest, problem: str = "") -> None:
        """One line per write (INFO when sent, WARNING for a problem): what went to the robot."""
        if problem:
            logger.warning(
                "kvp write %s id=%d %s=%s: %s", self.address, r.id, r.name, r.value, problem
            )
        else:
            logger.info("kvp write %s id=%d %s=%s", self.address, r.id, r.name, r.value)

    def _checked_write(self, name: str, value: str, reply: Reply) -> str:
        try:
            return _check_write(name, value, reply)
        except RemoteProtocolError as exc:
            if self._conn is not None:
                self._conn.fail(exc)  # an echo that differs: the stream cannot be trusted
            raise

    # machinery ------------------------------------------------------------------------------------
    def _take_id(self) -> int:
        rid = self._next_id
        self._next_id = (rid + 1) % ID_MODULO
        return rid

    async def request(
        self, request: ReadRequest | WriteRequest, timeout_s: float | None = None
    ) -> Reply:
        """Send one request and return its checked reply (id and mode match); no value checks."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        if self.pipelining:
            conn = await self._ensure_connected()
            entry = await self._send(conn, request, reserve=True)
            return await self._await(conn, entry, timeout)
        async with self._lock:
            conn = await self._ensure_connected()
            entry = await self._send(conn, request, reserve=False)
            return await self._await(conn, entry, timeout)

    async def _batch(
        self, requests: list[ReadRequest | WriteRequest], timeout_s: float | None
    ) -> list[Reply]:
        timeout = self.timeout_s if timeout_s is None else timeout_s
        if self.pipelining:
            conn = await self._ensure_connected()
            return await self._send_all(conn, requests, timeout)
        async with self._lock:
            conn = await self._ensure_connected()
            if self.batching and conn.echoes_ids:
                return await self._send_all(conn, requests, timeout)
            replies = []
            for r in requests:
                entry = await self._send(conn, r, reserve=False)
                replies.append(await self._await(conn, entry, timeout))
            return replies

    async def _send_all(
        self, conn: Connection, requests: list[ReadRequest | WriteRequest], timeout: float
    ) -> list[Reply]:
        """Send requests back to back, in writes of at most ``max_in_flight_bytes`` (never more
        unanswered than that on the wire), then collect every reply.

        Each reply must come within ``timeout`` of the moment we start waiting for it.
        """
        loop = asyncio.get_running_loop()
        entries: list[Pending] = []
        chunk: list[Pending] = []
        data: list[bytes] = []
        size = 0
        conn.max_in_flight_bytes = self.max_in_flight_bytes
        # half-window writes: the next one goes out while the server answers the previous one
        chunk_limit = max(self.max_in_flight_bytes // 2, 64)
        try:
            for r in requests:
                encoded = r.encode()
                if chunk and size + len(encoded) > chunk_limit:
                    await conn.reserve(size)
                    conn.send_many(chunk, b"".join(data))
                    chunk, data, size = [], [], 0
                e = Pending(r, loop.create_future(), len(encoded))
                entries.append(e)
                chunk.append(e)
                data.append(encoded)
                size += len(encoded)
            if chunk:
                await conn.reserve(size)
                conn.send_many(chunk, b"".join(data))
            conn.last_io = loop.time()
        except BaseException:
            for e in entries:  # the connection has failed; nobody will await these
                if e.future.done() and not e.future.cancelled():
                    e.future.exception()  # retrieved: no "never retrieved" warning
                e.future.cancel()
            raise
        results: list[Reply] = []
        first_error: BaseException | None = None
        for e in entries:
            try:
                if e.future.done() and not e.future.cancelled():
                    results.append(e.future.result())
                else:
                    results.append(await self._await(conn, e, timeout))
            except KvpError as exc:
                first_error = first_error or exc
        if first_error is not None:
            raise first_error
        self._backoff_s = 0.0
        return results

    async def _send(
        self, conn: Connection, request: ReadRequest | WriteRequest, *, reserve: bool
    ) -> Pending:
        data = request.encode()
        loop = asyncio.get_running_loop()
        if reserve:
            conn.max_in_flight_bytes = self.max_in_flight_bytes
            await conn.reserve(len(data))
        entry = Pending(request, loop.create_future(), len(data) if reserve else 0)
        conn.last_io = loop.time()
        conn.send(entry, data)
        return entry

    async def _await(self, conn: Connection, entry: Pending, timeout: float) -> Reply:
        loop = asyncio.get_running_loop()
        fut = entry.future
        handle = loop.call_at(loop.time() + timeout, self._expire, conn, entry, timeout)
        try:
            reply = await fut
        except asyncio.CancelledError:
            conn.close("a call was cancelled with its reply outstanding")
            raise
        finally:
            handle.cancel()
        self._backoff_s = 0.0
        return reply

    def _expire(self, conn: Connection, entry: Pending, timeout: float) -> None:
        if entry.future.done():
            return
        req = entry.request
        what = f"write of {req.value!r} to" if isinstance(req, WriteRequest) else "read of"
        conn.fail(
            KvpTimeout(
                f"{what} {req.name!r} (id {req.id}) got no reply from {self.address} within "
                f"{timeout:g} s; connection closed"
            )
        )

    async def _ensure_connected(self) -> Connection:
        conn = self._conn
        if (
            conn is not None
            and not conn.closed
            and (
                self.stale_after_s is None
                or asyncio.get_running_loop().time() - conn.last_io < self.stale_after_s
            )
        ):
            return conn
        async with self._connect_lock:
            return await self._ensure_connected_unlocked()

    async def _ensure_connected_unlocked(self) -> Connection:
        if self._user_closed:
            raise ConnectionLost(f"client of {self.address} is closed; call connect() first")
        loop = asyncio.get_running_loop()
        conn = self._conn
        if conn is not None and not conn.closed:
            if self.stale_after_s is None or loop.time() - conn.last_io < self.stale_after_s:
                return conn
            conn.close(
                f"idle for more than {self.stale_after_s:g} s (the server drops idle clients)"
            )
        last: KvpError | None = None
        for attempt in range(self.connect_attempts):
            delay = self._next_attempt_at - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            try:
                self._conn = await self._open()
                return self._conn
            except ClientLimitReached:
                self._note_failure(loop)
                raise
            except (KvpError, OSError) as exc:
                self._note_failure(loop)
                last = exc if isinstance(exc, KvpError) else ConnectionLost(str(exc))
                logger.warning(
                    "kvp connect %s attempt %d/%d failed: %s",
                    self.address,
                    attempt + 1,
                    self.connect_attempts,
                    exc,
                )
        raise ConnectionLost(
            f"could not connect to {self.address} after {self.connect_attempts} attempts: {last}"
        ) from last

    def _note_failure(self, loop: asyncio.AbstractEventLoop) -> None:
        self._backoff_s = min(max(self._backoff_s * 2, self.backoff_initial_s), self.backoff_max_s)
        self._next_attempt_at = loop.time() + self._backoff_s

    async def _open(self) -> Connection:
        loop = asyncio.get_running_loop()
        try:
            _, conn = await asyncio.wait_for(
                loop.create_connection(
                    lambda: Connection(self.address, self.trace), self.host, self.port
                ),
                self.connect_timeout_s,
            )
        except TimeoutError as exc:
            raise KvpTimeout(
                f"connect to {self.address} timed out after {self.connect_timeout_s:g} s"
            ) from exc
        except OSError as exc:
            raise ConnectionLost(f"cannot connect to {self.address}: {exc}") from exc
        conn.last_io = loop.time()
        self.connections_opened += 1
        if self.probe:
            entry = await self._send(conn, ReadRequest(self._take_id(), "PING"), reserve=False)
            reply = await self._await(conn, entry, self.connect_timeout_s)
            conn.echoes_ids = reply.ok and reply.value == "PONG"  # v9; older servers answer empty
            if self.pipelining and not conn.echoes_ids:
                logger.warning(
                    "kvp %s did not answer PING with PONG (older than v9?): pipelined "
                    "replies may carry the wrong id",
                    self.address,
                )
        logger.debug("kvp connected to %s", self.address)
        return conn

    async def _keepalive(self) -> None:
        assert self.keepalive_s
        loop = asyncio.get_running_loop()
        while True:
            conn = self._conn
            if conn is None or conn.closed:  # the next real call reconnects; nothing to keep
                await asyncio.sleep(self.keepalive_s)
                continue
            idle = loop.time() - conn.last_io
            if idle < self.keepalive_s or self._lock.locked():
                await asyncio.sleep(max(self.keepalive_s - idle, self.keepalive_s / 10))
                continue
            try:
                await self.read(self.keepalive_variable)
            except KvpError as exc:
                logger.warning(
                    "kvp keep-alive read of %s on %s failed: %s",
                    self.keepalive_variable,
                    self.address,
                    exc,
                )
                await asyncio.sleep(self.keepalive_s)


def _check_read(name: str, reply: Reply) -> str:
    if not reply.ok:
        raise ReadFailed(name, reply.value)
    if reply.value == "":
        raise EmptyRead(name)
    return reply.value


def _check_write(name: str, value: str, reply: Reply) -> str:
    if reply.value != value:
        raise RemoteProtocolError(
            f"write to {name!r}: the server echoed {reply.value!r} instead of {value!r}"
        )
    if not reply.ok:
        logger.warning("kvp write %s=%s FAILED on the controller (failure tail)", name, value)
        raise WriteFailed(name, value, reply.value)
    return reply.value

"""Requests on one connection with deadlines (internal to the client): one at a time, or a batch
sent back to back within the pipelining window.

Every wait is bounded: a reply must come within ``timeout`` of the moment its caller starts waiting
for it; while a batch waits for room in the window, at most ``timeout`` may pass without any
reply (the error names the first unanswered request). When a deadline passes, the connection
fails with :class:`KvpTimeout`: every call waiting on it gets the error and the stream is never
read again. A call cancelled while its reply is outstanding closes the connection.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence

from kvp_client._connection import Connection, Pending
from kvp_client.errors import KvpError, KvpTimeout
from kvp_client.options import MIN_IN_FLIGHT_BYTES
from kvp_client.protocol import Reply, Request, WriteRequest


async def send(conn: Connection, request: Request, *, reserve: bool) -> Pending:
    """Send one request; with ``reserve``, first wait for room in the pipelining window."""
    data = request.encode()
    loop = asyncio.get_running_loop()
    if reserve:
        await conn.reserve(len(data))
    entry = Pending(request, loop.create_future(), len(data) if reserve else 0)
    conn.last_io = loop.time()
    conn.send(entry, data)
    return entry


async def await_reply(conn: Connection, entry: Pending, timeout: float) -> Reply:
    """The reply of ``entry``, within ``timeout`` s from now; else the connection fails."""
    loop = asyncio.get_running_loop()
    handle = loop.call_at(loop.time() + timeout, expire, conn, entry, timeout)
    try:
        return await entry.future
    except asyncio.CancelledError:
        conn.close("a call was cancelled with its reply outstanding")
        raise
    finally:
        handle.cancel()


async def one(conn: Connection, request: Request, timeout: float, *, reserve: bool) -> Reply:
    """Send ``request`` and return its reply (id and mode checked by the connection)."""
    entry = await send(conn, request, reserve=reserve)
    return await await_reply(conn, entry, timeout)


async def one_by_one(conn: Connection, requests: Sequence[Request], timeout: float) -> list[Reply]:
    """Each request sent after the previous one was answered."""
    return [await one(conn, r, timeout, reserve=False) for r in requests]


async def batch(conn: Connection, requests: Sequence[Request], timeout: float) -> list[Reply]:
    """Send requests back to back, in writes of at most half the window (the next one goes out
    while the server answers the previous one; never more than the window unanswered on the
    wire), then collect every reply, in order. Raises the first error.
    """
    loop = asyncio.get_running_loop()
    entries: list[Pending] = []
    chunk: list[Pending] = []
    data: list[bytes] = []
    size = 0
    chunk_limit = max(conn.max_in_flight_bytes // 2, MIN_IN_FLIGHT_BYTES)
    watchdog = _Watchdog(conn, entries, timeout)
    try:
        for r in requests:
            encoded = r.encode()
            if chunk and size + len(encoded) > chunk_limit:
                await conn.reserve(size)
                conn.send_many(chunk, b"".join(data))
                watchdog.sent(len(chunk))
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
    finally:
        watchdog.cancel()  # from here on every reply has its own deadline
    results: list[Reply] = []
    first_error: BaseException | None = None
    for e in entries:
        try:
            if e.future.done() and not e.future.cancelled():
                results.append(e.future.result())
            else:
                results.append(await await_reply(conn, e, timeout))
        except KvpError as exc:
            first_error = first_error or exc
    if first_error is not None:
        raise first_error
    return results


class _Watchdog:
    """While a batch is being sent: when no reply at all arrived on the connection for
    ``timeout`` s and one of the requests sent so far is unanswered, that request is overdue.

    Bounds the wait for room in the window (the replies' own deadlines start only when the batch
    collects them), with the same rule: at most ``timeout`` between two replies.
    """

    def __init__(self, conn: Connection, entries: list[Pending], timeout: float) -> None:
        self.conn = conn
        self.entries = entries
        self.timeout = timeout
        self.count = 0  # entries sent
        self.handle: asyncio.TimerHandle | None = None
        self.answered = 0

    def sent(self, n: int) -> None:
        self.count += n
        if self.handle is None:
            self._arm()

    def _arm(self) -> None:
        self.answered = self.conn.answered
        loop = asyncio.get_running_loop()
        self.handle = loop.call_at(loop.time() + self.timeout, self._check)

    def _check(self) -> None:
        self.handle = None
        overdue = next((e for e in self.entries[: self.count] if not e.future.done()), None)
        if overdue is None or self.conn.closed:
            return
        if self.conn.answered != self.answered:  # progress: watch another period
            self._arm()
            return
        expire(self.conn, overdue, self.timeout)

    def cancel(self) -> None:
        if self.handle is not None:
            self.handle.cancel()
            self.handle = None


def expire(conn: Connection, entry: Pending, timeout: float) -> None:
    """Deadline of ``entry`` passed: fail the connection (and so every call waiting on it)."""
    if entry.future.done():
        return
    req = entry.request
    what = f"write of {req.value!r} to" if isinstance(req, WriteRequest) else "read of"
    error = KvpTimeout(
        f"{what} {req.name!r} (id {req.id}) got no reply from {conn.address} within "
        f"{timeout:g} s; connection closed"
    )
    conn.fail(error)
    if not entry.future.done():  # not (or no longer) registered on the connection
        entry.future.set_exception(conn.error or error)

"""One TCP connection to a KUKAVARPROXY server as an asyncio protocol (internal to the client).

It owns the reply decoder and the requests in flight (by id), matches every reply to its request by
id and mode, and fails every waiting call at once when the stream breaks: a malformed reply, a reply
nobody asked for, EOF. A connection that failed is never reused.
"""

from __future__ import annotations

import asyncio
import collections
import logging
from dataclasses import dataclass

from kvp_client.errors import ClientLimitReached, ConnectionLost, KvpError, RemoteProtocolError
from kvp_client.options import Trace
from kvp_client.protocol import MAX_REQUEST_BYTES, Reply, ReplyDecoder, Request

logger = logging.getLogger("kvp_client.client")

#: EOF this soon after connecting, before any reply, is the server's client limit.
LIMIT_EOF_S = 2.0


@dataclass(slots=True)
class Pending:
    request: Request
    future: asyncio.Future[Reply]
    size: int


class Connection(asyncio.Protocol):
    """Protocol instance for one connection; created by ``loop.create_connection``."""

    def __init__(
        self,
        address: str,
        trace: Trace | None = None,
        max_in_flight_bytes: int = MAX_REQUEST_BYTES,
    ) -> None:
        self.address = address
        self.trace = trace
        self.decoder = ReplyDecoder()
        self.pending: dict[int, Pending] = {}
        self.transport: asyncio.Transport | None = None
        self.closed = False
        self.error: KvpError | None = None
        self.replies_seen = 0
        self.answered = 0  # replies handed to their callers
        self.in_flight_bytes = 0
        self.window: collections.deque[tuple[int, asyncio.Future[None]]] = collections.deque()
        self.max_in_flight_bytes = max_in_flight_bytes  # the pipelining window
        self.last_io = 0.0
        self.connected_at = 0.0
        self.echoes_ids = False  # learnt from the PING probe (v9 answers PONG)

    # asyncio callbacks ---------------------------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        self.connected_at = asyncio.get_running_loop().time()

    def data_received(self, data: bytes) -> None:
        if self.trace is not None:
            self.trace("recv", data)
        try:
            replies = self.decoder.feed(data)
        except RemoteProtocolError as exc:
            self.fail(exc)
            return
        for reply in replies:
            self.replies_seen += 1
            entry = self.pending.pop(reply.id, None)
            if entry is None:
                self.fail(
                    RemoteProtocolError(
                        f"reply id {reply.id} matches no request in flight "
                        f"(in flight: {sorted(self.pending)[:8]}); an old server puts the first "
                        "id on every reply of a batch, so do not pipeline against it"
                    )
                )
                return
            if reply.mode != entry.request.mode:
                self.pending[reply.id] = entry  # so that fail() gives its caller the error too
                self.fail(
                    RemoteProtocolError(
                        f"reply id {reply.id} has mode {reply.mode}, request had mode "
                        f"{int(entry.request.mode)}"
                    )
                )
                return
            self._release(entry.size)
            if not entry.future.done():
                self.answered += 1
                entry.future.set_result(reply)

    def eof_received(self) -> bool:
        return False  # close the transport; connection_lost reports it

    def connection_lost(self, exc: Exception | None) -> None:
        if self.error is None:
            just_opened = asyncio.get_running_loop().time() - self.connected_at < LIMIT_EOF_S
            if self.replies_seen == 0 and not self.closed and just_opened:
                err: KvpError = ClientLimitReached(self.address)
            else:
                err = ConnectionLost(f"connection to {self.address} closed by the server")
            if exc is not None:
                err.__cause__ = exc
            self.fail(err)
        self.closed = True

    # used by the client ---
    def send(self, entry: Pending, data: bytes) -> None:
        self.send_many([entry], data)

    def send_many(self, entries: list[Pending], data: bytes) -> None:
        """Register ``entries`` and write their concatenated bytes in one write."""
        if self.closed or self.transport is None:
            raise self.error or ConnectionLost(f"connection to {self.address} is closed")
        pending = self.pending
        for e in entries:
            pending[e.request.id] = e
        if self.trace is not None:
            self.trace("send", data)
        self.transport.write(data)

    def fail(self, error: KvpError) -> None:
        """Fail every waiting call with ``error`` and close; the first error is kept."""
        if self.error is None:
            self.error = error
            if not isinstance(error, ConnectionLost) or isinstance(error, ClientLimitReached):
                logger.warning("kvp %s: closing connection: %s", self.address, error)
        self.closed = True
        pending, self.pending = self.pending, {}
        for entry in pending.values():
            if not entry.future.done():
                entry.future.set_exception(self.error)
        for _, waiter in self.window:
            if not waiter.done():
                waiter.set_exception(self.error)
        self.window.clear()
        if self.transport is not None:
            self.transport.close()

    def close(self, reason: str) -> None:
        self.fail(ConnectionLost(f"connection to {self.address} closed: {reason}"))

    # pipelining window: at most max_in_flight_bytes unanswered on the wire ---
    async def reserve(self, size: int) -> None:
        if not self.window and (
            self.in_flight_bytes == 0 or self.in_flight_bytes + size <= self.max_in_flight_bytes
        ):
            self.in_flight_bytes += size
            return
        waiter: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self.window.append((size, waiter))
        await waiter  # the bytes were reserved for us by _release

    def _release(self, size: int) -> None:
        self.in_flight_bytes -= size
        window = self.window
        while window:
            need, waiter = window[0]
            if self.in_flight_bytes and self.in_flight_bytes + need > self.max_in_flight_bytes:
                break
            window.popleft()
            if not waiter.done():
                self.in_flight_bytes += need
                waiter.set_result(None)

"""Keep-alive reads while a client is idle (internal to the client).

The server drops a client after 30 s without traffic. Every ``interval_s`` of idleness the loop
reads a real variable (``$OV_PRO`` by default; ``PING`` would not prove the controller link). It
skips while no connection is open (the next real call reconnects) and while a call is in flight.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable

from kvp_client._connection import Connection
from kvp_client.errors import KvpError

logger = logging.getLogger("kvp_client.client")


async def keep_alive(
    interval_s: float,
    variable: str,
    current: Callable[[], Connection | None],
    busy: Callable[[], bool],
    read: Callable[[str], Awaitable[str]],
) -> None:
    """Run until cancelled: ``read(variable)`` on ``current()`` whenever it was idle ``interval_s``.

    ``busy()`` tells that a call holds the connection (one request in flight).
    """
    loop = asyncio.get_running_loop()
    while True:
        conn = current()
        if conn is None or conn.closed:  # the next real call reconnects; nothing to keep
            await asyncio.sleep(interval_s)
            continue
        idle = loop.time() - conn.last_io
        if idle < interval_s or busy():
            await asyncio.sleep(max(interval_s - idle, interval_s / 10))
            continue
        try:
            await read(variable)
        except KvpError as exc:
            logger.warning(
                "kvp keep-alive read of %s on %s failed: %s", variable, conn.address, exc
            )
            await asyncio.sleep(interval_s)

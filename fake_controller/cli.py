"""``fake-controller``: run the fake KUKAVARPROXY server from the command line.

Prints ``fake-controller listening on HOST:PORT`` on stdout once bound (``--port 0`` picks a free
port) and serves until SIGINT/SIGTERM. Exit codes: 0 stopped, 2 bad arguments or declarations,
3 cannot bind.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys

from fake_controller.faults import FaultPlan
from fake_controller.motion import StationProgram, program_from_file
from fake_controller.server import FakeController
from fake_controller.store import DeclError, VariableStore


def _port(text: str) -> int:
    """A TCP port number 0-65535 (argparse type)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is outside 0-65535")
    return port


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fake-controller", description="Fake KUKAVARPROXY server (KRL variable store)."
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument(
        "--port", type=_port, default=7000, help="TCP port; 0 picks a free one (default 7000)"
    )
    p.add_argument(
        "--vars",
        metavar="FILE",
        help="KRL declarations (DECL GLOBAL ...); default: the shipped cell_vars.dat",
    )
    p.add_argument(
        "--faults",
        default="",
        metavar="SPEC",
        help="fault plan, e.g. latency_s=0.005,drop_after=10,fail_on=CORR_SEQ+TRANSLX",
    )
    p.add_argument(
        "--idle-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="drop clients idle this long (default 30; 0 = never)",
    )
    p.add_argument("--max-clients", type=int, default=10, help="client limit (default 10)")
    p.add_argument(
        "--old-server",
        action="store_true",
        help="behave like a pre-v9 server (first id on every reply of a batch, no PONG)",
    )
    p.add_argument(
        "--stations",
        metavar="FILE",
        help="run the calibration program through these poses (JSON; docs/calibration.md)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log every write to stderr")
    return p


async def serve(controller: FakeController, program: StationProgram | None = None) -> None:
    """Serve until SIGINT/SIGTERM; the station program (if any) is cancelled and awaited on the way
    out, so no task is left pending. The handlers are installed before the "listening" line, so a
    signal sent as soon as that line is read stops the server cleanly."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, stop.set)
    port = await controller.start()
    moving = asyncio.create_task(program.run()) if program is not None else None
    print(f"fake-controller listening on {controller.host}:{port}", flush=True)  # noqa: T201
    try:
        await stop.wait()
    finally:
        try:
            if moving is not None:
                moving.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await moving
        finally:
            await controller.stop()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    try:
        store = VariableStore.from_decl_file(args.vars) if args.vars else VariableStore.default()
        faults = FaultPlan.parse(args.faults)
        program = program_from_file(store, args.stations) if args.stations else None
    except (DeclError, ValueError) as exc:
        print(f"fake-controller: {exc}", file=sys.stderr)  # noqa: T201
        return 2
    controller = FakeController(
        store,
        host=args.host,
        port=args.port,
        faults=faults,
        idle_timeout_s=args.idle_timeout or None,
        max_clients=args.max_clients,
        old_server=args.old_server,
    )
    try:
        asyncio.run(serve(controller, program))
    except OSError as exc:
        print(  # noqa: T201
            f"fake-controller: cannot listen on {args.host}:{args.port}: {exc.strerror or exc}",
            file=sys.stderr,
        )
        return 3
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())

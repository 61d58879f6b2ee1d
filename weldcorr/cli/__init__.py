"""The ``weldcorr`` command line: one sub-command per module in this package.

Each sub-command module exposes ``register(subparsers)``, which adds its parser and sets
``func`` to a callable taking the parsed namespace and returning an exit code. Heavy imports
(Open3D, the service) happen inside those callables so that ``--help`` is fast. Errors are
mapped to exit codes here, in one place: 0 accepted / ok, 2 bad input, 3 rejected by the
gates, 4 controller failure, 5 internal error.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from weldcorr import __version__
from weldcorr.errors import InputError, WeldcorrError

# Sub-command modules, in the order ``--help`` lists them. A module missing here is skipped.
SUBCOMMANDS = ("align", "scene", "serve", "demo", "calibrate", "check_calibration", "camera_check",
               "plan")


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every available sub-command."""
    parser = argparse.ArgumentParser(
        prog="weldcorr",
        description="Find a welded part's true pose with a 3D camera and correct a KUKA robot.",
    )
    parser.add_argument("--version", action="version", version=f"weldcorr {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"weldcorr.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"weldcorr.cli.{name}":
                continue
            raise
        module.register(sub)
    return parser


def as_weldcorr_error(exc: BaseException) -> WeldcorrError | None:
    """The weldcorr error for ``exc``, or None for a bug (which keeps its traceback).

    ``cad`` has its own error family (no dependency on weldcorr): its errors are bad input.
    """
    if isinstance(exc, WeldcorrError):
        return exc
    from cad.errors import MeshError, SceneError

    if isinstance(exc, MeshError | SceneError):
        return InputError(str(exc))
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``weldcorr`` console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler below
        return code
    except BrokenPipeError:  # the reader went away (`weldcorr ... | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # as a shell reports a process ended by SIGPIPE
    except Exception as exc:
        error = as_weldcorr_error(exc)
        if error is None:
            raise
        print(f"weldcorr {args.command}: error: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print(f"weldcorr {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

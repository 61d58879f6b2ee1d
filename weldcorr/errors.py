"""The weldcorr error family.

Each error carries the CLI exit code and the HTTP status it maps to, so the CLI and the service
translate errors in one place each (``weldcorr.cli.main`` and ``weldcorr.service.app``).
Exit codes: 0 accepted, 2 bad input, 3 rejected by the quality gates, 4 controller failure,
5 internal error.
"""

from __future__ import annotations


class WeldcorrError(Exception):
    """Base of every error weldcorr raises on purpose."""

    exit_code: int = 5
    http_status: int = 500


class InputError(WeldcorrError):
    """The user gave us something we cannot use (a file, an option, a request field)."""

    exit_code = 2
    http_status = 422


class ConfigError(InputError):
    """A configuration file or environment variable is invalid."""


class NotFoundError(InputError):
    """A referenced object (capture, alignment, part) does not exist."""

    http_status = 404


class RejectedError(WeldcorrError):
    """The pipeline ran but the quality gates refused the result; nothing may be sent."""

    exit_code = 3
    http_status = 422

    def __init__(self, reasons: list[str]) -> None:
        self.reasons = list(reasons)
        super().__init__("; ".join(self.reasons) or "rejected")


class ConflictError(WeldcorrError):
    """The request conflicts with the state (a second send, a send of a rejected result)."""

    exit_code = 2
    http_status = 409


class BusyError(WeldcorrError):
    """The cell is busy with another alignment."""

    exit_code = 5
    http_status = 429


class ControllerError(WeldcorrError):
    """The robot controller (KUKAVARPROXY) failed or refused a request."""

    exit_code = 4
    http_status = 502

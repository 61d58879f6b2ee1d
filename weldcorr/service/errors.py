"""Errors to HTTP answers, in one place: ``WeldcorrError.http_status`` and a JSON ``detail``."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from weldcorr.errors import BusyError, WeldcorrError

log = logging.getLogger(__name__)


async def _weldcorr_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, WeldcorrError)
    status = exc.http_status
    if status >= 500:
        log.warning("%s %s -> %d: %s", request.method, request.url.path, status, exc)
    headers = {"Retry-After": "1"} if isinstance(exc, BusyError) else None
    return JSONResponse({"detail": str(exc), "error": type(exc).__name__}, status, headers=headers)


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.error("%s %s -> 500: %s", request.method, request.url.path, exc, exc_info=exc)
    return JSONResponse({"detail": f"internal error ({type(exc).__name__}); nothing was sent; "
                         "see the service log", "error": "InternalError"}, 500)


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(WeldcorrError, _weldcorr_error)
    app.add_exception_handler(Exception, _unexpected)

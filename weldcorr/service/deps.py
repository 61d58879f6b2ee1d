"""FastAPI dependencies as ``Annotated`` aliases: a route's signature lists what it needs."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from weldcorr.config.cell import CellConfig
from weldcorr.service.auth import Principal
from weldcorr.service.runtime import CellRuntime
from weldcorr.service.store import Store

_bearer = HTTPBearer(auto_error=False, description="API token from the cell configuration")

MISSING_TOKEN = "missing bearer token (Authorization: Bearer <token>)"
BAD_TOKEN = "invalid token"


def get_runtime(request: Request) -> CellRuntime:
    return request.app.state.runtime


RuntimeDep = Annotated[CellRuntime, Depends(get_runtime)]


def get_settings(runtime: RuntimeDep) -> CellConfig:
    return runtime.cfg


def get_store(runtime: RuntimeDep) -> Store:
    return runtime.store


SettingsDep = Annotated[CellConfig, Depends(get_settings)]
StoreDep = Annotated[Store, Depends(get_store)]


def current_principal(
    runtime: RuntimeDep,
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Principal:
    """The caller named by the bearer token; 401 without a valid one."""
    if creds is None or not creds.credentials:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, MISSING_TOKEN,
                            headers={"WWW-Authenticate": "Bearer"})
    principal = runtime.tokens.lookup(creds.credentials)
    if principal is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, BAD_TOKEN,
                            headers={"WWW-Authenticate": "Bearer"})
    return principal


CurrentPrincipal = Annotated[Principal, Depends(current_principal)]


def require_role(role: str) -> Callable[[Principal], Principal]:
    """A dependency that lets through callers whose role is at least ``role`` (else 403)."""

    def check(principal: CurrentPrincipal) -> Principal:
        if not principal.may(role):
            raise HTTPException(status.HTTP_403_FORBIDDEN,
                                f"role {principal.role!r} may not do this; it needs {role!r}")
        return principal

    return check


Viewer = Annotated[Principal, Depends(require_role("viewer"))]
Operator = Annotated[Principal, Depends(require_role("operator"))]

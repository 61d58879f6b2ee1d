"""``GET /health``: liveness, no token, touches nothing outside the process."""

from __future__ import annotations

from fastapi import APIRouter

from weldcorr import __version__
from weldcorr.service.schemas import HealthOut

router = APIRouter(tags=["status"])


@router.get("/health", response_model=HealthOut)
async def health() -> HealthOut:
    return HealthOut(status="ok", version=__version__)

"""Leak checks shared by the kvp_client and fake_controller test folders (the pymodbus
``system_health_check`` habit): async tests run on a fresh event loop and must leave no tasks or
threads behind.

A folder opts in from its conftest.py with ``from tests._leakcheck import *`` (pytest finds the
hook and the fixture there). Not global: other folders run their own servers and threads.
"""

from __future__ import annotations

import asyncio
import inspect
import threading
from collections.abc import Iterator

import pytest

__all__ = ["no_thread_left", "pytest_pyfunc_call"]


async def _run_checked(coro: object) -> None:
    await coro  # type: ignore[misc]
    current = asyncio.current_task()
    left = [t for t in asyncio.all_tasks() if t is not current and not t.done()]
    for t in left:
        t.cancel()
    assert not left, f"test left tasks running: {left}"


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem: pytest.Function) -> bool | None:
    """Run ``async def`` tests with ``asyncio.run`` and fail those that leave tasks running."""
    if inspect.iscoroutinefunction(pyfuncitem.obj):
        names = pyfuncitem._fixtureinfo.argnames
        asyncio.run(_run_checked(pyfuncitem.obj(**{n: pyfuncitem.funcargs[n] for n in names})))
        return True
    return None


@pytest.fixture(autouse=True)
def no_thread_left() -> Iterator[None]:
    """Fail a test that leaves a thread running (after 2 s of grace to finish)."""
    before = set(threading.enumerate())
    yield
    left = [t for t in threading.enumerate() if t not in before and t.is_alive()]
    for t in left:
        t.join(timeout=2)
    left = [t for t in left if t.is_alive()]
    assert not left, f"test left threads running: {left}"

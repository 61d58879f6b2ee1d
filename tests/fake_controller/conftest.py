"""Fixtures of the kvp_client tests: async tests run on a fresh event loop and must leave no
tasks or threads behind (the pymodbus ``system_health_check`` habit)."""

from __future__ import annotations

import asyncio
import inspect
import threading
from collections.abc import Iterator

import pytest


async def _run_checked(coro: object) -> None:
    await coro  # type: ignore[misc]
    current = asyncio.current_task()
    left = [t for t in asyncio.all_tasks() if t is not current and not t.done()]
    for t in left:
        t.cancel()
    assert not left, f"test left tasks running: {left}"


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem: pytest.Function) -> bool | None:
    if inspect.iscoroutinefunction(pyfuncitem.obj):
        names = pyfuncitem._fixtureinfo.argnames
        asyncio.run(_run_checked(pyfuncitem.obj(**{n: pyfuncitem.funcargs[n] for n in names})))
        return True
    return None


@pytest.fixture(autouse=True)
def no_thread_left() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    left = [t for t in threading.enumerate() if t not in before and t.is_alive()]
    for t in left:
        t.join(timeout=2)
    left = [t for t in left if t.is_alive()]
    assert not left, f"test left threads running: {left}"

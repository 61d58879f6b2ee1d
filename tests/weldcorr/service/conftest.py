"""Fixtures for the service tests: a real fake controller over TCP, a real uvicorn server on an
ephemeral loopback port, a cell configuration in a temporary folder with a fast pipeline."""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from weldcorr.config.cell import CellConfig, load_cell_config

OPERATOR = "operator-token-0123456789"
VIEWER = "viewer-token-0123456789abc"
AUTH_OP = {"Authorization": f"Bearer {OPERATOR}"}
AUTH_VIEW = {"Authorization": f"Bearer {VIEWER}"}

# Accuracy is not the point here (bench/ measures it): a quick pipeline, no global search, and a
# fitness gate the synthetic scenes pass, so a cycle takes about a second on the 2-core machine.
FAST_PIPELINE = {
    "registration": {"global_init": {"mode": "never"}},
    "filters": {"mls": {"enabled": False}},
    "model": {"samples": 3000},
}
TEST_GATES = {"min_fitness": 0.5}


OUR_THREADS = ("weldcorr-uvicorn", "weldcorr-align", "weldcorr-preview", "fake-controller")


@pytest.fixture(autouse=True)
def no_threads_left_behind() -> Iterator[None]:
    """Fail a test that leaves a server, worker or fake-controller thread running."""
    import threading
    import time

    yield
    deadline = time.monotonic() + 5.0
    while True:
        left = [t.name for t in threading.enumerate()
                if t.is_alive() and t.name.startswith(OUR_THREADS)]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    assert not left, f"threads left running: {left}"


def _fake_server_module() -> Any:
    try:
        from fake_controller import server
    except ImportError as exc:
        pytest.skip(f"fake_controller.server is not available yet ({exc})")
    return server


@pytest.fixture
def fake_controller() -> Iterator[Any]:
    """A FakeController on its own event loop in a thread, on an ephemeral loopback port."""
    with _fake_server_module().running_in_thread() as fc:
        yield fc


@pytest.fixture
def fake_controller_factory() -> Iterator[Callable[..., Any]]:
    """Start fake controllers with FakeController keyword arguments (faults=...)."""
    server = _fake_server_module()
    from contextlib import ExitStack

    with ExitStack() as stack:
        yield lambda **kw: stack.enter_context(server.running_in_thread(**kw))


def free_port() -> int:
    """A loopback port nobody listens on (bound and closed again)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_config(data_dir: Path, controller_port: int, **over: Any) -> CellConfig:
    parts = over.pop("parts", {"bracket": {"model": "sample:bracket", "pipeline": FAST_PIPELINE}})
    controller = {"host": "127.0.0.1", "port": controller_port, "timeout_s": 0.5,
                  "connect_timeout_s": 0.5, **over.pop("controller", {})}
    api = {"tokens": [{"name": "olga", "token": OPERATOR, "role": "operator"},
                      {"name": "victor", "token": VIEWER, "role": "viewer"}],
           **over.pop("api", {})}
    camera = {"seed": 11, "frames": 3, "max_shift_mm": 25, "max_rot_deg": 8,
              **over.pop("camera", {})}
    return load_cell_config(None, data_dir=str(data_dir), parts=parts, controller=controller,
                            api=api, camera=camera, gates=over.pop("gates", TEST_GATES), **over)


@dataclass
class Live:
    url: str
    http: httpx.Client
    app: Any

    @property
    def runtime(self) -> Any:
        return self.app.state.runtime


@contextmanager
def live_service(cfg: CellConfig) -> Iterator[Live]:
    """The real app under a real uvicorn on 127.0.0.1:<ephemeral>, with an HTTP client."""
    from weldcorr.service.app import create_app
    from weldcorr.service.server import serve_in_thread

    app = create_app(cfg)
    with serve_in_thread(app) as url, httpx.Client(base_url=url, timeout=120.0) as http:
        yield Live(url, http, app)


@pytest.fixture
def service(tmp_path: Path, fake_controller: Any) -> Iterator[Live]:
    with live_service(make_config(tmp_path / "data", fake_controller.port)) as live:
        yield live

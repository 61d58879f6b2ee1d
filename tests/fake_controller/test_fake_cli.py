"""The real ``fake-controller`` console script, started as a subprocess on port 0."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from fake_controller.cli import serve
from fake_controller.motion import program_from_file
from fake_controller.server import FakeController
from fake_controller.store import VariableStore
from kvp_client import SyncKvpClient, WriteFailed


def _script() -> list[str]:
    exe = Path(sys.executable).parent / "fake-controller"
    if exe.exists():
        return [str(exe)]
    found = shutil.which("fake-controller")
    if found is None:
        pytest.skip("the fake-controller console script is not installed (pip install -e .)")
    return [found]


def test_console_script_serves_the_declared_variables(tmp_path: Path) -> None:
    decls = tmp_path / "cell.dat"
    decls.write_text("DECL GLOBAL REAL OFFSET_X = 2.5\nDECL GLOBAL INT CORR_SEQ = 7\n")
    proc = subprocess.Popen(
        [
            *_script(),
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--vars",
            str(decls),
            "--faults",
            "fail_writes_on=CORR_SEQ",
            "--idle-timeout",
            "5",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("fake-controller listening on 127.0.0.1:"), line
        port = int(line.rsplit(":", 1)[1])
        assert port > 0
        with SyncKvpClient("127.0.0.1", port) as c:
            assert c.read_real("OFFSET_X") == 2.5
            assert c.write("OFFSET_X", "-1.25") == "-1.25"
            assert c.read("OFFSET_X") == "-1.25000000"
            with pytest.raises(WriteFailed):
                c.write("CORR_SEQ", "8")  # the fault from --faults
            assert c.read_int("CORR_SEQ") == 7
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err


@pytest.mark.parametrize(
    ("args", "code", "match"),
    [
        (["--vars", "/nonexistent/cell.dat"], 2, "cannot read declarations"),
        (["--faults", "explode=1"], 2, "unknown fault"),
    ],
)
def test_console_script_reports_bad_input_in_one_line(
    args: list[str], code: int, match: str
) -> None:
    res = subprocess.run(
        [*_script(), "--port", "0", *args], capture_output=True, text=True, timeout=30
    )
    assert res.returncode == code
    assert match in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(("port", "match"), [("99999", "outside 0-65535"), ("x", "not a port")])
def test_console_script_refuses_a_bad_port(port: str, match: str) -> None:
    res = subprocess.run([*_script(), "--port", port], capture_output=True, text=True, timeout=30)
    assert res.returncode == 2
    assert match in res.stderr and "Traceback" not in res.stderr


def _plan(tmp_path: Path) -> Path:
    plan = tmp_path / "plan.json"
    pose = {"x": 1200.0, "y": -100.5, "z": 600.25, "a": 10.0, "b": -20.0, "c": 170.0}
    plan.write_text(json.dumps({"stations": [pose, {**pose, "x": 900.0}]}))
    return plan


def _stop_with(plan: Path, sig: signal.Signals, *, connected: bool) -> tuple[int, str]:
    """Start the CLI with ``--stations plan``, send ``sig`` (at once after the "listening" line,
    or with a client connected): (exit code, stderr), ResourceWarnings shown (-W default)."""
    proc = subprocess.Popen(
        [sys.executable, "-W", "default", "-m", "fake_controller.cli", "--port", "0",
         "--stations", str(plan)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("fake-controller listening on 127.0.0.1:"), line
        if connected:
            with SyncKvpClient("127.0.0.1", int(line.rsplit(":", 1)[1])) as c:
                c.read("CAL_STATION")
                proc.send_signal(sig)
                _, err = proc.communicate(timeout=10)
        else:
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
    return proc.returncode, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_console_script_with_stations_stops_cleanly(tmp_path: Path, sig: signal.Signals) -> None:
    """Stopped while the station program waits at its first station, a client connected."""
    assert _stop_with(_plan(tmp_path), sig, connected=True) == (0, "")


def test_console_script_stops_cleanly_on_a_signal_right_after_listening(tmp_path: Path) -> None:
    """The "listening" line is printed once the signal handlers are in place: SIGTERM sent as soon
    as it is read is a clean stop, not a kill by the default handler (several starts, since it
    is a race when the line comes first)."""
    plan = _plan(tmp_path)
    for _ in range(4):
        assert _stop_with(plan, signal.SIGTERM, connected=False) == (0, "")


async def test_serve_awaits_the_cancelled_station_program(tmp_path: Path) -> None:
    """serve() on a signal: the station task is finished, not merely cancelled (the leak check of
    tests/_leakcheck.py fails a test that leaves a task pending)."""
    store = VariableStore.default()
    program = program_from_file(store, str(_plan(tmp_path)))
    controller = FakeController(store, port=0)

    async def stop_when_moving() -> None:
        while program.index < 0:  # the program runs: the handlers are installed
            await asyncio.sleep(0.01)
        os.kill(os.getpid(), signal.SIGTERM)

    stopper = asyncio.create_task(stop_when_moving())
    async with asyncio.timeout(10):
        await serve(controller, program)  # in this task: nothing runs between its end and the check
    await stopper
    left = [t for t in asyncio.all_tasks() if t is not asyncio.current_task() and not t.done()]
    assert left == [] and not program.finished

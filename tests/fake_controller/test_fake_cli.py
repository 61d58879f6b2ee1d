"""The real ``fake-controller`` console script, started as a subprocess on port 0."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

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

"""Deployment files: docker-compose.yml validates, the example cell.toml loads, `weldcorr demo`
and `weldcorr serve --check` work from the command line."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


def test_compose_file_validates():
    tool = shutil.which("docker-compose")
    if tool is None:
        pytest.skip("docker-compose (Debian package) is not installed; ./scripts/setup adds it")
    res = subprocess.run([tool, "-f", str(ROOT / "docker-compose.yml"), "config", "-q"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    full = subprocess.run([tool, "-f", str(ROOT / "docker-compose.yml"), "config"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert "healthcheck" in full.stdout and "fake-controller" in full.stdout
    assert "/etc/weldcorr/cell.toml" in full.stdout


def test_compose_validation_catches_a_broken_file(tmp_path):
    tool = shutil.which("docker-compose")
    if tool is None:
        pytest.skip("docker-compose (Debian package) is not installed; ./scripts/setup adds it")
    bad = tmp_path / "docker-compose.yml"
    bad.write_text((ROOT / "docker-compose.yml").read_text().replace("interval: 10s",
                                                                     "interval: [10s]", 1))
    res = subprocess.run([tool, "-f", str(bad), "config", "-q"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode != 0


#: Debian packages Open3D needs to import (its pybind module links libEGL, libGL and libX11;
#: python:3.11-slim has none of them: the image failed on ``import open3d`` without them).
OPEN3D_SYSTEM_PACKAGES = {"libusb-1.0-0", "libgomp1", "libegl1", "libgl1"}


def _dockerfile_apt_packages() -> set[str]:
    text = (ROOT / "Dockerfile").read_text().replace("\\\n", " ")
    line = next(ln for ln in text.splitlines() if "apt-get install" in ln)
    words = line.split("apt-get install", 1)[1].split("&&", 1)[0].split()
    return {w for w in words if not w.startswith("-")}


def _setup_apt_packages() -> set[str]:
    line = next(ln for ln in (ROOT / "scripts" / "setup").read_text().splitlines()
                if ln.startswith("APT_PACKAGES=("))
    return set(line.split("(", 1)[1].split(")", 1)[0].split())


def test_dockerfile_and_setup_install_what_open3d_needs():
    assert not OPEN3D_SYSTEM_PACKAGES - _dockerfile_apt_packages()
    assert not OPEN3D_SYSTEM_PACKAGES - _setup_apt_packages()


def _weldcorr(*args: str, timeout: float = 240,
              env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "weldcorr", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env=None if env is None else {**os.environ, **env})


def test_example_config_checks_and_bad_config_is_one_clear_line(tmp_path):
    ok = _weldcorr("serve", "--config", "examples/cell.toml", "--check", timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert "configuration ok" in ok.stdout
    assert "(5 frames; up to 2 x 5 more frames when uncertain)" in ok.stdout, ok.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nport = 99999\n")
    res = _weldcorr("serve", "--config", str(bad), "--check", timeout=60)
    assert res.returncode == 2
    assert "controller.port" in res.stderr and "Traceback" not in res.stderr
    try:
        import pyrealsense2  # noqa: F401
    except ImportError:
        rs = tmp_path / "rs.toml"
        rs.write_text('[camera]\nsource = "realsense"\n')
        res = _weldcorr("serve", "--config", str(rs), "--check", timeout=60)
        assert res.returncode == 2 and "needs the pyrealsense2 package" in res.stderr


def test_demo_runs_a_full_cycle(tmp_path):
    preview = tmp_path / "preview.png"
    res = _weldcorr("demo", "--seed", "3", "--preview", str(preview),
                    "--data-dir", str(tmp_path / "data"))
    assert res.returncode == 0, res.stdout + res.stderr
    out = res.stdout
    assert "accepted" in out and "sent as CORR_SEQ = 1" in out
    assert "CORR_VALID   TRUE" in out and "true displacement (synthetic camera)" in out
    # The error is measured on the part (vertices), not as C's translation column, which mixes
    # in the rotation's lever arm about the base origin (0.1 deg there read as 2 mm).
    match = re.search(r"error on the part: mean ([0-9.]+) mm, max ([0-9.]+) mm", out)
    assert match, out
    assert float(match.group(1)) <= float(match.group(2)) < 2.0
    assert preview.read_bytes().startswith(b"\x89PNG")
    assert (tmp_path / "data" / "weldcorr.db").is_file()


def test_demo_reports_every_round_of_more_frames_and_sends_nothing_refused(tmp_path):
    # a limit no capture meets: refused as uncertain, 5 more frames twice, still refused
    res = _weldcorr("demo", "--seed", "3", "--preview", str(tmp_path / "preview.png"),
                    "--data-dir", str(tmp_path / "data"),
                    env={"WELDCORR_GATES__MAX_UNCERTAINTY_MM": "0.001"})
    out = res.stdout
    assert res.returncode == 3, out + res.stderr
    assert "Traceback" not in res.stderr, res.stderr
    rounds = re.findall(r"alignment (\d) of capture (\d) was refused only as uncertain .*; "
                        r"5 more frames of the same scene were taken", out)
    assert rounds == [("1", "1"), ("2", "2")], out
    assert "capture 3 (15 frames), alignment 3 of part bracket: REJECTED: uncertain" in out
    assert "quality: fitness" in out and "error on the part" in out
    assert out.count("not sent:") == 1 and "10 more frames after alignment 1" in out
    assert "CORR_VALID" not in out  # nothing was sent, so no read-back


def test_serve_command_answers_on_the_port_it_prints(tmp_path):
    import re
    import signal

    import httpx

    cfg = tmp_path / "cell.toml"
    cfg.write_text('data_dir = "data"\n[api]\nport = 0\n[parts.bracket]\n'
                   'model = "sample:bracket"\n')
    proc = subprocess.Popen([sys.executable, "-m", "weldcorr", "serve", "--config", str(cfg)],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        line = proc.stdout.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        assert m, line + proc.stderr.read() if proc.poll() is not None else line
        url = f"http://127.0.0.1:{m.group(1)}"
        for _ in range(200):
            try:
                res = httpx.get(url + "/health", timeout=1)
                break
            except httpx.TransportError:
                if proc.poll() is not None:
                    pytest.fail(proc.stderr.read())
                import time

                time.sleep(0.1)
        assert res.status_code == 200 and res.json()["status"] == "ok"
        assert httpx.get(url + "/status", timeout=5).status_code == 401
        token = (tmp_path / "data" / "api-token").read_text().strip()
        st = httpx.get(url + "/status", headers={"Authorization": f"Bearer {token}"}, timeout=10)
        assert st.status_code == 200 and st.json()["controller"]["address"] == "127.0.0.1:7000"
        # A second service on the same data folder would mark the first one's running send as
        # failed at its start: it is refused, with one line naming the holder.
        second = subprocess.run([sys.executable, "-m", "weldcorr", "serve", "--config", str(cfg)],
                                cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert second.returncode == 2, second.stdout + second.stderr
        assert f"in use by another weldcorr service (pid {proc.pid})" in second.stderr
        assert "Traceback" not in second.stderr and len(second.stderr.splitlines()) == 1
        demo = subprocess.run([sys.executable, "-m", "weldcorr", "demo", "--data-dir",
                               str(tmp_path / "data")], capture_output=True, text=True, timeout=120)
        assert demo.returncode == 2 and "in use by another weldcorr service" in demo.stderr
        assert "Traceback" not in demo.stderr, demo.stderr
        assert httpx.get(url + "/health", timeout=5).status_code == 200  # the first one runs on
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert (tmp_path / "data" / "weldcorr.db").is_file()

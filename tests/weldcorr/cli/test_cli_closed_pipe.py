"""A reader that goes away (``weldcorr ... | head``) ends the command quietly: exit 141, as a
shell reports SIGPIPE, and no traceback on stderr."""

from __future__ import annotations

import subprocess
import sys


def test_a_closed_stdout_is_no_traceback():
    proc = subprocess.Popen([sys.executable, "-m", "weldcorr", "plan", "--part", "bracket",
                             "--samples", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before the first line is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert "Traceback" not in err and "BrokenPipeError" not in err


def test_an_open_stdout_gets_the_whole_output():
    proc = subprocess.run([sys.executable, "-m", "weldcorr", "plan", "--part", "bracket",
                           "--samples", "2"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "predicted accepted" in proc.stdout

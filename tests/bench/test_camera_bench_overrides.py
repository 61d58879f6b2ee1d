"""bench/camera_bench.py --registration: the overrides reach the pipeline configuration the
scenes run with, and a malformed or refused override is a usage error (exit 2), not a traceback."""

from __future__ import annotations

import pytest

from bench import pose_bench
from bench.camera_bench import main


@pytest.fixture
def clean_overrides():
    yield pose_bench.REGISTRATION_OVERRIDES
    pose_bench.REGISTRATION_OVERRIDES.clear()  # the module's dict outlives the call


def test_override_reaches_the_pipeline_config(clean_overrides, tmp_path, capsys):
    rc = main(["--presets", "kinect_v2", "--parts", "bracket", "--local", "1", "--global",
               "0", "--adversarial", "0", "--seed", "0", "--in-view", "--out", str(tmp_path),
               "--registration", '{"solver": {"translation_epsilon_m": 3e-5}}'])
    assert rc == 0
    assert "kinect_v2" in capsys.readouterr().out
    solver = pose_bench.pipeline_config("local").registration.solver
    assert solver.translation_epsilon_m == pytest.approx(3e-5)
    assert solver.rotation_epsilon_rad == pytest.approx(1e-5)  # the others keep their defaults


@pytest.mark.parametrize("text, says", [
    ("{not json", "not JSON"),
    ("[1, 2]", "expected a JSON object"),
    ('{"solver": {"translation_epsilon_m": -1}}', "translation_epsilon_m"),
    ('{"solver": {"no_such_key": 1}}', "no_such_key"),
])
def test_bad_override_is_a_usage_error(clean_overrides, tmp_path, capsys, text, says):
    with pytest.raises(SystemExit) as exc:
        main(["--in-view", "--out", str(tmp_path), "--registration", text])
    assert exc.value.code == 2
    assert says in capsys.readouterr().err
    assert clean_overrides == {}

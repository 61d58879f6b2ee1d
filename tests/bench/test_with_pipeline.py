"""bench.with_pipeline: the overrides reach the pipeline config a benchmark builds, for
camera_bench in process and for each tree's cost_bench child by its PYTHONPATH."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bench.with_pipeline import CHILD_PREFIX, ENV, _reference, main
from weldcorr.config.pipeline import BudgetConfig

ROOT = Path(__file__).resolve().parents[2]


def test_the_child_applies_its_trees_overrides(tmp_path) -> None:
    code = CHILD_PREFIX + (
        "\nfrom bench.pose_bench import pipeline_config\n"
        "c = pipeline_config('local')\n"
        "print(c.sensor.correlation_px, c.filters.budget.correlation_factor)\n")
    mine = {"sensor": {"correlation_px": 3.04}, "filters": {"budget": {
        "correlation_factor": 0.0}}}
    default = f"0.0 {BudgetConfig().correlation_factor}"
    for table, expected in (({str(ROOT): mine}, "3.04 0.0"),
                            ({str(tmp_path): mine}, default)):  # another tree's: not ours
        env = dict(os.environ, PYTHONPATH=str(ROOT), **{ENV: json.dumps(table)})
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                             capture_output=True, text=True, check=True)
        assert out.stdout.split() == expected.split()


def test_arguments_are_checked() -> None:
    assert main([]) == 2
    assert main(["pose_bench", "{}"]) == 2
    with pytest.raises(SystemExit, match="not JSON"):
        main(["camera_bench", "{sensor"])
    with pytest.raises(SystemExit, match="'current' and 'reference' only"):
        main(["cost_bench", '{"sensor": {}}'])
    assert _reference(["--seed", "0", "--reference", "."]) == str(Path(".").resolve())
    assert _reference(["--reference=.."]) == str(Path("..").resolve())
    assert _reference(["--seed", "0"]) is None

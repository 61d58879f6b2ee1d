"""``weldcorr align`` says what would help a refused capture: typed advice in --json, the help
line in the human text (real scenes, the real CLI)."""

from __future__ import annotations

import json

import pytest

from weldcorr.cli import main


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("advice") / "scene"
    assert main(["scene", "--part", "bracket", "--out", str(out), "--frames", "5",
                 "--seed", "1"]) == 0
    return out


def _two_frames(scene) -> list[str]:
    args = ["align", "--model", str(scene / "model.stl"), "--model-units", "mm",
            "--calibration", str(scene / "calibration.json")]
    for f in sorted(scene.glob("frame_*.npy"))[:2]:
        args += ["--scene", str(f)]
    return args


def test_an_uncertain_capture_is_told_to_take_more_frames(scene, capsys):
    capsys.readouterr()
    assert main([*_two_frames(scene), "--json"]) == 3
    data = json.loads(capsys.readouterr().out)
    reasons = data["reasons"]
    assert [r["code"] for r in reasons] == ["uncertain"], reasons
    assert "more_frames" in reasons[0]["advice"]
    assert "4 frames instead of 2" in reasons[0]["help"]
    assert main(_two_frames(scene)) == 3  # the human text carries the same line
    out = capsys.readouterr().out
    assert "what would help: more frames (4 frames instead of 2" in out, out


def test_a_missing_part_is_told_to_check_the_part(tmp_path, capsys):
    out = tmp_path / "missing"
    assert main(["scene", "--part", "bracket", "--out", str(out), "--frames", "2", "--seed", "3",
                 "--missing-part"]) == 0
    capsys.readouterr()
    assert main(["align", "--scene", str(out), "--json"]) == 3
    reasons = json.loads(capsys.readouterr().out)["reasons"]
    assert reasons and all(r["advice"] and r["help"] for r in reasons), reasons
    assert "check_part" in {a for r in reasons for a in r["advice"]}

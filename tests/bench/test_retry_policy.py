"""bench.retry_policy on real files: the cell's retry replayed from a run with the capture's
frames and one with more; runs that are not the same captures are refused in one line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from weldcorr.gates import UNCERTAIN_PREFIX

ROOT = Path(__file__).resolve().parents[2]
UNCERTAIN = {"code": "uncertain", "message": UNCERTAIN_PREFIX + "0.170 mm RMS over the part "
             "(max 0.14 mm), one standard deviation", "figures": {}, "advice": ["more_frames"]}
#: the same refusal where more frames would not help (a triangulating camera's static noise)
NEARER = {**UNCERTAIN, "advice": ["nearer_camera", "other_angle"]}
FITNESS = {"code": "fitness", "message": "fitness 0.4 < min 0.7", "figures": {}}


def _scene(name, accepted, mean, s_mm, s_deg=0.02, set_name="global", reasons=None):
    return {"name": name, "set": set_name, "truth_present": True, "accepted": accepted,
            "reasons": reasons if reasons is not None else ([] if accepted else [UNCERTAIN]),
            "mean_mm": mean, "max_mm": 1.5 * mean, "rot_deg": 0.02, "sigma_mm": s_mm,
            "sigma_deg": s_deg}


def _write(folder: Path, seed: int, frames: int, scenes: list[dict]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "pose_bench.json"
    path.write_text(json.dumps({"seed": seed, "frames": frames, "scenes": scenes}))
    return path


def _run(*args):
    return subprocess.run([sys.executable, "-m", "bench.retry_policy", *args], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)


def test_retry_takes_the_longer_capture_only_where_the_first_was_uncertain(tmp_path):
    first = [
        _scene("a", True, 0.05, 0.05),                      # accepted at once
        _scene("b", False, 0.10, 0.17),                     # uncertain, fine with more frames
        _scene("c", False, 0.20, 0.17),                     # uncertain, still too loose after
        _scene("d", False, 0.40, 0.17),                     # uncertain; more frames: accepted off
        _scene("e", False, 3.00, 0.10, reasons=[FITNESS, UNCERTAIN]),
        _scene("l", True, 0.05, 0.05, set_name="local"),
    ]
    more = [
        _scene("a", True, 9.0, 0.01),                       # never looked at: the first stood
        _scene("b", True, 0.08, 0.12),
        _scene("c", True, 0.10, 0.15),                      # over --mm 0.14: refused
        _scene("d", True, 0.35, 0.13),
        _scene("e", True, 0.05, 0.05),                      # another gate failed first: no retry
        _scene("l", True, 0.05, 0.05, set_name="local"),
    ]
    a = _write(tmp_path / "g5", 21, 5, first)
    b = _write(tmp_path / "g10", 21, 10, more)
    out = _run(f"{a}:{b}", "--mm", "0.14", "--json")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    by = {r["name"]: r for r in res["scenes"]}
    assert [by[n]["retried"] for n in "abcde"] == [0, 1, 1, 1, 0]
    assert [by[n]["policy"] for n in "abcde"] == ["in", "in", "refused", "outside", "refused"]
    wide = res["summary"]["wide"]
    assert wide["first"] == {"in": 1, "outside": 0, "refused": 4}
    assert wide["policy"] == {"in": 2, "outside": 1, "refused": 2} and wide["retried"] == 3
    assert res["summary"]["policy_meets_targets"] is False  # one accepted outside
    text = _run(f"{a}:{b}")
    assert "outside with the retry: d (retried 1x)" in text.stdout


def test_a_second_round_takes_a_third_run_only_where_the_second_was_still_uncertain(tmp_path):
    first = [
        _scene("a", True, 0.05, 0.05),
        _scene("b", False, 0.10, 0.17),                     # in after one round
        _scene("c", False, 0.20, 0.17),                     # over the limit after one: again
        _scene("d", False, 0.20, 0.17),                     # uncertain at 10 frames: again
        _scene("e", False, 0.20, 0.17),                     # another gate at 10 frames: stop
    ]
    more = [
        _scene("a", True, 9.0, 0.01),
        _scene("b", True, 0.08, 0.12),
        _scene("c", True, 0.10, 0.15),                      # accepted by default, over --mm
        _scene("d", False, 0.10, 0.16),
        _scene("e", False, 0.10, 0.05, reasons=[FITNESS]),
    ]
    third = [
        _scene("a", True, 9.0, 0.01),
        _scene("b", True, 9.0, 0.01),                       # never looked at
        _scene("c", True, 0.09, 0.11),
        _scene("d", True, 0.45, 0.12),                      # accepted outside in round two
        _scene("e", True, 0.05, 0.05),
    ]
    paths = [_write(tmp_path / f"g{n}", 3, n, rows)
             for n, rows in ((5, first), (10, more), (15, third))]
    out = _run(":".join(map(str, paths)), "--mm", "0.14", "--json")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    by = {r["name"]: r for r in res["scenes"]}
    assert [by[n]["retried"] for n in "abcde"] == [0, 1, 2, 2, 1]
    assert [by[n]["policy"] for n in "abcde"] == ["in", "in", "in", "outside", "refused"]
    wide = res["summary"]["wide"]
    assert wide["retried"] == 4 and wide["rounds"] == 6
    # one round only (the first two runs): c, d and e stay refused
    one = json.loads(_run(f"{paths[0]}:{paths[1]}", "--json").stdout)
    assert one["summary"]["wide"]["policy"] == {"in": 2, "outside": 0, "refused": 3}
    text = _run(":".join(map(str, paths)))
    assert "outside with the retry: d (retried 2x)" in text.stdout
    out = _run(f"{paths[0]}:{paths[2]}:{paths[1]}")  # 10 frames after 15: not more
    assert out.returncode != 0 and "not more than" in out.stderr


def test_runs_that_are_not_the_same_captures_are_refused(tmp_path):
    rows = [_scene("x", True, 0.1, 0.05)]
    a = _write(tmp_path / "a", 1, 5, rows)
    out = _run(f"{a}:{_write(tmp_path / 'b', 2, 10, rows)}")
    assert out.returncode != 0 and "pair runs of one seed" in out.stderr
    out = _run(f"{a}:{_write(tmp_path / 'c', 1, 5, rows)}")
    assert "not more than" in out.stderr and "Traceback" not in out.stderr
    # cached frames that differ: not the first frames of the longer capture
    d = _write(tmp_path / "d", 1, 10, rows)
    for folder, value in ((a.parent, 1.0), (d.parent, 2.0)):
        scene = folder / "scenes_seed1" / "x"
        scene.mkdir(parents=True)
        for i in range(10 if folder == d.parent else 5):
            np.save(scene / f"frame_{i:03d}.npy", np.full((2, 2, 3), value, np.float32))
    out = _run(f"{a}:{d}")
    assert out.returncode != 0 and "frames differ" in out.stderr
    # the digests the runs record decide where both have them, with no folder needed
    e = _write(tmp_path / "e", 1, 5, [{**rows[0], "frame_sha256": list("pqrst")}])
    f = _write(tmp_path / "f", 1, 10, [{**rows[0], "frame_sha256": list("pqrstuvwxy")}])
    assert _run(f"{e}:{f}").returncode == 0
    g = _write(tmp_path / "g", 1, 10, [{**rows[0], "frame_sha256": list("pqrsXuvwxy")}])
    out = _run(f"{e}:{g}")
    assert out.returncode != 0 and "frames differ" in out.stderr
    out = _run("no-colon-here.json")
    assert "expected FIRST" in out.stderr and "Traceback" not in out.stderr


def test_the_policy_skips_a_retry_whose_advice_is_not_more_frames(tmp_path):
    first = [
        _scene("b", False, 0.10, 0.17),                     # more frames advised: retried
        _scene("n", False, 0.10, 0.17, reasons=[NEARER]),   # nearer camera advised
        _scene("s", False, 0.10, 0.17),                     # still uncertain at 10, nearer then
    ]
    more = [
        _scene("b", True, 0.08, 0.12),
        _scene("n", True, 0.08, 0.12),
        _scene("s", False, 0.10, 0.16, reasons=[NEARER]),
    ]
    third = [_scene(n, True, 0.08, 0.10) for n in "bns"]
    paths = [_write(tmp_path / f"g{n}", 3, n, rows)
             for n, rows in ((5, first), (10, more), (15, third))]
    chain = ":".join(map(str, paths))
    res = json.loads(_run(chain, "--json").stdout)  # the default: more_frames_help
    assert res["when"] == "more_frames_help"
    by = {r["name"]: r for r in res["scenes"]}
    assert [by[n]["retried"] for n in "bns"] == [1, 0, 1]
    assert [by[n]["policy"] for n in "bns"] == ["in", "refused", "refused"]
    res = json.loads(_run(chain, "--when", "uncertain", "--json").stdout)
    by = {r["name"]: r for r in res["scenes"]}
    assert [by[n]["retried"] for n in "bns"] == [1, 1, 2]
    assert [by[n]["policy"] for n in "bns"] == ["in", "in", "in"]
    out = _run(chain, "--when", "always")
    assert out.returncode != 0 and "Traceback" not in out.stderr

"""``weldcorr align --json`` on a capture whose global search ran out of time: refused (exit 3)
with the typed reason ``search_cut`` beside the others, and what would help (real scenes, the
real CLI)."""

from __future__ import annotations

import json

from weldcorr.cli import main


def test_a_search_cut_by_its_budget_is_refused_and_says_so(tmp_path, capsys):
    out = tmp_path / "missing"
    assert main(["scene", "--part", "bracket", "--out", str(out), "--frames", "2", "--seed", "3",
                 "--missing-part"]) == 0
    cfg = tmp_path / "cut.toml"
    cfg.write_text("[registration.global_init]\nmax_search_s = 0.01\n")
    capsys.readouterr()
    assert main(["align", "--scene", str(out), "--config", str(cfg), "--json"]) == 3
    data = json.loads(capsys.readouterr().out)
    assert data["accepted"] is False
    cut = [r for r in data["reasons"] if r["code"] == "search_cut"]
    assert len(cut) == 1 and len(data["reasons"]) > 1, data["reasons"]  # beside its own reasons
    assert cut[0]["figures"]["limit_s"] == 0.01 and cut[0]["figures"]["value_s"] >= 0.01
    assert cut[0]["advice"] == ["check_part"] and "max_search_s" in cut[0]["help"]
    assert "registration.global" in data["timings_ms"]

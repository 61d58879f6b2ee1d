"""``weldcorr demo --part``: every shipped sample part, the camera benchmark's included."""

from __future__ import annotations

import pytest

from cad.parts import ALL_PARTS
from weldcorr.cli import main


def test_an_unknown_part_is_bad_input_naming_the_known_ones(capsys, tmp_path):
    code = main(["demo", "--part", "wheel", "--preview", str(tmp_path / "p.png")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert "'wheel'" in err and all(name in err for name in ALL_PARTS)


@pytest.mark.parametrize("part", ["flange", "tunnel"])
def test_a_benchmark_part_is_one_of_the_demo_cells_parts(part, tmp_path):
    from weldcorr.cli.demo import _demo_parts
    from weldcorr.config.cell import load_cell_config

    cfg = load_cell_config(None, data_dir=str(tmp_path), default_part=part,
                           parts=_demo_parts(part), camera={"source": "synthetic", "part": part})
    assert cfg.default_part == part and cfg.parts[part].model == f"sample:{part}"
    assert set(cfg.parts) == {"bracket", "tframe", "pipe", part}

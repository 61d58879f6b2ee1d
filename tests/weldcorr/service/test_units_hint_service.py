"""A part's model read in the wrong unit ([parts.NAME] units): the refused alignment's log line
names the likely unit. Real uvicorn, the files camera on a real scene folder."""

from __future__ import annotations

import logging

import numpy as np

from tests.weldcorr.service.conftest import AUTH_OP, FAST_PIPELINE, live_service, make_config


def test_a_model_in_the_wrong_unit_is_named_in_the_log(tmp_path, fake_controller, caplog):
    from cad.scene import displacement, write_scene

    scene = write_scene(tmp_path / "scene", part="bracket",
                        C=displacement(0.01, 0.0, 0.0, np.radians(2.0)), n_frames=1, seed=5)
    parts = {"bracket": {"model": "sample:bracket", "units": "cm", "pipeline": FAST_PIPELINE}}
    cfg = make_config(tmp_path / "d", fake_controller.port, parts=parts,
                      camera={"source": "files", "folder": str(scene), "frames": 1})
    caplog.set_level(logging.WARNING, logger="weldcorr.service.runtime")
    with live_service(cfg) as live:
        out = live.http.post("/cycle", json={}, headers=AUTH_OP)
        assert out.status_code == 200, out.text
        assert not out.json()["alignment"]["accepted"]
    said = [r.getMessage() for r in caplog.records if "may be in" in r.getMessage()]
    assert len(said) == 1, [r.getMessage() for r in caplog.records]
    assert "may be in millimetres, not centimetres" in said[0]
    assert said[0].endswith("check [parts.bracket] units")

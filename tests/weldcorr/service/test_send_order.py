"""An older capture's correction never replaces a newer one on the robot."""

from __future__ import annotations

from tests.weldcorr.service.conftest import AUTH_OP


def test_older_alignment_is_not_sent_after_a_newer_one(service, fake_controller):
    ids = []
    for _ in range(2):
        c = service.http.post("/captures", json={"frames": 3}, headers=AUTH_OP).json()
        a = service.http.post("/alignments", json={"capture_id": c["id"]}, headers=AUTH_OP)
        assert a.status_code == 201 and a.json()["accepted"], a.text
        ids.append(a.json()["id"])
    newer = service.http.post(f"/alignments/{ids[1]}/send", headers=AUTH_OP)
    assert newer.status_code == 200, newer.text
    sent_x = fake_controller.store.text("TRANSLX")
    older = service.http.post(f"/alignments/{ids[0]}/send", headers=AUTH_OP)
    assert older.status_code == 409, older.text
    assert "older correction never replaces a newer one" in older.json()["detail"]
    assert fake_controller.store.text("TRANSLX") == sent_x  # the robot keeps the newer one
    assert fake_controller.store.get("CORR_SEQ") == newer.json()["seq"]
    assert service.http.get(f"/alignments/{ids[0]}", headers=AUTH_OP).json()["send_state"] \
        == "not_sent"

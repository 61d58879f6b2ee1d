"""ControllerLink against a real fake controller: concurrent sends must not interleave."""

from __future__ import annotations

import asyncio

from weldcorr.config.cell import ControllerConfig
from weldcorr.service.controller import ControllerLink

NAMES = ("TRANSLX", "TRANSLY", "TRANSLZ", "ROTATEA", "ROTATEB", "ROTATEC")


def test_concurrent_sends_are_serialized(fake_controller_factory):
    from fake_controller.faults import FaultPlan

    fc = fake_controller_factory(faults=FaultPlan(latency_s=0.002))
    link = ControllerLink(ControllerConfig(host="127.0.0.1", port=fc.port))
    a = dict(x=1.0, y=2.0, z=3.0, a=0.1, b=0.2, c=0.3)
    b = dict(x=-50.0, y=-60.0, z=-70.0, a=-5.0, b=-6.0, c=-7.0)

    async def both():
        return await asyncio.gather(link.send_correction(a), link.send_correction(b))

    oa, ob = asyncio.run(both())
    assert oa.ok and ob.ok, (oa, ob)
    # each send got its own sequence number; the controller holds the later one's values
    assert sorted([oa.seq, ob.seq]) == [1, 2]
    last = a if oa.seq == 2 else b
    assert fc.store.text("CORR_SEQ") == "2"
    assert fc.store.text("CORR_VALID").upper() == "TRUE"
    got = [float(fc.store.text(n)) for n in NAMES]
    assert got == [last[k] for k in "xyzabc"]

"""The preview process of ProcessAligner: a worker that dies is shut down and replaced.

A real spawn pool; the worker is killed by what it is sent (an argument whose unpickling is
``os._exit``), as a crash in native code would end it.
"""

from __future__ import annotations

import os
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import pytest

from weldcorr.config.cell import CellConfig
from weldcorr.service.aligner import ProcessAligner


class _ExitOnUnpickle:
    """Unpickled in the worker as ``os._exit(3)``: the worker dies mid-task."""

    def __reduce__(self):
        return (os._exit, (3,))


class _Result:
    """What ProcessAligner.preview_png reads of an alignment result."""

    def __init__(self, scene) -> None:
        rng = np.random.default_rng(0)
        self.scene_points = scene
        self.model_points = rng.uniform(0.0, 0.1, (200, 3))
        self.table_normal = None

    def corrected_model_points(self) -> np.ndarray:
        return self.model_points + [0.002, 0.0, 0.0]

    def summary_lines(self) -> list[str]:
        return ["accepted"]


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="counts open files in /proc")
def test_a_dead_preview_worker_is_shut_down_and_the_next_picture_gets_a_new_one() -> None:
    aligner = ProcessAligner(CellConfig(name="preview-pool"))  # the alignment child: never used
    try:
        before = _open_fds()
        with pytest.raises(BrokenProcessPool) as info:
            aligner.preview_png(_Result(_ExitOnUnpickle()))
        # the traceback still holds the broken pool: its pipes and queues are closed all the same
        assert info.value is not None and _open_fds() == before
        png = aligner.preview_png(_Result(np.random.default_rng(1).uniform(0, 0.1, (500, 3))))
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    finally:
        aligner.close()

"""Which captures' frames to delete under ``[retention]`` (the record's rows always stay).

Oldest first: every capture older than ``max_age_days``, then, while the frames of the rest
add up to more than ``max_frames_gb``, the oldest of them. Never chosen: the newest capture, the
one just written, and those held by a job that still needs their frames (:class:`CaptureHolds`:
an alignment admitted and waiting for the worker, a cycle's captures until its last
alignment); a held capture's frames go at the first retention after it is let go.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Collection, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from weldcorr.config.ops import RetentionConfig

DAY_S = 86400.0


class CaptureHolds:
    """Captures whose frames retention must leave, each held by one or more jobs.

    ``lock`` is held by the store while it chooses and marks what to delete, so a capture is
    either held before retention looks, or already marked deleted when the hold is taken (and
    the job that wanted it gets the usual 409)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self._count: Counter[int] = Counter()

    def add(self, cid: int) -> None:
        with self.lock:
            self._count[cid] += 1

    def release(self, cid: int) -> None:
        with self.lock:
            self._count[cid] -= 1
            if self._count[cid] <= 0:
                del self._count[cid]

    def held(self) -> set[int]:
        """The held ids (call with :attr:`lock` held)."""
        return set(self._count)

    @contextmanager
    def holding(self) -> Iterator[Hold]:
        """A :class:`Hold` that lets go of whatever it holds at the end of the block."""
        hold = Hold(self)
        try:
            yield hold
        finally:
            hold.release_all()


class Hold:
    """One job's holds: :meth:`add` a capture as the job comes to need it (from any thread)."""

    def __init__(self, holds: CaptureHolds) -> None:
        self._holds = holds
        self._ids: list[int] = []
        self._lock = threading.Lock()

    def add(self, cid: int) -> None:
        self._holds.add(cid)
        with self._lock:
            self._ids.append(cid)

    def release_all(self) -> None:
        with self._lock:
            ids, self._ids = self._ids, []
        for cid in ids:
            self._holds.release(cid)


def purge_candidates(rows: Sequence[dict[str, Any]], cfg: RetentionConfig, *,
                     keep: Collection[int], now: float) -> list[tuple[int, str]]:
    """``(capture id, why)`` for each capture whose frames go, oldest first. ``rows``: the
    captures that still have frames (``id``, ``created_at``, ``frames_bytes``), in id order;
    ``keep``: ids never chosen (the newest row is added to them)."""
    if cfg.max_age_days is None and cfg.max_frames_gb is None:
        return []
    protected = set(keep)
    if rows:
        protected.add(rows[-1]["id"])
    out: list[tuple[int, str]] = []
    left = []
    for row in rows:
        age_days = (now - float(row["created_at"])) / DAY_S
        if (cfg.max_age_days is not None and age_days > cfg.max_age_days
                and row["id"] not in protected):
            out.append((row["id"], f"deleted by retention: older than max_age_days "
                        f"{cfg.max_age_days:g} ({age_days:.1f} days)"))
        else:
            left.append(row)
    if cfg.max_frames_gb is not None:
        cap = cfg.max_frames_gb * 1e9
        total = sum(int(r["frames_bytes"] or 0) for r in left)
        for row in left:
            if total <= cap:
                break
            if row["id"] in protected:
                continue
            total -= int(row["frames_bytes"] or 0)
            out.append((row["id"], f"deleted by retention: the stored frames were over "
                        f"max_frames_gb {cfg.max_frames_gb:g}"))
    out.sort()
    return out

"""The service's record: captures, alignments, sends and the controller's replies, in SQLite.

One file (``<data_dir>/weldcorr.db``, WAL mode, standard library ``sqlite3``, schema versions and
migrations in ``weldcorr.service.migrations``); each capture's frames are one compressed file,
``<data_dir>/captures/<id>/frames.npz`` (``weldcorr.service.frames_codec``; older captures'
``frame_NNN.npy`` still load). Paths in the record are relative to the data folder.
A capture row is written first as incomplete, then its frames, then it is marked complete: one
left incomplete by a crash is found at the next start, its partial files deleted, and it stays
in the record as incomplete (aligning it is refused, 409). Retention
(``weldcorr.service.retention``) deletes the oldest captures' frames past a cap; their rows stay
and say so. Every write to a robot is a row in ``sends`` naming who asked, the alignment and
capture, what was written and what the controller answered; alignments and sends carry their
provenance and the HTTP request id. An alignment's ``send_state`` (not_sent, sending, sent,
failed) is claimed atomically so that a correction is written at most once; a ``sending`` left by
a crash is marked failed on start.
One service per data folder (``weldcorr.service.dirlock``): a second one is refused at start.
"""

from __future__ import annotations

import json
import logging
import shutil
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from weldcorr.config.ops import RetentionConfig
from weldcorr.errors import ConfigError, ConflictError, NotFoundError
from weldcorr.service import frames_codec, migrations
from weldcorr.service.dirlock import DataDirLock
from weldcorr.service.logs import current_request_id
from weldcorr.service.retention import CaptureHolds, Hold, purge_candidates

log = logging.getLogger(__name__)

class StoreEvents(Protocol):
    """What the record reports as it is written (``weldcorr.service.metrics.Metrics``)."""

    def capture(self, meta: dict[str, Any]) -> None: ...
    def alignment(self, part: str, result: dict[str, Any]) -> None: ...
    def send_finished(self, ok: bool, step: str | None) -> None: ...
    def frames_stored(self, total_bytes: int, purged: int = 0) -> None: ...


def _row(cur: sqlite3.Cursor, row: tuple) -> dict[str, Any]:
    return {d[0]: v for d, v in zip(cur.description, row, strict=True)}


class Store:
    """Thread-safe access to the database (one connection, one lock; every call is short)."""

    def __init__(self, data_dir: Path, *, retention: RetentionConfig | None = None,
                 events: StoreEvents | None = None) -> None:
        self.data_dir = Path(data_dir).absolute()  # not the working directory's to change
        self.path = self.data_dir / "weldcorr.db"
        self.retention = retention or RetentionConfig()
        self.holds = CaptureHolds()  # captures a job still needs: retention leaves them
        self.events = events
        try:
            for folder in (self.data_dir / "captures", self.data_dir / "previews"):
                folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"data_dir: cannot keep the record in {self.data_dir} "
                              f"({exc.strerror or exc})") from None
        self._dir_lock = DataDirLock(self.data_dir)  # before anything is read or recovered
        self._lock = threading.Lock()
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        except (OSError, sqlite3.Error) as exc:
            self._dir_lock.release()
            raise ConfigError(f"data_dir: cannot keep the record in {self.data_dir} "
                              f"({getattr(exc, 'strerror', None) or exc})") from None
        try:
            self._db.row_factory = _row
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.row_factory = None
            self.schema_found, self.schema_version = migrations.migrate(self._db, self.path)
            self._db.row_factory = _row
            self.interrupted_sends = self._recover()
            self.incomplete_captures = self._recover_captures()
        except (sqlite3.Error, ConfigError) as exc:  # not a database, or not ours: leave it
            self._db.close()
            self._dir_lock.release()
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(f"data_dir: {self.path} cannot be used as the record ({exc}); "
                              "move it away to start a new record") from None
        self.apply_retention()  # a cap lowered since the last run applies at once

    def close(self) -> None:
        with self._lock:
            self._db.close()
        self._dir_lock.release()

    def _exec(self, sql: str, args: tuple = ()) -> sqlite3.Cursor:
        with self._lock:
            return self._db.execute(sql, args)

    def _one(self, sql: str, args: tuple = ()) -> dict[str, Any] | None:
        with self._lock:
            return self._db.execute(sql, args).fetchone()

    def _all(self, sql: str, args: tuple = ()) -> list[dict[str, Any]]:
        with self._lock:
            return self._db.execute(sql, args).fetchall()

    def _recover(self) -> int:
        """Sends cut off by a crash or restart: outcome unknown, so recorded as failed."""
        cur = self._exec(
            "UPDATE sends SET ok=0, finished_at=?, error=? WHERE finished_at IS NULL",
            (time.time(), "service stopped during the send; outcome unknown, treat as not sent"),
        )
        self._exec("UPDATE alignments SET send_state='failed' WHERE send_state='sending'")
        return cur.rowcount

    def _recover_captures(self) -> int:
        """Captures left incomplete by a crash: delete their partial files (the rows stay,
        marked incomplete); delete frame files no row names."""
        rows = self._all("SELECT id, frames_dir FROM captures WHERE complete=0"
                         " AND purge_reason IS NULL")
        for row in rows:
            self._delete_frames(row["id"], row["frames_dir"])
            self._exec("UPDATE captures SET purge_reason=?, frames_bytes=0 WHERE id=?",
                       ("incomplete: the service stopped while the frames were written", row["id"]))
        known = {r["id"] for r in self._all("SELECT id FROM captures")}
        for folder in (self.data_dir / "captures").iterdir():
            stray = not folder.name.isdigit() or int(folder.name) not in known
            if folder.is_dir() and stray:
                shutil.rmtree(folder, ignore_errors=True)
            for part in folder.glob("*.part") if folder.is_dir() else ():
                part.unlink(missing_ok=True)
        if rows:
            log.warning("%d capture(s) were cut off while their frames were written (ids %s); "
                        "kept in the record as incomplete, partial files deleted",
                        len(rows), ", ".join(str(r["id"]) for r in rows))
        return len(rows)

    def _folder(self, frames_dir: str) -> Path:
        """A capture folder from the record (relative to the data folder; an older absolute
        one as it is)."""
        p = Path(frames_dir)
        return p if p.is_absolute() else self.data_dir / p

    def _delete_frames(self, cid: int, frames_dir: str) -> None:
        folder = self._folder(frames_dir) if frames_dir else (
            self.data_dir / "captures" / f"{cid:06d}")
        if folder.is_dir():
            for f in folder.iterdir():
                if f.name != "calibration.json":
                    f.unlink(missing_ok=True)

    def frames_bytes(self) -> int:
        row = self._one("SELECT COALESCE(SUM(frames_bytes), 0) AS n FROM captures"
                        " WHERE complete=1 AND purged_at IS NULL")
        return int(row["n"]) if row else 0

    def _report_frames(self, purged: int = 0) -> None:
        if self.events is not None:
            self.events.frames_stored(self.frames_bytes(), purged)

    # captures ---------------------------------------------------------------------------------
    def add_capture(self, *, requested_by: str, source: str, frames: list[np.ndarray],
                    T_base_camera: np.ndarray | None, meta: dict[str, Any],
                    hold: Hold | None = None) -> int:
        """Record a capture: the row (incomplete), its frames, then the row marked complete;
        then retention. Returns the capture id. With ``hold``, the capture is held by it
        (retention leaves its frames) from before the first retention that could delete them."""
        cur = self._exec(
            "INSERT INTO captures (created_at, requested_by, source, n_frames, shape, frames_dir,"
            " T_base_camera, meta, complete, frames_format, request_id)"
            " VALUES (?, ?, ?, ?, ?, '', ?, ?, 0, 'npz', ?)",
            (time.time(), requested_by, source, len(frames), json.dumps(list(frames[0].shape)),
             None if T_base_camera is None else json.dumps(np.asarray(T_base_camera).tolist()),
             json.dumps(meta), current_request_id()),
        )
        cid = int(cur.lastrowid)
        rel = f"captures/{cid:06d}"
        self._exec("UPDATE captures SET frames_dir=? WHERE id=?", (rel, cid))
        folder = self.data_dir / rel
        size = frames_codec.write_frames(folder, frames)
        if T_base_camera is not None:
            (folder / "calibration.json").write_text(
                json.dumps({"matrix": np.asarray(T_base_camera).tolist()}))
        self._exec("UPDATE captures SET complete=1, frames_bytes=? WHERE id=?",
                   (frames_codec.folder_bytes(folder) or size, cid))
        if self.events is not None:
            self.events.capture(meta)
        if hold is not None:
            hold.add(cid)
        self.apply_retention(keep=cid)
        return cid

    def apply_retention(self, keep: int | None = None, now: float | None = None) -> list[int]:
        """Delete frames past the configured caps, oldest first (never capture ``keep``, the
        newest, nor one in :attr:`holds`); returns the ids whose frames were deleted."""
        with self.holds.lock:  # chosen and marked before a new hold can be taken
            rows = self._all("SELECT id, created_at, frames_bytes FROM captures WHERE complete=1"
                             " AND purged_at IS NULL ORDER BY id")
            protected = self.holds.held() | ({keep} if keep is not None else set())
            ids = purge_candidates(rows, self.retention, keep=protected,
                                   now=time.time() if now is None else now)
            dirs = [self._mark_purged(cid, why) for cid, why in ids]
        for (cid, _), frames_dir in zip(ids, dirs, strict=True):
            self._delete_frames(cid, frames_dir)
        if ids:
            log.info("retention: frames of %d capture(s) deleted (%s)", len(ids),
                     ", ".join(f"{c}: {w}" for c, w in ids))
        self._report_frames(len(ids))
        return [c for c, _ in ids]

    def purge_frames(self, cid: int, reason: str) -> None:
        """Delete capture ``cid``'s frames; its row stays and says when and why."""
        self._delete_frames(cid, self._mark_purged(cid, reason))

    def _mark_purged(self, cid: int, reason: str) -> str:
        """Mark capture ``cid``'s frames deleted (aligning it is refused from now on); returns
        its frames folder."""
        row = self._one("SELECT frames_dir FROM captures WHERE id=?", (cid,))
        if row is None:
            raise NotFoundError(f"capture {cid} does not exist")
        self._exec("UPDATE captures SET purged_at=?, purge_reason=? WHERE id=?",
                   (time.time(), reason, cid))
        return row["frames_dir"]

    def capture(self, cid: int) -> dict[str, Any] | None:
        row = self._one("SELECT * FROM captures WHERE id=?", (cid,))
        if row is not None:
            row["shape"] = json.loads(row["shape"])
            row["meta"] = json.loads(row["meta"])
            t = row["T_base_camera"]
            row["T_base_camera"] = None if t is None else json.loads(t)
            row["complete"] = bool(row["complete"])
            row["frames_kept"] = row["complete"] and row["purged_at"] is None
        return row

    def frames(self, cid: int) -> list[np.ndarray]:
        """The frames of capture ``cid``; ConflictError when they are not there to align (an
        incomplete capture, frames deleted by retention, files lost or damaged)."""
        row = self._one("SELECT frames_dir, n_frames, complete, purged_at, purge_reason"
                        " FROM captures WHERE id=?", (cid,))
        if row is None:
            raise NotFoundError(f"capture {cid} does not exist")
        if not row["complete"]:
            raise ConflictError(f"capture {cid} is incomplete: the service stopped while its "
                                "frames were written; capture again")
        if row["purged_at"] is not None:
            raise ConflictError(f"capture {cid} has no frames any more: {row['purge_reason']}; "
                                "its record and alignments are kept; capture again")
        try:
            return frames_codec.read_frames(self._folder(row["frames_dir"]), row["n_frames"])
        except frames_codec.FrameStoreError as exc:
            raise ConflictError(f"capture {cid}: its frames cannot be read ({exc}); "
                                "capture again") from None

    # alignments -------------------------------------------------------------------------------
    def add_alignment(self, *, capture_id: int, part: str, requested_by: str,
                      result: dict[str, Any], provenance: dict[str, Any] | None = None) -> int:
        cur = self._exec(
            "INSERT INTO alignments (capture_id, part, created_at, requested_by, accepted, result,"
            " provenance, request_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (capture_id, part, time.time(), requested_by, int(bool(result["accepted"])),
             json.dumps(result), _json_or_none(provenance), current_request_id()),
        )
        if self.events is not None:
            self.events.alignment(part, result)
        return int(cur.lastrowid)

    def set_preview(self, aid: int, path: Path) -> None:
        try:  # relative to the data folder, like every path in the record
            stored = str(Path(path).resolve().relative_to(self.data_dir.resolve()))
        except ValueError:
            stored = str(Path(path).resolve())
        self._exec("UPDATE alignments SET preview=? WHERE id=?", (stored, aid))

    def alignment(self, aid: int) -> dict[str, Any] | None:
        row = self._one("SELECT * FROM alignments WHERE id=?", (aid,))
        return None if row is None else self._alignment_out(row)

    def _alignment_out(self, row: dict[str, Any]) -> dict[str, Any]:
        row["result"] = json.loads(row["result"])
        row["accepted"] = bool(row["accepted"])
        row["provenance"] = _loads_or_none(row.get("provenance"))
        if row.get("preview"):
            row["preview"] = str(self._folder(row["preview"]))
        row["sends"] = self.sends_for(row["id"])
        return row

    def alignments(self, limit: int = 50, before: int | None = None) -> list[dict[str, Any]]:
        rows = self._all(
            "SELECT a.*, c.created_at AS capture_created_at FROM alignments a"
            " JOIN captures c ON c.id = a.capture_id WHERE a.id < ? ORDER BY a.id DESC LIMIT ?",
            (before if before is not None else 2**62, limit),
        )
        return [self._alignment_out(r) for r in rows]

    def counts(self) -> dict[str, int]:
        return {t: self._one(f"SELECT COUNT(*) AS n FROM {t}")["n"]  # noqa: S608 - fixed names
                for t in ("captures", "alignments", "sends")}

    # sends ------------------------------------------------------------------------------------
    def claim_send(self, aid: int) -> bool:
        """Atomically move an accepted, unsent alignment to ``sending``; False if not possible."""
        cur = self._exec(
            "UPDATE alignments SET send_state='sending' WHERE id=? AND accepted=1"
            " AND send_state IN ('not_sent', 'failed')", (aid,))
        return cur.rowcount == 1

    def start_send(self, *, alignment_id: int, capture_id: int, requested_by: str,
                   controller: str, mode: str, correction: dict[str, float],
                   provenance: dict[str, Any] | None = None) -> int:
        cur = self._exec(
            "INSERT INTO sends (alignment_id, capture_id, requested_by, started_at, controller,"
            " mode, correction, provenance, request_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (alignment_id, capture_id, requested_by, time.time(), controller, mode,
             json.dumps(correction), _json_or_none(provenance), current_request_id()))
        return int(cur.lastrowid)

    def finish_send(self, sid: int, *, ok: bool, seq: int | None = None,
                    read_back: dict[str, str] | None = None, error: str | None = None,
                    step: str | None = None, answer: str | None = None) -> None:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                self._db.execute(
                    "UPDATE sends SET finished_at=?, ok=?, seq=?, read_back=?, error=?, step=?,"
                    " answer=? WHERE id=?",
                    (time.time(), int(ok), seq,
                     None if read_back is None else json.dumps(read_back),
                     error, step, answer, sid))
                self._db.execute(
                    "UPDATE alignments SET send_state=? WHERE id=(SELECT alignment_id FROM sends"
                    " WHERE id=?)", ("sent" if ok else "failed", sid))
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        if self.events is not None:
            self.events.send_finished(ok, step)

    def send(self, sid: int) -> dict[str, Any] | None:
        row = self._one("SELECT * FROM sends WHERE id=?", (sid,))
        return None if row is None else _send_out(row)

    def sends_for(self, aid: int) -> list[dict[str, Any]]:
        rows = self._all("SELECT * FROM sends WHERE alignment_id=? ORDER BY id", (aid,))
        return [_send_out(r) for r in rows]

    def last_sent(self) -> dict[str, Any] | None:
        row = self._one("SELECT * FROM sends WHERE ok=1 ORDER BY id DESC LIMIT 1")
        return None if row is None else _send_out(row)


def _json_or_none(data: dict[str, Any] | None) -> str | None:
    return None if data is None else json.dumps(data, sort_keys=True)


def _loads_or_none(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _send_out(row: dict[str, Any]) -> dict[str, Any]:
    row["correction"] = json.loads(row["correction"])
    row["provenance"] = _loads_or_none(row.get("provenance"))
    row["read_back"] = None if row["read_back"] is None else json.loads(row["read_back"])
    row["ok"] = None if row["ok"] is None else bool(row["ok"])
    return row

"""The service's record: captures, alignments, sends and the controller's replies, in SQLite.

One file (``<data_dir>/weldcorr.db``, WAL mode, standard library ``sqlite3``); frames are kept as
``.npy`` files under ``<data_dir>/captures/<id>/``. Every write to a robot is a row in ``sends``
naming who asked, the alignment and capture, what was written and what the controller answered.
An alignment's ``send_state`` (not_sent, sending, sent, failed) is claimed atomically so that a
correction is written at most once; a ``sending`` left by a crash is marked failed on start.
One service per data folder (``weldcorr.service.dirlock``): a second one is refused at start.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from weldcorr.errors import ConfigError
from weldcorr.service.dirlock import DataDirLock

SCHEMA = """
CREATE TABLE IF NOT EXISTS captures (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    created_at REAL NOT NULL,
    requested_by TEXT NOT NULL,
    source TEXT NOT NULL,
    n_frames INTEGER NOT NULL,
    shape TEXT NOT NULL,
    frames_dir TEXT NOT NULL,
    T_base_camera TEXT,
    meta TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS alignments (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    capture_id INTEGER NOT NULL REFERENCES captures(id),
    part TEXT NOT NULL,
    created_at REAL NOT NULL,
    requested_by TEXT NOT NULL,
    accepted INTEGER NOT NULL,
    result TEXT NOT NULL,
    preview TEXT,
    send_state TEXT NOT NULL DEFAULT 'not_sent'
);
CREATE TABLE IF NOT EXISTS sends (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    alignment_id INTEGER NOT NULL REFERENCES alignments(id),
    capture_id INTEGER NOT NULL,
    requested_by TEXT NOT NULL,
    started_at REAL NOT NULL,
    finished_at REAL,
    ok INTEGER,
    controller TEXT NOT NULL,
    mode TEXT NOT NULL,
    correction TEXT NOT NULL,
    seq INTEGER,
    read_back TEXT,
    error TEXT,
    step TEXT,
    answer TEXT
);
CREATE INDEX IF NOT EXISTS sends_by_alignment ON sends(alignment_id);
"""


def _row(cur: sqlite3.Cursor, row: tuple) -> dict[str, Any]:
    return {d[0]: v for d, v in zip(cur.description, row, strict=True)}


class Store:
    """Thread-safe access to the database (one connection, one lock; every call is short)."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = Path(data_dir)
        self.path = self.data_dir / "weldcorr.db"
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
            self._db.executescript(SCHEMA)
            self.interrupted_sends = self._recover()
        except sqlite3.Error as exc:  # not a database, or not ours: leave it as it is
            self._db.close()
            self._dir_lock.release()
            raise ConfigError(f"data_dir: {self.path} cannot be used as the record ({exc}); "
                              "move it away to start a new record") from None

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

    # captures ---------------------------------------------------------------------------------
    def add_capture(self, *, requested_by: str, source: str, frames: list[np.ndarray],
                    T_base_camera: np.ndarray | None, meta: dict[str, Any]) -> int:
        """Record a capture and write its frames as ``.npy`` files; returns the capture id."""
        cur = self._exec(
            "INSERT INTO captures (created_at, requested_by, source, n_frames, shape, frames_dir,"
            " T_base_camera, meta) VALUES (?, ?, ?, ?, ?, '', ?, ?)",
            (time.time(), requested_by, source, len(frames), json.dumps(list(frames[0].shape)),
             None if T_base_camera is None else json.dumps(np.asarray(T_base_camera).tolist()),
             json.dumps(meta)),
        )
        cid = int(cur.lastrowid)
        folder = self.data_dir / "captures" / f"{cid:06d}"
        folder.mkdir(parents=True, exist_ok=True)
        for i, frame in enumerate(frames):
            np.save(folder / f"frame_{i:03d}.npy", frame, allow_pickle=False)
        if T_base_camera is not None:
            (folder / "calibration.json").write_text(
                json.dumps({"matrix": np.asarray(T_base_camera).tolist()}))
        self._exec("UPDATE captures SET frames_dir=? WHERE id=?", (str(folder), cid))
        return cid

    def capture(self, cid: int) -> dict[str, Any] | None:
        row = self._one("SELECT * FROM captures WHERE id=?", (cid,))
        if row is not None:
            row["shape"] = json.loads(row["shape"])
            row["meta"] = json.loads(row["meta"])
            t = row["T_base_camera"]
            row["T_base_camera"] = None if t is None else json.loads(t)
        return row

    def frames(self, cid: int) -> list[np.ndarray]:
        row = self._one("SELECT frames_dir, n_frames FROM captures WHERE id=?", (cid,))
        if row is None:
            return []
        folder = Path(row["frames_dir"])
        return [np.load(folder / f"frame_{i:03d}.npy", allow_pickle=False)
                for i in range(row["n_frames"])]

    # alignments -------------------------------------------------------------------------------
    def add_alignment(self, *, capture_id: int, part: str, requested_by: str,
                      result: dict[str, Any]) -> int:
        cur = self._exec(
            "INSERT INTO alignments (capture_id, part, created_at, requested_by, accepted, result)"
            " VALUES (?, ?, ?, ?, ?, ?)",
            (capture_id, part, time.time(), requested_by, int(bool(result["accepted"])),
             json.dumps(result)),
        )
        return int(cur.lastrowid)

    def set_preview(self, aid: int, path: Path) -> None:
        self._exec("UPDATE alignments SET preview=? WHERE id=?", (str(path), aid))

    def alignment(self, aid: int) -> dict[str, Any] | None:
        row = self._one("SELECT * FROM alignments WHERE id=?", (aid,))
        return None if row is None else self._alignment_out(row)

    def _alignment_out(self, row: dict[str, Any]) -> dict[str, Any]:
        row["result"] = json.loads(row["result"])
        row["accepted"] = bool(row["accepted"])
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
                   controller: str, mode: str, correction: dict[str, float]) -> int:
        cur = self._exec(
            "INSERT INTO sends (alignment_id, capture_id, requested_by, started_at, controller,"
            " mode, correction) VALUES (?, ?, ?, ?, ?, ?, ?)",
            (alignment_id, capture_id, requested_by, time.time(), controller, mode,
             json.dumps(correction)))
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

    def send(self, sid: int) -> dict[str, Any] | None:
        row = self._one("SELECT * FROM sends WHERE id=?", (sid,))
        return None if row is None else _send_out(row)

    def sends_for(self, aid: int) -> list[dict[str, Any]]:
        rows = self._all("SELECT * FROM sends WHERE alignment_id=? ORDER BY id", (aid,))
        return [_send_out(r) for r in rows]

    def last_sent(self) -> dict[str, Any] | None:
        row = self._one("SELECT * FROM sends WHERE ok=1 ORDER BY id DESC LIMIT 1")
        return None if row is None else _send_out(row)


def _send_out(row: dict[str, Any]) -> dict[str, Any]:
    row["correction"] = json.loads(row["correction"])
    row["read_back"] = None if row["read_back"] is None else json.loads(row["read_back"])
    row["ok"] = None if row["ok"] is None else bool(row["ok"])
    return row

"""One service per data folder: an exclusive lock on ``<data_dir>/weldcorr.lock``.

Two services on one record would undo each other's guarantees: a service starting marks every
unfinished send as failed (``Store._recover``), which would be a lie about a send the other one
is making. The lock is an OS file lock (``flock`` on POSIX, ``msvcrt.locking`` on Windows): the
operating system drops it when the process ends, however it ends, so no stale lock is left.
The file holds the process id of the holder, for the error message.
"""

from __future__ import annotations

import os
from pathlib import Path

from weldcorr.errors import ConfigError

LOCK_NAME = "weldcorr.lock"


def _try_lock(fd: int) -> bool:
    """Take the exclusive lock on ``fd`` without waiting; False when another holder has it."""
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def _read_holder(fd: int) -> str:
    """The process id the holder wrote, or "unknown"."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        return os.read(fd, 32).decode("ascii", "replace").strip() or "unknown"
    except OSError:  # Windows: the holder's locked byte cannot be read
        return "unknown"


class DataDirLock:
    """Held from construction until ``release()`` (or the end of the process)."""

    def __init__(self, data_dir: Path) -> None:
        self.path = Path(data_dir) / LOCK_NAME
        try:
            self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ConfigError(f"data_dir: cannot create {self.path} ({exc.strerror})") from None
        if not _try_lock(self._fd):
            holder = _read_holder(self._fd)
            os.close(self._fd)
            self._fd = None
            raise ConfigError(f"data_dir: {self.path.parent} is in use by another weldcorr "
                              f"service (pid {holder}); run one service per data folder")
        os.ftruncate(self._fd, 0)
        os.lseek(self._fd, 0, os.SEEK_SET)
        os.write(self._fd, f"{os.getpid()}\n".encode())

    def release(self) -> None:
        """Give the folder free again (closing the file drops the lock)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

"""Replay frames from a folder, the way many cameras' own software drops captures.

The folder holds frame files matching a pattern (default ``frame_*.npy``: (H, W, 3) float32,
camera coordinates, metres, NaN = no return; the layout ``weldcorr scene`` writes) and optionally a
``calibration.json`` (``T_base_camera``) and ``ground_truth.json`` (the true C, for tests). A
capture of ``n`` frames takes the next ``n`` files in name order and wraps around at the end
(``more`` takes the next ones the last capture did not use: the folder is taken as one scene).
Every scene format of ``weldcorr.sources.formats`` is read when the pattern selects it
(``pattern = "*.pcd"``, ``"*.e57"``, ``"*.png"``, ``"*.mcap"`` ...); a file with several frames
(a rosbag2 storage file, an E57 with several scans) gives each of them in turn, one frame each.
``[camera.options]``: ``scene_units`` ("m" or "mm"), ``intrinsics`` (a JSON file, relative to
the folder: depth images need it; unorganized clouds are projected into the image with it) and
``topic`` (the rosbag2 PointCloud2 topic).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from weldcorr.errors import ConfigError, InputError
from weldcorr.sources.base import Capture, check_frames

if TYPE_CHECKING:
    from weldcorr.config.cell import CellConfig


class FilesSource:
    """Frames read from ``folder``; fresh file list on every capture (new files are seen)."""

    name = "files"

    def __init__(self, folder: Path, pattern: str = "frame_*.npy", *, scene_units: str = "m",
                 intrinsics: str | Path | None = None, topic: str | None = None) -> None:
        from weldcorr.sources.formats import SceneOptions, load_intrinsics

        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise ConfigError(f"camera.folder: {self.folder} is not a folder")
        if scene_units not in ("m", "mm"):
            raise ConfigError(f"camera.options.scene_units: {scene_units!r}; use m or mm")
        for key, value in (("intrinsics", intrinsics), ("topic", topic)):
            if value is not None and not isinstance(value, str | Path):
                raise ConfigError(f"camera.options.{key}: {value!r}; expected a string")
        if topic is not None:
            from weldcorr.sources.formats import SCENE_SUFFIXES, rosbag

            suffix = Path(pattern).suffix.lower()  # a pattern of one other format: no bags
            if suffix in SCENE_SUFFIXES and suffix not in rosbag.SUFFIXES:
                raise ConfigError(f"camera.options.topic: {topic!r} applies to rosbag2 files "
                                  f"({', '.join(rosbag.SUFFIXES)}), and camera.pattern "
                                  f"{pattern!r} selects {suffix} files; drop the topic or "
                                  "set a pattern such as '*.mcap'")
        intr = None
        if intrinsics is not None:
            try:
                intr = load_intrinsics(self.folder / intrinsics)
            except InputError as exc:
                raise ConfigError(f"camera.options.intrinsics: {exc}") from None
        self._options = SceneOptions(units=scene_units, intrinsics=intr, topic=topic,
                                     units_flag="camera.options.scene_units")
        self._cache: dict[Path, tuple[tuple[int, int], list[np.ndarray]]] = {}
        self.pattern = pattern
        self._next = 0
        self._used: list[str] = []  # the files of the last capture and of ``more`` since
        self.captures = 0

    @classmethod
    def from_config(cls, cfg: CellConfig) -> FilesSource:
        """The source of ``[camera]``; a folder calibration that does not load, or none at all
        while the cell has none either, is a ConfigError now rather than at the first alignment."""
        if cfg.camera.folder is None:
            raise ConfigError("camera.folder: the files source needs a folder")
        opts = dict(cfg.camera.options)
        known = {"scene_units", "intrinsics", "topic"}
        if set(opts) - known:
            raise ConfigError(f"camera.options for files: unknown {sorted(set(opts) - known)}; "
                              f"known: {', '.join(sorted(known))}")
        source = cls(cfg.camera.folder, cfg.camera.pattern, **opts)
        calib = source.folder / "calibration.json"
        if calib.exists():
            try:
                source._calibration()
            except InputError as exc:
                raise ConfigError(f"camera.folder: {exc}") from None
        elif cfg.calibration is None:
            raise ConfigError(f"camera.folder: {source.folder} has no calibration.json and the "
                              "cell sets no calibration; alignments need T_base_camera")
        return source

    def files(self) -> list[Path]:
        return sorted(p for p in self.folder.glob(self.pattern) if p.is_file())

    def items(self) -> list[str]:
        """One name per frame: the file's name, ``name#i`` for a file of several frames."""
        from weldcorr.sources.formats import e57, rosbag

        several = e57.SUFFIXES + rosbag.SUFFIXES  # only these are read to count their frames
        out = []
        for p in self.files():
            n = len(self._frames_of(p)) if p.suffix.lower() in several else 1
            out += [p.name] if n == 1 else [f"{p.name}#{i}" for i in range(n)]
        return out

    def _frames_of(self, path: Path) -> list[np.ndarray]:
        from weldcorr.sources.formats import read_path

        st = path.stat()
        key = (st.st_mtime_ns, st.st_size)
        if path not in self._cache or self._cache[path][0] != key:
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[path] = (key, read_path(path, self._options))
        return self._cache[path][1]

    def _frame(self, item: str) -> np.ndarray:
        name, _, index = item.partition("#")
        return self._frames_of(self.folder / name)[int(index or 0)]

    def capture(self, n: int) -> Capture:
        """The next ``n`` frames (wrapping), with the folder's calibration when it has one."""
        files = self.items()
        if not files:
            raise InputError(f"files source: no files matching {self.pattern!r} in {self.folder}")
        picked = [files[(self._next + i) % len(files)] for i in range(min(n, len(files)))]
        self._next = (self._next + len(picked)) % len(files)
        self._used = list(picked)
        return self._capture_of(picked)

    def _capture_of(self, picked: list[str]) -> Capture:
        frames = [self._frame(p) for p in picked]
        flat = [p for p, f in zip(picked, frames, strict=True) if f.ndim != 3]
        if flat:
            raise InputError(f"files source: {flat[0]} is an unorganized cloud; set "
                             "camera.options.intrinsics (the camera's intrinsics file) so it is "
                             "projected into the camera's image")
        meta: dict[str, Any] = {"source": self.name, "files": list(picked)}
        truth = self.folder / "ground_truth.json"
        if truth.is_file():
            meta["C_true"] = json.loads(truth.read_text())["matrix"]
        self.captures += 1
        checked = check_frames(frames, f"files source {self.folder}")
        return Capture(checked, self._calibration(), meta)

    def more(self, n: int) -> Capture:
        """Up to ``n`` more files of the folder (its one scene) that the last capture and the
        ``more`` calls since have not used; InputError when none is left (never a file twice)."""
        files = self.items()
        onward = files[self._next:] + files[:self._next]  # in the order capture takes them
        picked = [p for p in onward if p not in self._used][:n]
        if not picked:
            raise InputError(f"files source: no frames left in {self.folder} that the capture "
                             f"has not used ({len(files)} files)")
        self._next = (files.index(picked[-1]) + 1) % len(files)
        self._used += picked
        return self._capture_of(picked)

    def _calibration(self) -> np.ndarray | None:
        path = self.folder / "calibration.json"
        if not path.is_file():
            return None
        from weldcorr.calibration import load_calibration

        return load_calibration(path)

    def describe(self) -> dict[str, Any]:
        return {"source": self.name, "folder": str(self.folder), "pattern": self.pattern,
                "files": len(self.files()), "captures": self.captures}

    def close(self) -> None:
        return None


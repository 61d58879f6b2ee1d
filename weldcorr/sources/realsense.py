"""Intel RealSense depth cameras through ``pyrealsense2`` (loaded only when this source is used).

Install ``pyrealsense2`` on the cell PC and set ``[camera] source = "realsense"``; options in
``[camera.options]``: ``width`` (848), ``height`` (480), ``fps`` (30), ``serial`` (first device).
Frames are deprojected with the depth stream's own intrinsics into organized (H, W, 3) camera
coordinates in metres (RealSense optical frame: x right, y down, z forward), NaN where depth is 0.
The cell's calibration file gives ``T_base_camera``. Not run on the build machines (no device).
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Any

import numpy as np

from weldcorr.errors import ConfigError, InputError
from weldcorr.sources.base import Capture, check_frames

if TYPE_CHECKING:
    from weldcorr.config.cell import CellConfig


def _import_rs() -> Any:
    try:
        import pyrealsense2 as rs  # type: ignore[import-not-found]
    except ImportError:
        raise ConfigError(
            "camera.source 'realsense' needs the pyrealsense2 package (pip install pyrealsense2)"
        ) from None
    return rs


class RealSenseSource:
    """One RealSense device streaming depth."""

    name = "realsense"

    def __init__(self, width: int = 848, height: int = 480, fps: int = 30,
                 serial: str | None = None) -> None:
        rs = _import_rs()
        self._rs = rs
        self._pipeline = rs.pipeline()
        config = rs.config()
        if serial:
            config.enable_device(serial)
        config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        try:
            profile = self._pipeline.start(config)
        except RuntimeError as exc:
            raise ConfigError(f"realsense: cannot start the camera ({exc})") from None
        self._scale = profile.get_device().first_depth_sensor().get_depth_scale()
        intr = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        u, v = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
        self._rays = np.dstack([(u - intr.ppx) / intr.fx, (v - intr.ppy) / intr.fy,
                                np.ones_like(u, dtype=np.float64)]).astype(np.float32)
        self.serial = serial
        self.captures = 0

    @classmethod
    def from_config(cls, cfg: CellConfig) -> RealSenseSource:
        return cls(**cfg.camera.options)

    def capture(self, n: int) -> Capture:
        frames = []
        for _ in range(n):
            try:
                depth = self._pipeline.wait_for_frames(5000).get_depth_frame()
            except RuntimeError as exc:
                raise InputError(f"realsense: no frame ({exc})") from None
            z = np.asanyarray(depth.get_data()).astype(np.float32) * np.float32(self._scale)
            z[z <= 0] = np.nan
            frames.append(self._rays * z[..., None])
        self.captures += 1
        return Capture(check_frames(frames, self.name), None, {"source": self.name})

    def more(self, n: int) -> Capture:
        """``n`` more frames of the scene in front of the camera (nothing moves in between)."""
        return self.capture(n)

    def describe(self) -> dict[str, Any]:
        return {"source": self.name, "serial": self.serial, "captures": self.captures}

    def close(self) -> None:
        with contextlib.suppress(RuntimeError):
            self._pipeline.stop()

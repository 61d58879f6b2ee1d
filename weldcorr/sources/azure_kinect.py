"""Azure Kinect through Open3D's k4a support (loaded only when this source is used).

Needs an Open3D build with Azure Kinect support and the k4a SDK on the cell PC (the ``open3d-cpu``
wheel on the build machines has no device to talk to). ``[camera.options]``: ``device`` (0),
``config`` (path of an Open3D AzureKinectSensorConfig JSON). Depth frames are deprojected with
the sensor's intrinsics into organized (H, W, 3) camera coordinates in metres, NaN where depth is
0. Options ``fx``, ``fy``, ``cx``, ``cy`` override the intrinsics (default: NFOV unbinned values).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from weldcorr.errors import ConfigError, InputError
from weldcorr.sources.base import Capture, check_frames

if TYPE_CHECKING:
    from weldcorr.config.cell import CellConfig


class AzureKinectSource:
    """One Azure Kinect streaming depth via ``open3d.io.AzureKinectSensor``."""

    name = "azure_kinect"

    def __init__(self, device: int = 0, config: str | None = None, fx: float = 504.0,
                 fy: float = 504.0, cx: float = 320.0, cy: float = 288.0) -> None:
        import open3d as o3d

        sensor_cls = getattr(o3d.io, "AzureKinectSensor", None)
        if sensor_cls is None:
            raise ConfigError("camera.source 'azure_kinect': this Open3D build has no k4a support")
        cfg = (o3d.io.read_azure_kinect_sensor_config(config) if config
               else o3d.io.AzureKinectSensorConfig())
        self._sensor = sensor_cls(cfg)
        if not self._sensor.connect(device):
            raise ConfigError(f"azure_kinect: cannot open device {device}")
        self._intr = (fx, fy, cx, cy)
        self.device = device
        self.captures = 0

    @classmethod
    def from_config(cls, cfg: CellConfig) -> AzureKinectSource:
        return cls(**cfg.camera.options)

    def capture(self, n: int) -> Capture:
        fx, fy, cx, cy = self._intr
        frames = []
        while len(frames) < n:
            rgbd = self._sensor.capture_frame(True)
            if rgbd is None:
                raise InputError("azure_kinect: no frame from the sensor")
            z = np.asarray(rgbd.depth, dtype=np.float32) / np.float32(1000.0)  # mm -> m
            z[z <= 0] = np.nan
            v, u = np.indices(z.shape)
            frames.append(np.dstack([(u - cx) / fx * z, (v - cy) / fy * z, z]).astype(np.float32))
        self.captures += 1
        return Capture(check_frames(frames, self.name), None, {"source": self.name})

    def more(self, n: int) -> Capture:
        """``n`` more frames of the scene in front of the camera (nothing moves in between)."""
        return self.capture(n)

    def describe(self) -> dict[str, Any]:
        return {"source": self.name, "device": self.device, "captures": self.captures}

    def close(self) -> None:
        disconnect = getattr(self._sensor, "disconnect", None)
        if disconnect:
            disconnect()

"""What a plan is made from: the part, the camera's noise, the mounting and the fixture's range.

Each is one frozen, checked object; the loaders turn the user's names and files into them and
raise ``InputError`` (exit code 2) for an unknown preset, an unreadable file or a bad value.
Inside: metres, radians, 4x4 matrices (``T_base_camera``); mm and degrees only in the fields
that name them (the fixture's tolerance, the gate limits, as the user sets them).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from weldcorr.config.pipeline import FiltersConfig
from weldcorr.errors import InputError

#: The point the simulated camera looks at (base frame, m): the work area's centre, 5 cm up,
#: as ``weldcorr scene`` and ``bench/camera_bench.py`` aim it.
TARGET_M = (0.8, 0.0, 0.05)


@dataclass(frozen=True)
class PlanPart:
    """The part's mesh at its nominal placement (base frame, metres) and its name."""

    name: str
    mesh: trimesh.Trimesh

    @property
    def vertices_m(self) -> np.ndarray:
        return np.asarray(self.mesh.vertices, dtype=float)


@dataclass(frozen=True)
class SensorSpec:
    """The camera's noise as the plan counts it: the preset's noise curve (``sigma_m`` of its
    noise model) times ``noise_scale``, ``static_share`` of one frame's variance the same in
    every frame, and the noise's correlation length (pixels, 1/e of its autocorrelation).
    ``source``: the preset's own figures, or a measured model (``weldcorr camera-check``)."""

    noise_scale: float
    correlation_px: float
    static_share: float
    source: Literal["preset", "measured"]
    independent_px: float = 1.0

    def __post_init__(self) -> None:
        for name in ("noise_scale", "correlation_px", "independent_px"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"sensor {name} must be finite and >= 0, got {v}")
        if self.noise_scale <= 0:
            raise InputError("sensor noise must be positive")
        if not 0 <= self.static_share < 1:
            raise InputError(f"sensor static_share must be in [0, 1), got {self.static_share}")


@dataclass(frozen=True)
class Mounting:
    """Where the camera stands: ``T_base_camera`` and how it was given (placement figures,
    or a calibration file)."""

    T_base_camera: np.ndarray
    distance_m: float | None = None
    azimuth_deg: float | None = None
    tilt_deg: float | None = None
    calibration: str | None = None

    def describe(self) -> str:
        if self.calibration is not None:
            return f"calibration {self.calibration}"
        return (f"{self.distance_m:.2f} m, azimuth {self.azimuth_deg:g} deg, tilt "
                f"{self.tilt_deg:g} deg")

    def as_json(self) -> dict:
        return {"distance_m": self.distance_m, "azimuth_deg": self.azimuth_deg,
                "tilt_deg": self.tilt_deg, "calibration": self.calibration,
                "T_base_camera": np.asarray(self.T_base_camera).tolist()}


@dataclass(frozen=True)
class Tolerance:
    """The fixture's range: the part lies anywhere within ±``shift_mm`` in x and y and
    ±``yaw_deg`` about the vertical (as the benchmark's scenes are displaced)."""

    shift_mm: float
    yaw_deg: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.shift_mm) and 0 <= self.shift_mm <= 1000):
            raise InputError(f"--tolerance-mm must be 0-1000, got {self.shift_mm}")
        if not (math.isfinite(self.yaw_deg) and 0 <= self.yaw_deg <= 180):
            raise InputError(f"--tolerance-deg must be 0-180, got {self.yaw_deg}")


@dataclass(frozen=True)
class Limits:
    """What the plan calls acceptable: the gates' uncertainty limits (1 sigma) and the fit's
    settings the information model follows (``RaysConfig``, the ray fit's point budget, and
    ``filters``: the pipeline's ROI, image crop and pixel budget, ``[filters.budget] pixels``)."""

    max_uncertainty_mm: float = 0.14
    max_uncertainty_deg: float = 0.04
    max_incidence_deg: float = 88.0
    frame_floor: float = 0.07
    floor_from_frames: int = 5
    ray_budget: int = 32000
    step_m: float = 0.01  # the ray fit leaves out pixels beside a depth step of more (0: none)
    filters: FiltersConfig = field(default_factory=FiltersConfig)

    @classmethod
    def from_pipeline(cls, cfg) -> Limits:
        rays = cfg.registration.rays
        budget = getattr(getattr(cfg.filters, "budget", None), "ray_points", 0)
        return cls(cfg.gates.max_uncertainty_mm, cfg.gates.max_uncertainty_deg,
                   rays.max_incidence_deg, rays.frame_floor, rays.floor_from_frames, budget,
                   rays.step_m, cfg.filters)


def load_part(part: str, units: str = "mm") -> PlanPart:
    """A sample part by name (``bracket``, ``sample:flange``) or a mesh file in ``units``."""
    from cad.errors import MeshError
    from cad.mesh import load_mesh
    from cad.parts import ALL_PARTS, sample_part_path

    name = part.removeprefix("sample:")
    if name in ALL_PARTS:
        return PlanPart(name, load_mesh(sample_part_path(name), "mm"))
    path = Path(part)
    if not path.exists():
        raise InputError(f"--part {part}: not a sample part ({', '.join(ALL_PARTS)}) and no "
                         "such file")
    if path.is_dir():
        raise InputError(f"--part {part} is a folder, not a mesh file")
    try:
        return PlanPart(path.stem, load_mesh(path, units))
    except MeshError as exc:
        raise InputError(str(exc)) from None


def load_preset(name: str):
    """The camera preset ``name`` (``cad.camera_presets``); InputError listing them."""
    from cad.camera_presets import camera_preset

    try:
        return camera_preset(name)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def preset_sensor(preset) -> SensorSpec:
    """The preset's own noise as the plan counts it: a triangulating camera's noise is a
    Gaussian-smoothed field of ``correlation_px`` (its kernel), whose autocorrelation falls to
    1/e at twice that; time-of-flight pixels are independent."""
    corr = 2.0 * float(getattr(preset.noise, "correlation_px", 0.0))
    share = float(getattr(preset.noise, "static_share", 0.0))
    return SensorSpec(1.0, corr, share, "preset")


_RANGE_COMMENT = re.compile(r"flat plate at ([0-9.]+)-([0-9.]+) m")


def load_sensor(path: str | Path, preset, distance_m: float | None) -> SensorSpec:
    """A measured sensor model: the ``[sensor]`` section ``weldcorr camera-check`` writes (or
    a pipeline config holding one). Its ``noise_mm`` was one frame's noise on the plate; the
    preset's noise curve is scaled to it at the plate's range (from the file's first comment
    line), or at ``distance_m`` where the file does not say."""
    from weldcorr.config.pipeline import load_pipeline_config

    p = Path(path)
    if p.is_dir():
        raise InputError(f"--sensor {p} is a folder, not a TOML file")
    cfg = load_pipeline_config(p).sensor
    if cfg.correlation_px <= 0 and cfg.noise_mm <= 0:
        raise InputError(f"--sensor {p}: no measured [sensor] correlation_px or noise_mm "
                         "(write it with weldcorr camera-check)")
    scale = 1.0
    if cfg.noise_mm > 0:
        text = p.read_text(encoding="utf-8", errors="replace")
        m = _RANGE_COMMENT.search(text)
        z = (float(m.group(1)) + float(m.group(2))) / 2 if m else distance_m
        if z is None or not z > 0:
            raise InputError(f"--sensor {p}: the plate's range is not in the file; give "
                             "--distance")
        ref = float(preset.noise.sigma_m(np.asarray(z), np.asarray(0.0))) * 1e3
        if ref <= 0:
            raise InputError(f"--sensor {p}: preset {preset.name} has no noise to scale")
        scale = cfg.noise_mm / ref
    return SensorSpec(scale, cfg.correlation_px, cfg.static_share, "measured",
                      cfg.independent_px)


def check_placement(distance_m: float | None, azimuth_deg: float | None,
                    tilt_deg: float | None) -> None:
    """InputError for a camera placement out of range (``weldcorr plan`` and ``weldcorr
    scene``; None: not given): distance 0.1-10 m, tilt 0-85 deg from vertical, a finite
    azimuth."""
    if distance_m is not None and not (math.isfinite(distance_m) and 0.1 <= distance_m <= 10):
        raise InputError(f"--distance must be between 0.1 and 10 m, got {distance_m}")
    if tilt_deg is not None and not (math.isfinite(tilt_deg) and 0 <= tilt_deg <= 85):
        raise InputError(f"--tilt must be between 0 and 85 deg (from vertical), got {tilt_deg}")
    if azimuth_deg is not None and not math.isfinite(azimuth_deg):
        raise InputError(f"--azimuth must be a finite number of degrees, got {azimuth_deg}")


def mounting_from_placement(distance_m: float, azimuth_deg: float, tilt_deg: float,
                            target_m: tuple[float, float, float] = TARGET_M) -> Mounting:
    """The camera ``distance_m`` from the work area's centre, seen from ``azimuth_deg`` about
    the vertical (0 = from +x), its optical axis ``tilt_deg`` from vertical."""
    from cad.camera import default_camera_pose

    check_placement(distance_m, azimuth_deg, tilt_deg)
    T = default_camera_pose(target_m, distance_m, tilt_deg, azimuth_deg)
    return Mounting(T, float(distance_m), float(azimuth_deg) % 360.0, float(tilt_deg))


def mounting_from_calibration(path: str | Path) -> Mounting:
    """``T_base_camera`` from a calibration file (``weldcorr.calibration``)."""
    from weldcorr.calibration import load_calibration

    return Mounting(load_calibration(path), calibration=str(path))

"""Pose-core settings: frames, filters, model sampling, registration and gates, in one tree.

Lengths in metres unless a name says otherwise. ``PipelineConfig()`` holds every default;
``load_pipeline_config(path)`` reads overrides from TOML or JSON (unknown keys are refused).
Registration and gates sections are owned by their modules (``weldcorr.config.registration``,
``weldcorr.config.gates``) and composed here.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from weldcorr.config.gates import GatesConfig
from weldcorr.config.registration import RegistrationConfig
from weldcorr.config.sensor import SensorConfig
from weldcorr.errors import ConfigError

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # finite numbers only


class FramesConfig(BaseModel):
    """Combining several frames of one capture (``weldcorr.frames.combine_frames``)."""

    model_config = _STRICT

    min_valid_frames: int = Field(
        default=3, ge=1, description="returns a pixel needs (capped at the number of frames)"
    )
    voxel_m: float = Field(
        default=0.002, gt=0.0, le=0.05, description="voxel of the unorganized median"
    )
    measured: Literal["mean", "median"] = Field(
        default="mean", description="points the ray refinement fits (organized frames): the "
        "per-pixel mean of the frames consistent with the median, or the median itself",
    )
    consistency_m: float = Field(
        default=0.015, gt=0.0, le=0.5,
        description="a frame's depth further from the pixel's median is left out of the mean",
    )
    ray_min_frames: int = Field(
        default=1, ge=1, description="returns a pixel needs to join the ray refinement alone "
        "(organized frames, measured = mean; capped at min_valid_frames, which then adds "
        "none): pixels with fewer than min_valid_frames join only that step, each point "
        "weighed by the frames it averages",
    )


class EdgesConfig(BaseModel):
    """Jump-edge (flying pixel / veil point) removal on the organized median frame.

    Runs only with a calibration (the frame is then in camera coordinates, the camera at the
    origin); unorganized frames pass unchanged.
    """

    model_config = _STRICT

    enabled: bool = True
    abs_m: float = Field(
        default=0.01, ge=0.0, le=0.5, description="range jump to a neighbour (0: off)"
    )
    rel: float = Field(default=0.02, ge=0.0, description="... or this share of the range")
    veil_angle_deg: float = Field(
        default=10.0, ge=0.0, lt=90.0, description="line to a neighbour this close to the ray"
    )
    connectivity: Literal[4, 8] = 8
    min_support: int = Field(
        default=4, ge=0, le=8, description="keep an edge pixel with this many smooth neighbours"
    )
    dilation: int = Field(default=0, ge=0, le=5, description="grow the removed set (pixels)")


class RoiConfig(BaseModel):
    """Crop to the model's nominal bounding box plus a margin (base frame)."""

    model_config = _STRICT

    enabled: bool = True
    margin_m: float = Field(
        default=0.15, ge=0.0, le=1.0,
        description="grow the box by this; >= the largest expected shift"
    )
    image_crop: bool = Field(
        default=True, description="organized frames with a calibration: combine the frames, "
        "remove jump edges and measure the sensor only on the box's projection into the image "
        "(the same points as on the whole image, at the cost of the part's pixels)",
    )
    image_pad_px: int = Field(
        default=4, ge=1, le=64, description="pixels added around the box's projection for the "
        "points' lateral noise (the jump-edge test's reach is added to it)",
    )


class PlaneConfig(BaseModel):
    """RANSAC removal of the supporting plane (table)."""

    model_config = _STRICT

    enabled: bool = True
    distance_m: float = Field(
        default=0.0025, gt=0.0, le=0.05, description="inlier band; removed below it"
    )
    iterations: int = Field(default=200, ge=10)
    normal: tuple[float, float, float] | None = Field(
        default=(0.0, 0.0, 1.0),
        description="expected support normal in base (None: any); the global search turns the "
        "part about the support's normal as found (this one where none is found)",
    )
    max_tilt_deg: float = Field(default=20.0, gt=0.0, le=90.0)
    max_offset_m: float = Field(
        default=0.03, gt=0.0, description="support must pass this close to the part's bottom"
    )
    attempts: int = Field(default=3, ge=1, le=10)
    seed: int = 0

    @field_validator("normal")
    @classmethod
    def _direction(cls, v: tuple[float, float, float] | None):
        if v is not None and not (all(math.isfinite(x) for x in v) and math.hypot(*v) > 1e-9):
            raise ValueError(f"must be a finite, non-zero direction, got {list(v)}")
        return v


class VoxelConfig(BaseModel):
    """Voxel-grid down-sampling (mean per voxel)."""

    model_config = _STRICT

    enabled: bool = True
    size_m: float = Field(default=0.001, gt=0.0, le=0.05)


class OutliersConfig(BaseModel):
    """Statistical outlier removal."""

    model_config = _STRICT

    enabled: bool = True
    nb_neighbors: int = Field(default=16, ge=2)
    std_ratio: float = Field(default=2.5, gt=0.0)


class MlsConfig(BaseModel):
    """Moving-least-squares polynomial projection (smoothing)."""

    model_config = _STRICT

    enabled: bool = True
    radius_m: float = Field(default=0.006, gt=0.0, le=0.05)
    order: Literal[1, 2] = 2
    max_neighbors: int = Field(default=20, ge=3)
    min_neighbors: int = Field(default=8, ge=3)


class BudgetConfig(BaseModel):
    """Point budgets: how many points the registration gets at most, whatever the camera's
    pixel count (0: no budget). A Kinect v2 at 0.7 m gives about 10,000-30,000 of each on the
    five sample parts, inside the defaults."""

    model_config = _STRICT

    scene_points: int = Field(
        default=32000, ge=0, description="scene points after the voxel grid: a larger count "
        "coarsens the grid until it fits (outliers, MLS and every ICP then run on that many)",
    )
    ray_points: int = Field(
        default=32000, ge=0, description="points the ray refinement fits (organized frames): "
        "a larger count keeps the pixels of the finest stride that fits (every 2nd column, "
        "then every 2nd of every 2nd row, 2 x 3, 3 x 3, ...; the sensor model counts the "
        "points sqrt(rows x columns) pixels apart)",
    )
    pixels: int = Field(
        default=450_000, ge=0, description="pixels of an organized frame the per-pixel stages "
        "process (median, edges, sensor, plane, ray points; the image crop's rectangle where "
        "it applies, else the whole image): a larger area keeps every k-th row and column, "
        "the smallest k that fits, and the intrinsics become those of that grid (fx / k, "
        "cx / k, ...); at 0.3-0.9 MP (Kinect v2, Azure Kinect NFOV, D435 848 x 480) nothing "
        "is dropped",
    )
    correlation_factor: float = Field(
        default=1.0, ge=0.0, le=4.0, description="the grid step is also at least "
        "floor(this x [sensor] correlation_px), the prior correlation length (image pixels, "
        "written by weldcorr camera-check; D415 3.1-3.8 px: every 3rd row and column, D435 "
        "2.9 px: every 2nd): pixels inside one correlated patch add little information; no "
        "prior, a correlation length at or below [sensor] independent_px (time of flight) and "
        "0 leave the step to the pixel count alone",
    )


class ClustersConfig(BaseModel):
    """Euclidean clustering: keep clusters touching the part's nominal box."""

    model_config = _STRICT

    enabled: bool = False
    eps_m: float = Field(default=0.006, gt=0.0, le=0.1)
    min_points: int = Field(default=8, ge=1)
    min_cluster_points: int = Field(default=30, ge=1)
    touch_margin_m: float = Field(
        default=0.02, ge=0.0, le=0.5, description="grow the nominal box by this"
    )


class FiltersConfig(BaseModel):
    """The scene filters, in the order they run."""

    model_config = _STRICT

    edges: EdgesConfig = Field(default_factory=EdgesConfig)
    roi: RoiConfig = Field(default_factory=RoiConfig)
    plane: PlaneConfig = Field(default_factory=PlaneConfig)
    voxel: VoxelConfig = Field(default_factory=VoxelConfig)
    outliers: OutliersConfig = Field(default_factory=OutliersConfig)
    mls: MlsConfig = Field(default_factory=MlsConfig)
    clusters: ClustersConfig = Field(default_factory=ClustersConfig)
    budget: BudgetConfig = Field(default_factory=BudgetConfig)
    min_scene_points: int = Field(
        default=100, ge=10, description="fewer points after filtering: rejected, no registration"
    )


class IntrinsicsConfig(BaseModel):
    """Pinhole intrinsics used for visible-surface sampling (default: Kinect v2 depth)."""

    model_config = _STRICT

    width: int = Field(default=512, gt=0)
    height: int = Field(default=424, gt=0)
    fx: float = Field(default=365.5, gt=0.0)
    fy: float = Field(default=365.5, gt=0.0)
    cx: float = 255.5
    cy: float = 211.5
    min_range_m: float = Field(default=0.5, ge=0.0)
    max_range_m: float = Field(default=4.5, gt=0.0)
    from_frames: bool = Field(
        default=True, description="estimate intrinsics from organized camera frames when possible"
    )


class ModelConfig(BaseModel):
    """Points sampled from the part's model for registration."""

    model_config = _STRICT

    samples: int = Field(default=6000, ge=100, description="number of model points")
    visible_only: bool = Field(
        default=True, description="sample only surfaces the camera sees (needs T_base_camera)"
    )
    visible_margin_m: float = Field(default=0.01, ge=0.0, le=0.1)
    units: Literal["m", "mm", "cm", "in"] = "mm"
    seed: int = 0
    camera: IntrinsicsConfig = Field(default_factory=IntrinsicsConfig)


class PipelineConfig(BaseModel):
    """Everything ``weldcorr.pipeline.run_alignment`` needs; defaults in one place."""

    model_config = _STRICT

    frames: FramesConfig = Field(default_factory=FramesConfig)
    filters: FiltersConfig = Field(default_factory=FiltersConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)
    registration: RegistrationConfig = Field(default_factory=RegistrationConfig)
    gates: GatesConfig = Field(default_factory=GatesConfig)
    sensor: SensorConfig = Field(default_factory=SensorConfig)


def _describe(exc: ValidationError, origin: str) -> str:
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "(top level)"
        parts.append(f"{where}: {err['msg']}")
    return f"{origin}: " + "; ".join(parts)


def pipeline_config_from_dict(data: object, origin: str = "pipeline config") -> PipelineConfig:
    """Validate a parsed mapping into a ``PipelineConfig``; ConfigError names every bad key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{origin}: expected a table/object at the top level")
    try:
        return PipelineConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_describe(exc, origin)) from None


def load_pipeline_config(path: str | Path | None = None) -> PipelineConfig:
    """The defaults (``path`` None) or the defaults overridden by a TOML or JSON file."""
    if path is None:
        return PipelineConfig()
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"config file {p} does not exist") from None
    except OSError as exc:
        raise ConfigError(f"config file {p} cannot be read: {exc}") from None
    suffix = p.suffix.lower()
    try:
        if suffix == ".toml":
            data = tomllib.loads(raw.decode("utf-8"))
        elif suffix == ".json":
            data = json.loads(raw.decode("utf-8"))
        else:
            raise ConfigError(f"config file {p}: use a .toml or .json file, not {suffix!r}")
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {p} is not valid {suffix[1:].upper()}: {exc}") from None
    return pipeline_config_from_dict(data, f"config file {p}")


def dump_pipeline_config(cfg: PipelineConfig) -> dict:
    """The config as plain JSON-able data (what a run actually used)."""
    return cfg.model_dump(mode="json")

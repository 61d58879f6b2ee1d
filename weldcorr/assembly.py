"""The cell's assembly: from a :class:`~weldcorr.config.cell.CellConfig` to what runs.

The settings models (``weldcorr.config.cell``) only describe a cell; this module puts it
together with the rest of weldcorr: each part's model file, its ``PipelineConfig`` (and the
tighter one a cycle's retry uses), and the checks that need the other packages (models load,
the calibration is rigid, the pipeline settings validate).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ValidationError

from weldcorr.config.cell import (
    SAMPLE_PREFIX,
    CellConfig,
    PartConfig,
    RetryConfig,
    format_validation_error,
)
from weldcorr.config.pipeline import PipelineConfig, load_pipeline_config
from weldcorr.errors import ConfigError, InputError


def _deep_update(base: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in new.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_update(out[key], value)
        else:
            out[key] = value
    return out


def pipeline_for(cfg: CellConfig, part: str) -> PipelineConfig:
    """The ``PipelineConfig`` of ``part``: defaults < pipeline_file < cell gates < part's own."""
    pc = cfg.parts[part]
    base = load_pipeline_config(pc.pipeline_file) if pc.pipeline_file else PipelineConfig()
    data = base.model_dump()
    if cfg.gates:
        data = _deep_update(data, {"gates": cfg.gates})
    data = _deep_update(data, pc.pipeline)
    try:
        return PipelineConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, f"parts.{part}.pipeline / gates")) from None


def retry_pipeline_for(cfg: CellConfig, part: str) -> PipelineConfig:
    """The ``PipelineConfig`` of ``part`` for a cycle's retry with more frames: the part's own,
    with the uncertainty limits no looser than ``[retry]``'s."""
    return retry_pipeline(pipeline_for(cfg, part), cfg.retry)


def retry_pipeline(base: PipelineConfig, retry: RetryConfig) -> PipelineConfig:
    """``base`` for a retry with more frames: the uncertainty limits no looser than
    ``retry``'s, every other setting as it is (the cycle's, and the camera benchmark's)."""
    gates = base.gates.model_copy(update={
        "max_uncertainty_deg": min(base.gates.max_uncertainty_deg, retry.max_uncertainty_deg),
        "max_uncertainty_mm": min(base.gates.max_uncertainty_mm, retry.max_uncertainty_mm)})
    return base.model_copy(update={"gates": gates})


def model_path(part: PartConfig) -> Path:
    """The model file of a part (``sample:NAME`` resolved through ``cad.parts``)."""
    if part.model.startswith(SAMPLE_PREFIX):
        from cad.parts import sample_part_path

        return Path(sample_part_path(part.model[len(SAMPLE_PREFIX):]))
    return Path(part.model)


def validate_cell(cfg: CellConfig, *, load_models: bool = True) -> None:
    """Check what needs the other packages: every part model loads (or, without
    ``load_models``, exists), the calibration is a rigid transform and pipeline settings validate.
    """
    problems: list[str] = []
    for name, part in cfg.parts.items():
        try:
            path = model_path(part)
            if path.is_dir():
                problems.append(f"  parts.{name}.model: {path} is a folder, not a model file")
            elif not path.is_file():
                problems.append(f"  parts.{name}.model: file {path} does not exist")
            elif load_models:
                from weldcorr.part_model import PartModel

                PartModel.load(path, units=part.units)
        except Exception as exc:  # noqa: BLE001 - report every problem, not the first
            problems.append(f"  parts.{name}.model: {exc}")
        try:
            pipeline_for(cfg, name)
        except ConfigError as exc:
            problems.append("  " + str(exc).replace("\n", "\n  "))
    if cfg.calibration is not None:
        from weldcorr.calibration import load_calibration

        try:
            load_calibration(cfg.calibration)
        except InputError as exc:
            problems.append(f"  calibration: {exc}")
    if cfg.camera.source == "files" and cfg.camera.folder is None:
        problems.append("  camera.folder: the files source needs a folder")
    if cfg.camera.part is not None and cfg.camera.part not in cfg.parts:
        problems.append(f"  camera.part: {cfg.camera.part!r} is not one of the parts")
    if problems:
        raise ConfigError("invalid cell configuration:\n" + "\n".join(problems))

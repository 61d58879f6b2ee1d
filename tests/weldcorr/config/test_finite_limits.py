"""No setting takes NaN or infinity: TOML spells them (``inf``, ``nan``) and a limit of inf is
no limit, so a cell that was told ``max_translation_mm = inf`` must not start."""

from __future__ import annotations

import typing
from pathlib import Path

import pytest
from pydantic import BaseModel, ValidationError

from weldcorr.assembly import validate_cell
from weldcorr.config.cell import CellConfig, load_cell_config
from weldcorr.config.gates import GatesConfig
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.errors import ConfigError


def _models(root: type[BaseModel]) -> list[type[BaseModel]]:
    """``root`` and every model class reachable through its fields' annotations."""
    seen: list[type[BaseModel]] = []
    todo = [root]
    while todo:
        model = todo.pop()
        if model in seen:
            continue
        seen.append(model)
        for field in model.model_fields.values():
            stack = [field.annotation]
            while stack:
                t = stack.pop()
                if isinstance(t, type) and issubclass(t, BaseModel):
                    todo.append(t)
                stack.extend(typing.get_args(t))
    return seen


def _float_fields(model: type[BaseModel]) -> list[str]:
    out = []
    for name, field in model.model_fields.items():
        stack, found = [field.annotation], False
        while stack:
            t = stack.pop()
            found |= t is float
            stack.extend(typing.get_args(t))
        if found:
            out.append(name)
    return out


ALL_MODELS = [*_models(CellConfig), *_models(PipelineConfig)]
FLOAT_FIELDS = [(m, f) for m in ALL_MODELS for f in _float_fields(m)]


def test_the_walk_finds_the_safety_limits():
    names = {(m.__name__, f) for m, f in FLOAT_FIELDS}
    assert ("GatesConfig", "max_translation_mm") in names
    assert ("ApiConfig", "max_capture_age_s") in names
    assert ("ControllerConfig", "timeout_s") in names
    assert len(FLOAT_FIELDS) > 40


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan")])
def test_every_float_setting_refuses_non_finite_values(value):
    took = []
    for model, name in FLOAT_FIELDS:
        ann = model.model_fields[name].annotation
        auto = isinstance(model.model_fields[name].get_default(), str)  # a float or "auto"
        if ann is float or ann == float | None or auto:
            candidate = value
        else:  # tuples and lists of floats: one element non-finite is enough
            default = model.model_fields[name].get_default(call_default_factory=True)
            if not default:
                continue
            candidate = type(default)([value, *list(default)[1:]])
        try:
            model.model_validate({name: candidate})
        except ValidationError as exc:
            mine = [e for e in exc.errors() if e["loc"] and e["loc"][0] == name]
            if any(e["type"] == "finite_number" for e in mine):
                continue
            # required fields elsewhere in the model may fail too; the point is this one
            took.append(f"{model.__name__}.{name}: {[e['type'] for e in mine]}")
        else:
            took.append(f"{model.__name__}.{name}: accepted")
    assert not took, f"settings that take {value}: {took}"


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "cell.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("toml, where", [
    ("[gates]\nmax_translation_mm = inf\n", "gates.max_translation_mm"),
    ("[gates]\nmax_rotation_deg = nan\n", "gates.max_rotation_deg"),
    ("[parts.bracket]\nmodel = 'sample:bracket'\n[parts.bracket.pipeline.gates]\n"
     "max_uncertainty_mm = inf\n", "gates.max_uncertainty_mm"),
])
def test_a_non_finite_gate_in_the_cell_file_is_refused_by_name(tmp_path, toml, where):
    cfg = load_cell_config(_write(tmp_path, toml))
    with pytest.raises(ConfigError) as err:
        validate_cell(cfg, load_models=False)
    assert where in str(err.value) and "finite" in str(err.value)


@pytest.mark.parametrize("toml, where", [
    ("[api]\nmax_capture_age_s = inf\n", "api.max_capture_age_s"),
    ("[controller]\ntimeout_s = nan\n", "controller.timeout_s"),
    ("[retry]\nmax_uncertainty_mm = -inf\n", "retry.max_uncertainty_mm"),
])
def test_a_non_finite_limit_in_the_cell_file_is_refused_by_name(tmp_path, toml, where):
    with pytest.raises(ConfigError) as err:
        load_cell_config(_write(tmp_path, toml))
    assert where in str(err.value) and "finite" in str(err.value)


def test_a_non_finite_limit_from_the_environment_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDCORR_API__MAX_CAPTURE_AGE_S", "inf")
    with pytest.raises(ConfigError) as err:
        load_cell_config(None, data_dir=str(tmp_path))
    assert "api.max_capture_age_s" in str(err.value) and "finite" in str(err.value)


def test_finite_limits_still_load():
    gates = GatesConfig(max_translation_mm=150.0, max_uncertainty_deg=0.03)
    assert gates.max_translation_mm == 150.0

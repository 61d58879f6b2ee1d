"""A cell's configuration: camera source, calibration, parts, controller, gates, API, storage.

One TOML file (read with ``tomllib``), validated by pydantic; environment variables override it
(prefix ``WELDCORR_``, nested delimiter ``__``: ``WELDCORR_CONTROLLER__PORT=7001``). With no file at
all the defaults run: the sample parts from ``cad.parts``, the synthetic camera and a controller
(the fake one) on 127.0.0.1:7000. Relative paths in a file are taken relative to that file.
Lengths in the file are in the units their names say (``_mm``, ``_deg``, ``_s``, ``_bytes``).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SecretStr,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict
from pydantic_settings.exceptions import SettingsError

from weldcorr.config.calibration_check import CalibrationCheckConfig
from weldcorr.config.ops import LoggingConfig, RetentionConfig, WorkerConfig
from weldcorr.errors import ConfigError

ENV_PREFIX = "WELDCORR_"
SAMPLE_PREFIX = "sample:"
_KRL_NAME = r"^\$?[A-Za-z_][A-Za-z0-9_]{0,23}$"  # KRL names: at most 24 characters


class _Section(BaseModel):
    # No NaN or infinity anywhere (TOML and JSON both spell them): a limit of inf is no limit.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class CameraConfig(_Section):
    """Where frames come from. ``source`` is a name of ``weldcorr.sources.SOURCES`` (synthetic,
    files, and the vendor cameras: docs/inputs.md) or ``package.module:Class`` for a camera of your
    own (see docs/service.md, extension point)."""

    source: str = Field(default="synthetic", min_length=1)
    frames: int = Field(default=5, ge=1, le=50, description="frames per capture by default")
    # synthetic
    part: str | None = Field(default=None, description="sample part shown (default: first part)")
    max_shift_mm: float = Field(default=30.0, ge=0.0, le=500.0)
    max_rot_deg: float = Field(default=10.0, ge=0.0, le=180.0)
    noise: Literal["kinect_v2", "clean"] = "kinect_v2"
    seed: int | None = Field(default=None, description="fixed seed for repeatable synthetic scenes")
    # files
    folder: Path | None = Field(default=None, description="files source: folder of frame files")
    pattern: str = Field(default="frame_*.npy", description="files source: file name pattern")
    # anything else a source of your own needs
    options: dict[str, Any] = Field(default_factory=dict)


class RetryConfig(_Section):
    """More frames when a cycle's correction is refused only as uncertain.

    The cycle (``POST /cycle``) then takes ``frames`` more frames of the same scene from the
    camera (the part has not moved; its source must offer ``more``) and aligns them together
    with the first ones, under these tighter limits of the uncertainty gate (every other gate
    as configured); up to ``rounds`` times while the result is still refused only as
    uncertain. The limits are those measured for 5 + 5 (+ 5) frames of the default camera
    (docs/registration.md, "More frames when uncertain (the cell's retry)"); 0 frames: never.
    ``when``: ``more_frames_help`` retries only where the refusal's advice includes
    ``more_frames`` (``weldcorr.reasons.retry_helps``), ``uncertain`` on every such refusal."""

    frames: int = Field(default=5, ge=0, le=50, description="frames added (0: no retry)")
    when: Literal["more_frames_help", "uncertain"] = Field(
        default="more_frames_help", description="retry only where the advice is more frames, "
        "or on every refusal only as uncertain")
    rounds: int = Field(default=2, ge=1, le=5, description="rounds of more frames at most, "
                        "each while the last alignment is still refused only as uncertain")
    max_uncertainty_deg: float = Field(default=0.035, gt=0.0, le=10.0)
    max_uncertainty_mm: float = Field(default=0.14, gt=0.0, le=100.0)


class PartConfig(_Section):
    """One part the cell aligns: its model and the pipeline settings for it."""

    model: str = Field(min_length=1, description="STL/PLY/PCD path, or 'sample:NAME' (cad.parts)")
    units: str = Field(default="mm", description="units of the model file: m, mm, cm, in")
    pipeline_file: Path | None = Field(default=None, description="TOML/JSON pipeline settings")
    pipeline: dict[str, Any] = Field(
        default_factory=dict, description="overrides of PipelineConfig (after pipeline_file)"
    )

    @field_validator("units")
    @classmethod
    def _known_units(cls, v: str) -> str:
        if v not in ("m", "mm", "cm", "in"):
            raise ValueError(f"unknown units {v!r}; use m, mm, cm or in")
        return v


class VariableMap(_Section):
    """The KRL variables the service writes (and nothing else). Mirrors CorrectionVariables."""

    mode: Literal["reals", "frame"] = "reals"
    x: str = Field(default="TRANSLX", pattern=_KRL_NAME)
    y: str = Field(default="TRANSLY", pattern=_KRL_NAME)
    z: str = Field(default="TRANSLZ", pattern=_KRL_NAME)
    a: str = Field(default="ROTATEA", pattern=_KRL_NAME)
    b: str = Field(default="ROTATEB", pattern=_KRL_NAME)
    c: str = Field(default="ROTATEC", pattern=_KRL_NAME)
    frame: str = Field(default="CORR_FRAME", pattern=_KRL_NAME)
    valid: str = Field(default="CORR_VALID", pattern=_KRL_NAME)
    seq: str = Field(default="CORR_SEQ", pattern=_KRL_NAME)

    @model_validator(mode="after")
    def _distinct(self) -> VariableMap:
        names = [n.upper() for n in self.names()]  # KRL names are case-insensitive
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"variable names must be distinct, repeated: {', '.join(dup)}")
        return self

    def names(self) -> list[str]:
        """Every variable this map may write, in the order write_correction uses them."""
        values = [self.frame] if self.mode == "frame" else [
            self.x, self.y, self.z, self.a, self.b, self.c]
        return [self.valid, *values, self.seq]

    def to_kvp(self) -> Any:
        """The ``kvp_client.correction.CorrectionVariables`` for this map."""
        from kvp_client.correction import CorrectionVariables

        return CorrectionVariables(**self.model_dump())


class ControllerConfig(_Section):
    """The KUKAVARPROXY server on the robot controller (port 7000 on a real KRC)."""

    host: str = "127.0.0.1"
    port: int = Field(default=7000, ge=1, le=65535)
    timeout_s: float = Field(default=1.0, gt=0.0, le=60.0, description="deadline of one request")
    connect_timeout_s: float = Field(default=2.0, gt=0.0, le=60.0)
    status_timeout_s: float = Field(default=0.5, gt=0.0, le=10.0, description="/status probe")
    correction_deadline_s: float = Field(default=2.0, gt=0.0, le=60.0,
                                         description="deadline of one whole correction write")
    variables: VariableMap = Field(default_factory=VariableMap)


#: Shortest token accepted (characters).
MIN_TOKEN_CHARS = 16
#: Words that mark a token copied from an example instead of a real secret (lowercase).
PLACEHOLDER_WORDS = ("change-me", "changeme", "change_me", "example", "placeholder",
                     "replace-me", "your-token", "xxxx")
TOKEN_HINT = ("make one with: python -c 'import secrets; print(secrets.token_urlsafe(24))' and set "
              "it in the file or in WELDCORR_API__TOKENS")


def token_problem(secret: str) -> str | None:
    """Why ``secret`` is not acceptable as an API token (too short, a placeholder), or None."""
    if len(secret) < MIN_TOKEN_CHARS:
        return f"tokens must have at least {MIN_TOKEN_CHARS} characters; {TOKEN_HINT}"
    low = secret.lower()
    word = next((w for w in PLACEHOLDER_WORDS if w in low), None)
    if word is not None:
        return f"token contains {word!r}: a placeholder, not a secret; {TOKEN_HINT}"
    if len(set(secret)) < 6:
        return f"token has fewer than 6 distinct characters: not a secret; {TOKEN_HINT}"
    return None


class TokenConfig(_Section):
    """One API bearer token. ``operator`` may capture, align and send; ``viewer`` may only read."""

    name: str = Field(min_length=1, max_length=64, description="who: shown in logs and history")
    token: SecretStr
    role: Literal["operator", "viewer"] = "viewer"

    @field_validator("token")
    @classmethod
    def _long_enough(cls, v: SecretStr) -> SecretStr:
        problem = token_problem(v.get_secret_value())
        if problem:
            raise ValueError(problem)
        return v


class ApiConfig(_Section):
    """HTTP side: where it binds, who may call it, how much it accepts."""

    host: str = Field(default="127.0.0.1", description="bind address (loopback unless told)")
    port: int = Field(default=8000, ge=0, le=65535)
    tokens: list[TokenConfig] = Field(default_factory=list)
    max_request_bytes: int = Field(default=64 * 1024, ge=1024, le=256 * 1024 * 1024)
    max_capture_age_s: float = Field(default=120.0, gt=0.0, description="older ones are not sent")
    alignment_queue: int = Field(default=0, ge=0, le=8, description="waiting alignments, then 429")
    history_limit: int = Field(default=50, ge=1, le=1000)

    @model_validator(mode="after")
    def _unique(self) -> ApiConfig:
        names = [t.name for t in self.tokens]
        secrets = [t.token.get_secret_value() for t in self.tokens]
        if len(set(names)) != len(names):
            raise ValueError("token names must be unique")
        if len(set(secrets)) != len(secrets):
            raise ValueError("two tokens have the same secret")
        return self


class CellConfig(BaseSettings):
    """A whole cell. Build it with :func:`load_cell_config` (file + environment)."""

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX, env_nested_delimiter="__", extra="forbid",
        nested_model_default_partial_update=True,
    )

    name: str = "cell"
    camera: CameraConfig = Field(default_factory=CameraConfig)
    retry: RetryConfig = Field(default_factory=RetryConfig)
    calibration: Path | None = Field(
        default=None, description="T_base_camera JSON; default: the one the source provides"
    )
    calibration_check: CalibrationCheckConfig = Field(default_factory=CalibrationCheckConfig)
    parts: dict[str, PartConfig] = Field(default_factory=dict)
    default_part: str | None = None
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    gates: dict[str, Any] = Field(default_factory=dict, description="GatesConfig overrides")
    api: ApiConfig = Field(default_factory=ApiConfig)
    logging: LoggingConfig = Field(default_factory=LoggingConfig)
    retention: RetentionConfig = Field(default_factory=RetentionConfig)
    worker: WorkerConfig = Field(default_factory=WorkerConfig)
    data_dir: Path = Path("weldcorr-data")

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        # Environment first (wins), then the values from the TOML file passed as init kwargs.
        return (env_settings, init_settings)

    @model_validator(mode="after")
    def _fill_parts(self) -> CellConfig:
        if not self.parts:
            from cad.parts import SAMPLE_PARTS

            self.parts = {n: PartConfig(model=SAMPLE_PREFIX + n) for n in SAMPLE_PARTS}
        if self.default_part is None:
            self.default_part = next(iter(self.parts))
        elif self.default_part not in self.parts:
            known = ", ".join(self.parts)
            raise ValueError(f"default_part {self.default_part!r} is not one of the parts: {known}")
        return self

    def part_names(self) -> list[str]:
        return list(self.parts)


def _resolve(base: Path, p: Path | None) -> Path | None:
    """``p`` with ``~`` expanded, relative to ``base`` unless absolute."""
    if p is None:
        return p
    p = p.expanduser()
    if p.is_absolute():
        return p
    return base / p


def _resolve_paths(cfg: CellConfig, base: Path) -> None:
    cfg.calibration = _resolve(base, cfg.calibration)
    cfg.calibration_check.state_file = _resolve(base, cfg.calibration_check.state_file)
    cfg.camera.folder = _resolve(base, cfg.camera.folder)
    cfg.data_dir = _resolve(base, cfg.data_dir) or cfg.data_dir
    for part in cfg.parts.values():
        part.pipeline_file = _resolve(base, part.pipeline_file)
        if not part.model.startswith(SAMPLE_PREFIX) and not Path(part.model).is_absolute():
            part.model = str(base / part.model)


def format_validation_error(exc: ValidationError, origin: str) -> str:
    """One line per invalid field: ``origin: section.field: message``."""
    lines = [f"{origin}: {len(exc.errors())} invalid setting(s):"]
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        lines.append(f"  {loc}: {err['msg']}")
    return "\n".join(lines)


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; ConfigError names the file and the line of a syntax error."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: configuration file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def load_cell_config(path: str | Path | None = None, **overrides: Any) -> CellConfig:
    """The cell configuration from ``path`` (TOML, optional) with environment overrides.

    ``overrides`` are top-level sections merged over the file (used by tests and the demo).
    Raises ConfigError listing every invalid field with its location.
    """
    data: dict[str, Any] = {}
    origin = "built-in defaults"
    base = Path.cwd()
    if path is not None:
        p = Path(path)
        data = read_toml(p)
        origin = str(p)
        base = p.resolve().parent
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    try:
        cfg = CellConfig(**data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, f"{origin} (+ {ENV_PREFIX}* env)")) from None
    except SettingsError as exc:  # an environment variable that is not valid JSON
        raise ConfigError(f"{origin}: environment override: {_settings_problem(exc)}") from None
    _resolve_paths(cfg, base)
    return cfg


def _settings_problem(exc: SettingsError) -> str:
    """'WELDCORR_API__TOKENS is not valid JSON' from pydantic-settings' 'error parsing value for
    field "api" from source "EnvSettingsSource"'."""
    text = str(exc)
    field = text.split('field "', 1)[1].split('"', 1)[0] if 'field "' in text else ""
    if not field:
        return text
    prefix = f"{ENV_PREFIX}{field.upper()}"
    import os

    names = sorted(k for k in os.environ if k.upper().startswith(prefix))
    return (f"{', '.join(names) or prefix} is not valid JSON (lists and tables are given as JSON, "
            f"e.g. {ENV_PREFIX}API__TOKENS='[{{\"name\": \"op\", \"token\": \"...\", "
            f"\"role\": \"operator\"}}]')")


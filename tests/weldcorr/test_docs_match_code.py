"""The topic docs state defaults and endpoints; these tests fail when the code drifts from them."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs"


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_pipeline_md_defaults_are_the_config_defaults():
    from weldcorr.config.pipeline import PipelineConfig

    block = re.findall(r"```toml\n(.*?)```", (DOCS / "pipeline.md").read_text(), re.S)[0]
    doc = tomllib.loads(block)
    code = PipelineConfig().model_dump(mode="json")
    for section in ("frames", "filters", "model"):  # registration/gates: docs/registration.md
        assert _flatten(doc[section], f"{section}.") == _flatten(code[section], f"{section}.")


def test_service_md_lists_every_endpoint():
    from weldcorr.config.cell import load_cell_config
    from weldcorr.service.app import create_app

    text = (DOCS / "service.md").read_text()
    documented = set(re.findall(r"^\| `(GET|POST) (/[^` ?]*)", text, re.M))
    paths = create_app(load_cell_config(None)).openapi()["paths"]
    served = {(m.upper(), re.sub(r"\{alignment_id\}", "{id}", p))
              for p, ops in paths.items() for m in ops}
    served.add(("GET", "/"))  # the page is not in the OpenAPI schema
    assert documented == served

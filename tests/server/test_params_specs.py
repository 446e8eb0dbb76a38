"""GET /api/params/specs serves each key's rationale (``detail``, the text docs/parameters.md
gives under its group's table) next to its one-line meaning, unit and range."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from fastapi.testclient import TestClient

from flexarm_core.config.params import Config
from server.api.app import create_app
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


def _declared_details() -> dict[str, str]:
    """key -> the ``detail=`` its parameter group declares ('' where none)."""
    out = {}
    for group in dataclasses.fields(Config):
        for f in dataclasses.fields(group.default_factory):  # type: ignore[arg-type]
            out[f"{group.name}.{f.name}"] = str(f.metadata.get("detail", ""))
    return out


def test_specs_serve_each_keys_detail_as_the_parameters_page_gives_it(tmp_path: Path) -> None:
    client = TestClient(create_app(Settings(data_dir=tmp_path)), base_url="http://127.0.0.1:8000")
    specs = client.get("/api/params/specs").json()
    declared = _declared_details()
    assert {key: spec["detail"] for key, spec in specs.items()} == declared
    with_detail = [key for key, text in declared.items() if text]
    assert len(with_detail) >= 10  # the groups declare dozens; a lost metadata key would empty them all
    page = (ROOT / "docs" / "parameters.md").read_text(encoding="utf-8")
    for key in with_detail:
        assert f"- `{key}`: {specs[key]['detail']}" in page, key  # the same text the page shows
    # the one-line meaning stays apart from it, and the document says what the field is
    assert all(spec["doc"] and "\n" not in spec["doc"] for spec in specs.values())
    schema = client.get("/openapi.json").json()["components"]["schemas"]["ParamSpecOut"]
    assert "detail" in schema["required"] and "docs/parameters.md" in schema["properties"]["detail"]["description"]

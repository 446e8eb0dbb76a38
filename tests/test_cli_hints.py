"""What the command line tells a newcomer when something is missing: where ``flexarm export``
looked for a run, which extra ``--engine dask`` needs, and what a script needs once the
operator token is set."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import pytest
from pydantic import SecretStr

from server.api.app import create_app
from server.cli import main
from server.commands.export import DATA_DIR_ENV
from server.commands.serve import announce
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
RUN_ID = "20240131T120000-1a2b3c"  # a well-formed id that no directory holds


def test_export_without_data_dir_says_where_it_looked_and_how_to_point_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path))
    assert main(["export", RUN_ID, "--format", "csv"]) == 2
    err = capsys.readouterr().err
    assert f"no run {RUN_ID} in {tmp_path / 'runs'}" in err, err
    assert "--data-dir" in err and DATA_DIR_ENV in err and "server" in err, err
    # the variable named is the one the server itself reads
    assert Settings.model_config["env_prefix"] + "DATA_DIR" == DATA_DIR_ENV
    monkeypatch.delenv(DATA_DIR_ENV)
    monkeypatch.setattr("server.settings.default_data_dir", lambda: tmp_path / "default")
    assert main(["export", RUN_ID, "--format", "csv"]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "default" / "runs") in err and "default" in err and "--data-dir" in err, err


def test_export_with_data_dir_names_that_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", RUN_ID, "--format", "csv", "--data-dir", str(tmp_path)]) == 2
    assert f"no run {RUN_ID} in {tmp_path / 'runs'}" in capsys.readouterr().err


def test_dask_engine_without_dask_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` raises ImportError
    out = tmp_path / "d.csv"
    assert main(["sweep", "--engine", "dask", "--omega0", "12", "--seeds", "1", "--no-progress",
                 "--set", "run.duration=0.3", "--out", str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "pip install -e '.[dask]'" in err and "--engine local" in err, err
    assert not out.exists()  # refused before any run
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert any(dep.startswith("dask[distributed]") for dep in extras["dask"])  # the extra the error names


def _announced(tmp_path: Path, operator_token: SecretStr | None = None) -> str:
    app = create_app(Settings(data_dir=tmp_path, dashboard_port=0, operator_token=operator_token))  # no lifespan run
    return "\n".join(announce(app, 8000))


def test_start_up_text_says_what_scripts_need_with_and_without_the_operator_token(tmp_path: Path) -> None:
    open_lines = _announced(tmp_path)
    assert "scripts without a browser need no token" in open_lines, open_lines
    token_lines = _announced(tmp_path, operator_token=SecretStr("t" * 16))
    assert "need no token" not in token_lines, token_lines
    assert "Authorization: Bearer" in token_lines and "401" in token_lines, token_lines
    assert "t" * 16 not in token_lines  # the token itself is never printed

"""Text a user reads: no project issue numbers in it (README, docs, bench/RESULTS.md, the scripts'
docstrings, scenario and parameter texts, the CLI's help, the OpenAPI document), one line of help
per ``--set`` key, the generated docs/parameters.md up to date, and the README short enough to
read in two minutes."""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from flexarm_core.config.params import PARAM_SPECS, Config
from flexarm_core.config.scenarios import SCENARIOS
from server.api.app import create_app
from server.cli import COMMANDS, build_parser
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
# "issue 13", "Issue 9", "issue #13", "#13" (a reference, not "#" in code such as "ax#1"), "finding 5"
ISSUE_REF = re.compile(r"\bissues?\s*#?\d+|(?<![\w&/])#\d+\b|\bfinding\s+\d+", re.IGNORECASE)


def _field_details() -> dict[str, str]:
    return {f"{g.name}.{f.name}": str(f.metadata.get("detail", ""))
            for g in dataclasses.fields(Config) for f in dataclasses.fields(g.default_factory)}  # type: ignore[arg-type]


def _help_texts() -> dict[str, str]:
    texts = {}
    for name in COMMANDS:
        out = io.StringIO()
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
            build_parser().parse_args([name, "--help"])
        texts[f"flexarm {name} --help"] = out.getvalue()
    return texts


def user_texts(data_dir: Path) -> dict[str, str]:
    """Every text a user reads, by where it is read."""
    texts = {"README.md": (ROOT / "README.md").read_text(encoding="utf-8")}
    texts |= {f"docs/{p.name}": p.read_text(encoding="utf-8") for p in sorted((ROOT / "docs").rglob("*.md"))}
    texts["bench/RESULTS.md"] = (ROOT / "bench" / "RESULTS.md").read_text(encoding="utf-8")  # the README links it
    # the scripts' module docstrings: their --help (argparse description) and what a reader opens first
    for script in sorted([*ROOT.glob("bench/*.py"), *ROOT.glob("examples/*.py"), *ROOT.glob("scripts/*.py")]):
        texts[str(script.relative_to(ROOT))] = ast.get_docstring(ast.parse(script.read_text(encoding="utf-8"))) or ""
    texts |= {f"scenario {name}": s.description for name, s in SCENARIOS.items()}
    texts |= {f"param {key} doc": spec.doc for key, spec in PARAM_SPECS.items()}
    texts |= {f"param {key} detail": detail for key, detail in _field_details().items()}
    texts |= _help_texts()
    # /docs and /redoc show the OpenAPI document: route docstrings, field descriptions
    document = create_app(Settings(data_dir=data_dir, dashboard_port=0)).openapi()
    texts["openapi.json"] = json.dumps(document, ensure_ascii=False)
    return texts


def test_the_pattern_finds_issue_references() -> None:
    for text in ("Until issue 9 our plot", "issue 13: guess", "see Issue #26", "fixed in #13", "finding 5"):
        assert ISSUE_REF.search(text), text
    for text in ("eq 13", "13 issues remain", "color #ff0000", "2 issues", "the 3rd finding"):
        assert not ISSUE_REF.search(text), text


def test_no_user_text_names_an_issue_number(tmp_path: Path) -> None:
    found = {where: m.group(0) for where, text in user_texts(tmp_path).items() if (m := ISSUE_REF.search(text))}
    assert not found, found


def test_each_set_key_has_one_line_of_help_without_benchmark_logs() -> None:
    for key, spec in PARAM_SPECS.items():
        # one line in `flexarm simulate --help` (key 32 + range 28 columns + this): at most 80
        assert "\n" not in spec.doc and 0 < len(spec.doc) <= 80, (key, len(spec.doc), spec.doc)
        assert not re.search(r"bench|RESULTS|p95|median|\d+ of \d+", spec.doc), (key, spec.doc)
    epilog = _help_texts()["flexarm simulate --help"].split("parameters for --set", 1)[1]
    for key, spec in PARAM_SPECS.items():
        line = next(x for x in epilog.splitlines() if x.split() and x.split()[0] == key)
        assert spec.describe_range() in line and spec.doc in line, line  # unit and range on the key's line


def test_docs_parameters_md_is_the_generated_one() -> None:
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "parameters_doc.py"), "--check"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr  # rerun `python scripts/parameters_doc.py` after editing a parameter
    text = (ROOT / "docs" / "parameters.md").read_text(encoding="utf-8")
    for key, detail in _field_details().items():
        assert f"`{key}`" in text and (not detail or detail in text), key


def test_readme_is_short_and_links_what_it_moved() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 100
    for command in ("python3 -m pip install -e . && flexarm serve", "bash scripts/test.sh"):
        assert f"\n{command}\n" in text, command
    for target in re.findall(r"\]\(([^)#]+)", text):  # every local link resolves
        assert (ROOT / target).exists(), target
    for doc in ("docs/method.md", "docs/results.md", "docs/parameters.md", "docs/ARCHITECTURE.md", "docs/server.md"):
        assert f"({doc})" in text, doc

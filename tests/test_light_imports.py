"""``flexarm --help`` and ``import flexarm_core`` import no numpy, no scipy and not the run.

Checked in a fresh interpreter (``sys.modules`` after the import or the help), so the result does not
depend on what this test process imported before. The CLI's help lists the ``--set`` keys with their
ranges and the scenario names: those definitions (pure dataclasses) are all of the core it may import;
the run is imported by the command that runs.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import flexarm_core

ROOT = Path(__file__).resolve().parents[1]
#: what the help texts read: the parameter definitions, the ``--set`` parser and the scenario names, i.e.
#: flexarm_core/config/ and nothing else of the core
HELP_MODULES = {
    "flexarm_core", "flexarm_core.config", "flexarm_core.config.params", "flexarm_core.config.param_groups",
    "flexarm_core.config.estimator_params", "flexarm_core.config.param_spec", "flexarm_core.config.overrides",
    "flexarm_core.config.scenarios",
}  # fmt: skip
HEAVY = ("numpy", "scipy", "fastapi", "pydantic", "matplotlib", "numba")


def _loaded_after(code: str) -> list[str]:
    """The modules a fresh interpreter holds after running ``code``."""
    probe = f"import json, sys\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    out = subprocess.run([sys.executable, "-c", probe], env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    return list(json.loads(out.stdout.splitlines()[-1]))


def _heavy(modules: list[str]) -> list[str]:
    return [m for m in modules if m.split(".")[0] in HEAVY]


def _core(modules: list[str]) -> set[str]:
    return {m for m in modules if m.split(".")[0] == "flexarm_core"}


def test_import_server_cli_imports_neither_the_core_nor_scipy() -> None:
    loaded = _loaded_after("import server.cli")
    assert _heavy(loaded) == []
    assert _core(loaded) == set()


@pytest.mark.parametrize("argv", [["--help"], ["simulate", "--help"], ["sweep", "--help"], ["scenarios", "--help"]])
def test_help_imports_only_the_parameter_definitions(argv: list[str]) -> None:
    code = f"from server.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit:\n    pass"
    loaded = _loaded_after(code)
    assert _heavy(loaded) == []
    assert _core(loaded) <= HELP_MODULES


def test_import_flexarm_core_alone_imports_no_module_of_it() -> None:
    loaded = _loaded_after("import flexarm_core")
    assert _core(loaded) == {"flexarm_core"}
    assert _heavy(loaded) == []


def test_every_public_name_of_flexarm_core_is_its_home_modules_object() -> None:
    homes = flexarm_core._HOME
    assert sorted(homes) == sorted(flexarm_core.__all__)
    for name, home in homes.items():
        assert getattr(flexarm_core, name) is getattr(importlib.import_module(f"flexarm_core.{home}"), name), name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        flexarm_core.nope  # type: ignore[attr-defined]  # noqa: B018

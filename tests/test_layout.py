"""flexarm_core's subpackages are layers: each imports only the ones before it (docs/ARCHITECTURE.md).

Every import is read from the source, those inside functions included, so a layer cannot reach a later one
through a function-local import either.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parent.parent / "flexarm_core"
#: the modules below every layer (no subpackage of their own)
BELOW = ("lanes", "events")
#: the layers in reading order; BELOW below all of them and ``flexarm_core/__init__`` above
LAYERS = [*BELOW, "config", "arm", "identify", "control", "supervise", "run", "batch"]
PACKAGES = LAYERS[len(BELOW):]  # the subpackages


def _layer(path: Path) -> str:
    rel = path.relative_to(CORE).parts
    return rel[0] if len(rel) > 1 else rel[0].removesuffix(".py")


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
    return [(line, m) for line, m in out if m.startswith("flexarm_core.")]


def later_imports(files: list[Path]) -> list[str]:
    """Each import of a later layer (or of an unknown top-level name) as ``path:line -> module``."""
    found = []
    for f in files:
        here = _layer(f)
        if here == "__init__":
            continue
        for line, module in _imports(f):
            there = module.split(".")[1]
            if there not in LAYERS or LAYERS.index(there) > LAYERS.index(here):
                found.append(f"{f.relative_to(CORE)}:{line} -> {module}")
    return found


def test_every_module_is_in_a_layer() -> None:
    strays = [f.name for f in CORE.glob("*.py") if f.stem not in {"__init__", *BELOW}]
    assert strays == [], f"modules outside the subpackages: {strays}"
    assert sorted(p.name for p in CORE.iterdir() if p.is_dir() and p.name != "__pycache__") == sorted(PACKAGES)


def test_no_layer_imports_a_later_one() -> None:
    assert later_imports(sorted(CORE.rglob("*.py"))) == []


def test_the_check_sees_a_function_local_import(tmp_path: Path) -> None:
    """The rule can fail: an identify module importing the run inside a function is reported."""
    fake = CORE / "identify" / "_probe_layering.py"
    try:
        fake.write_text("def f():\n    from flexarm_core.run.session import RunSession\n    return RunSession\n")
        assert later_imports([fake]) == ["identify/_probe_layering.py:2 -> flexarm_core.run.session"]
    finally:
        fake.unlink()


@pytest.mark.parametrize("layer", PACKAGES[:-1])  # batch/ exports run_batch: nothing light imports it
def test_a_layers_package_imports_nothing(layer: str) -> None:
    """``flexarm --help`` imports config/: no subpackage's ``__init__`` may pull in numpy or the rest."""
    assert _imports(CORE / layer / "__init__.py") == []

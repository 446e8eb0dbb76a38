"""Exit 0 when ``pip install -e '.[dev]'`` would change nothing here; exit 1, naming why, otherwise.

scripts/test.sh runs that install only when this says it is needed: on a machine where it was
done from this checkout and every requirement is still met, pip spends 20-40 s (150 s on a
loaded machine) fetching setuptools into a build environment and rebuilding the editable wheel
only to find everything satisfied. "Current" means: flexarm is installed in editable mode from
this directory, at the version and with the console scripts pyproject.toml gives, and every
requirement of the project and of its ``dev`` and ``test`` extras (and of the extras those name,
e.g. ``uvicorn[standard]``) is installed at a version that satisfies it. A changed pyproject.toml
changes what is checked, so it is never missed.
"""

from __future__ import annotations

import importlib.metadata as metadata
import json
import sys
import tomllib
from pathlib import Path

try:
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name
except ImportError:  # a fresh machine without pip's usual companion: install
    print("installing: the packaging module is missing")
    sys.exit(1)

ROOT = Path(__file__).resolve().parents[1]
EXTRAS = ("dev", "test")


def _installed_from_here(project: dict) -> str | None:
    """Why the installed flexarm is not this checkout's editable install (None when it is)."""
    for dist in metadata.distributions(name=project["name"]):
        text = dist.read_text("direct_url.json")
        if not text:
            continue  # an egg-info in the working directory, not an installed distribution
        url = json.loads(text)
        if not url.get("dir_info", {}).get("editable") or url.get("url") != ROOT.as_uri():
            return f"{project['name']} is installed from {url.get('url')}, not editable from {ROOT.as_uri()}"
        if dist.version != project["version"]:
            return f"{project['name']} {dist.version} is installed, pyproject.toml says {project['version']}"
        scripts = {ep.name: ep.value for ep in dist.entry_points if ep.group == "console_scripts"}
        if scripts != project.get("scripts", {}):
            return f"installed console scripts {scripts} differ from pyproject.toml's {project.get('scripts')}"
        # the editable finder maps the top-level packages found at install time (subpackages follow)
        installed = set((dist.read_text("top_level.txt") or "").split())
        if installed != (wanted := _top_level_packages()):
            return f"the installed top-level packages {sorted(installed)} are not pyproject.toml's {sorted(wanted)}"
        return None
    return f"{project['name']} is not installed"


def _top_level_packages() -> set[str]:
    """The top-level packages ``[tool.setuptools.packages.find]`` finds in this checkout now."""
    from setuptools import find_packages

    find = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    found = find_packages(where=str(ROOT / find.get("where", ["."])[0]), include=find.get("include", ["*"]),
                          exclude=find.get("exclude", []))
    return {name for name in found if "." not in name}


def _unmet(requirements: list[str], extras: set[str], name: str, seen: set[tuple[str, str]]) -> str | None:
    """The first requirement (with the extras it names, recursively) not installed at a fitting version."""
    for line in requirements:
        req = Requirement(line)
        if canonicalize_name(req.name) == canonicalize_name(name):
            continue  # "flexarm[test]" in the dev extra: this project's own extras, checked by the caller
        if req.marker is not None and not any(req.marker.evaluate({"extra": extra}) for extra in extras | {""}):
            continue
        try:
            version = metadata.version(req.name)
        except metadata.PackageNotFoundError:
            return f"{req} is not installed"
        if not req.specifier.contains(version, prereleases=True):
            return f"{req} is not met by the installed {version}"
        for extra in req.extras:
            if (canonicalize_name(req.name), extra) in seen:
                continue
            seen.add((canonicalize_name(req.name), extra))
            found = _unmet(metadata.requires(req.name) or [], {extra}, req.name, seen)
            if found:
                return f"{found} (for {req})"
    return None


def main() -> int:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = list(project.get("dependencies", []))
    for extra in EXTRAS:
        wanted += project.get("optional-dependencies", {}).get(extra, [])
    why = _installed_from_here(project) or _unmet(wanted, set(), project["name"], set())
    if why:
        print(f"installing: {why}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

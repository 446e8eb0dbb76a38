"""The smaller findings of issue 10 (finding 8) on the API side: no 500 for text that is not
Unicode or for numbers whose range overflows, unknown keys refused everywhere, the dashboard
linked and printed on the port it really bound, /docs offline, and every import of the
examples installed by the README's `pip install -e .`."""

from __future__ import annotations

import ast
import importlib.metadata
import re
import socket
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

from server.api.models import OMEGA0_MAX
from server.commands.serve import announce
from server.settings import Settings
from tests.server.conftest import LiveServer

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def taken_port() -> Iterator[int]:
    """A port something else listens on: the dashboard has to move to another."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield sock.getsockname()[1]


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory, taken_port: int) -> Iterator[LiveServer]:
    server = LiveServer(Settings(data_dir=tmp_path_factory.mktemp("safe"), dashboard_port=taken_port)).start()
    yield server
    server.stop()


def _detail(response: object) -> str:
    return str(response.json()["detail"])  # type: ignore[attr-defined]


def test_text_that_is_not_unicode_is_a_422_naming_where(served: LiveServer) -> None:
    before = served.client.get("/api/params").json()
    for body, field in (('{"\\ud800": {"x": 1}}', "\\ud800"), ('{"plant": {"\\udfff": 1}}', "plant.\\udfff"),
                        ('{"estimator": {"method": "\\ud83d"}}', "estimator.method")):
        response = served.client.patch("/api/params", content=body, headers={"content-type": "application/json"})
        assert response.status_code == 422, (body, response.text)
        error = response.json()["detail"][0]
        assert error["field"] == field and "not Unicode text" in error["msg"], error
    started = served.client.post("/api/run/start", content='{"scenario": "\\udc80"}',
                                 headers={"content-type": "application/json"})
    assert started.status_code == 422 and "scenario" in _detail(started)
    # a surrogate pair is one real character: still accepted (and refused only as an unknown key)
    pair = served.client.patch("/api/params", content='{"\\ud83d\\ude00": {"x": 1}}',
                               headers={"content-type": "application/json"})
    assert pair.status_code == 422 and "\U0001f600" in pair.text
    assert served.client.get("/api/params").json() == before


def test_a_sweep_range_that_overflows_is_a_422_naming_the_range(served: LiveServer) -> None:
    for body, field in (({"omega0": [1e308, -1e308], "random": 1}, "omega0[0]"),
                        ({"omega0": [10.0, 20.0], "omega0_initial": [1e308, -1e308], "random": 1}, "omega0_initial[0]"),
                        ({"noise_scale": [1e308, -1e308], "random": 1}, "noise_scale[1]")):
        response = served.client.post("/api/sweeps", json=body)
        assert response.status_code == 422, (body, response.text)
        fields = [e["field"] for e in response.json()["detail"]]
        assert field in fields, response.text
    too_fast = served.client.post("/api/sweeps", json={"omega0": [OMEGA0_MAX * 1.01], "seeds": 1})
    assert too_fast.status_code == 422 and f"allowed range [0.02, {OMEGA0_MAX:.4g}] rad/s" in too_fast.text


@pytest.mark.parametrize(("path", "body", "key"), [
    ("/api/run/start", {"senario": "paper-exp2"}, "senario"),
    ("/api/run/payload", {"tip_mass_kg": 0.03, "when": "now"}, "when"),
    ("/api/experiments", [{"duration_s": 0.1, "sede": 3}], "[0].sede"),
    ("/api/sweeps", {"seeds": 1, "method": "svf-ls"}, "method"),
])
def test_unknown_keys_are_refused(served: LiveServer, path: str, body: object, key: str) -> None:
    before = served.state()["phase"], served.client.get("/api/runs").text
    response = served.client.post(path, json=body)
    assert response.status_code == 422, response.text
    assert any(e["field"] == key and e["type"] == "extra_forbidden" for e in response.json()["detail"]), response.text
    assert (served.state()["phase"], served.client.get("/api/runs").text) == before


def test_the_dashboard_is_linked_and_printed_on_the_port_it_bound(served: LiveServer, taken_port: int) -> None:
    bound = served.app.state.dashboard.port
    assert bound != taken_port  # the asked-for port was taken: viser moved on
    page = served.client.get("/").text
    assert f"http://127.0.0.1:{bound}/" in page and f":{taken_port}/" not in page
    lines = "\n".join(announce(served.app, served.port))
    assert f"http://127.0.0.1:{bound}/?token=" in lines and f":{taken_port}/" not in lines.split("was taken")[0]
    assert f"dashboard port {taken_port} was taken; it listens on {bound}" in lines
    assert f"http://127.0.0.1:{served.port}/?token=" in lines


def test_docs_load_only_local_assets(served: LiveServer) -> None:
    for page_path in ("/docs", "/redoc"):
        page = served.client.get(page_path)
        assert page.status_code == 200
        urls = re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", page.text)
        urls += re.findall(r"""url:\s*['"]([^'"]+)['"]""", page.text)  # the spec Swagger UI loads
        assert urls, page.text
        assert not re.search(r"https?://", page.text), page.text  # nothing from a CDN, no fonts
        for url in urls:
            assert url.startswith("/"), url
            assert served.client.get(url).status_code == 200, url


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom) and n.module and not n.level}
    return names


def test_every_import_of_the_examples_is_a_main_dependency() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    required = {re.split(r"[\[<>=!~;\s]", d, maxsplit=1)[0].lower().replace("_", "-") for d in project["dependencies"]}
    own = {"flexarm_core", "server", "web"}
    distributions = importlib.metadata.packages_distributions()
    examples = sorted((ROOT / "examples").glob("*.py"))
    assert examples
    for example in examples:
        for module in sorted(_imports(example) - own - set(sys.stdlib_module_names)):
            providers = {d.lower().replace("_", "-") for d in distributions.get(module, [])}
            assert providers & required, f"{example.name} imports {module}, which `pip install -e .` does not install"

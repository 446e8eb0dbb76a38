"""One ``KEY=VALUE`` parser behind every ``--set`` (flexarm_core/config/overrides.py): the CLI's simulate,
sweep and rig name the malformed item and the form they expect, and start nothing."""

from __future__ import annotations

import pytest

from flexarm_core.config.overrides import parse_set, parse_sets
from server.cli import main


@pytest.mark.parametrize(("text", "pair"), [
    ("controller.omega0_initial=20", ("controller.omega0_initial", "20")),
    (" run.duration = 0.5 ", ("run.duration", "0.5")),
    ("trajectory.profile=a=b", ("trajectory.profile", "a=b")),  # the first '=' splits
    ("controller.adapt=", ("controller.adapt", "")),  # an empty value is apply_overrides' to judge
])
def test_parse_set(text: str, pair: tuple[str, str]) -> None:
    assert parse_set(text) == pair


@pytest.mark.parametrize("text", ["noequals", "=5", "  =x"])
def test_a_malformed_item_names_itself_and_the_form(text: str) -> None:
    with pytest.raises(ValueError, match=r"expected KEY=VALUE .* got " + repr(text).replace("(", r"\(")):
        parse_set(text)


def test_a_later_key_wins() -> None:
    assert parse_sets(["run.duration=1", "run.duration=2"]) == {"run.duration": "2"}


@pytest.mark.parametrize("command", [["rig", "--address", "127.0.0.1:0"], ["sweep", "--no-progress"]])
def test_the_cli_refuses_a_malformed_set_by_name(command: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    # main: rig said "dictionary update sequence element #0 has length 1; 2 is required"
    assert main([*command, "--set", "noequals"]) == 2
    err = capsys.readouterr().err
    assert "expected KEY=VALUE" in err and "'noequals'" in err

"""Issue 11, finding 4, for ``simulate --plot``: a fixed-omega0 run draws no controller-update
marker (its identification window closes, but nothing is updated), and the titles say what
is drawn (not "adaptive" above a single fixed-omega0 curve)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from flexarm_core import apply_overrides, scenario_config, simulate
from server import plots


@pytest.fixture
def captured(monkeypatch: pytest.MonkeyPatch) -> list[plt.Figure]:
    figures: list[plt.Figure] = []
    original = plt.close

    def keep(fig: object = None) -> None:  # paper_figures closes its figure: look at it first
        if isinstance(fig, plt.Figure):
            figures.append(fig)
            return
        original(fig)  # type: ignore[arg-type]

    monkeypatch.setattr(plt, "close", keep)
    return figures


def test_fixed_omega0_draws_no_update_marker_and_says_so(tmp_path: Path, captured: list[plt.Figure]) -> None:
    config = apply_overrides(scenario_config("fixed-omega0"), {"run.duration": 1.0})
    result = simulate(config, seed=0)
    assert any(i["t_update"] is not None for i in result.summary["identifications"])  # the window closes
    plots.paper_figures(result, tmp_path / "fixed.png", seed=0)
    assert (tmp_path / "fixed.png").stat().st_size > 10_000
    fig4, fig5, fig6, _fig7 = captured[0].axes
    assert fig4.lines and all(len(set(line.get_xdata())) > 1 for line in fig4.lines)  # no vertical marker line
    assert "update" not in " ".join(t.get_text() for t in fig4.get_legend().get_texts())
    titles = " | ".join(a.get_title() for a in captured[0].axes)
    assert "adaptive" not in titles.replace("no adaptation", "")
    assert "fixed at" in fig5.get_title() and "fixed" in fig6.get_title()
    assert [t.get_text() for t in fig6.get_legend().get_texts()] == ["reference", "fixed omega0"]


def test_adaptive_run_marks_its_update(tmp_path: Path, captured: list[plt.Figure]) -> None:
    config = apply_overrides(scenario_config("paper-exp1"), {"run.duration": 1.0})
    result = simulate(config, seed=0)
    updates = plots.update_instants(result)
    assert updates  # the paper's update at Delta = 0.5 s
    plots.paper_figures(result, tmp_path / "adaptive.png", seed=0)
    fig4 = captured[0].axes[0]
    vertical = sorted({float(line.get_xdata()[0]) for line in fig4.lines
                       if len(set(line.get_xdata())) == 1 and line.get_xdata()[0] == line.get_xdata()[0]})
    assert vertical == pytest.approx(updates)
    assert captured[0].axes[2].get_title() == "Fig. 6: adaptive vs fixed omega0"

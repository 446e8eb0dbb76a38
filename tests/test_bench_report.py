"""bench/report.py replaces its own block of bench/RESULTS.md and keeps everything else in it."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

BENCH = Path(__file__).resolve().parent.parent / "bench"


def _module(name: str) -> ModuleType:
    sys.path.insert(0, str(BENCH))  # report.py imports its sibling ivp_arm
    try:
        spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCH / f"{name}.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # dataclasses look their module up there
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(BENCH))


def test_rewrite_keeps_the_bench_trust_section(tmp_path: Path) -> None:
    report, trust = _module("report"), _module("bench_trust")
    out = tmp_path / "RESULTS.md"
    out.write_text("# Benchmark report\n\nold figures\n")
    trust.write_section(out, "## Trust\n\n| a | b |\n| 1 | 2 |")  # bench_trust.py's own writer
    block = out.read_text()[out.read_text().index(trust.BEGIN) :]
    report.write_report(out, "# Benchmark report\n\nnew figures\n")
    text = out.read_text()
    assert "old figures" not in text and "new figures" in text  # rewritten whole...
    assert block in text  # ...but the trust table is kept, markers included
    assert text.count(trust.BEGIN) == 1
    report.write_report(out, "# Benchmark report\n\nnewer figures\n")  # a second rewrite keeps it too
    assert out.read_text().count(trust.BEGIN) == 1 and block in out.read_text()
    trust.write_section(out, "## Trust\n\nrerun")  # and bench_trust.py still finds its section to replace
    assert "rerun" in out.read_text() and "| 1 | 2 |" not in out.read_text()


def test_rewrite_of_a_new_file(tmp_path: Path) -> None:
    report = _module("report")
    out = tmp_path / "sub" / "RESULTS.md"
    report.write_report(out, "# Benchmark report\n")
    assert out.read_text() == f"{report.BEGIN}\n# Benchmark report\n{report.END}\n"


def test_rewrite_keeps_the_text_around_the_marked_sections(tmp_path: Path) -> None:
    # bench/RESULTS.md as it is: the report unmarked at the top, then marked blocks with headings and
    # tables written around them. Main's rewrite kept only the marked blocks: 300 lines of figures lost.
    report, trust = _module("report"), _module("bench_trust")
    out = tmp_path / "RESULTS.md"
    prose = "## First controller\n\n| guess | ratio |\n| 9 | 1.5 |\n"
    out.write_text(f"# Benchmark report\n\nold figures\n\n{trust.BEGIN}\n## Trust\n{trust.END}\n\n{prose}")
    report.write_report(out, "# Benchmark report\n\nnew figures\n")
    text = out.read_text()
    assert "old figures" not in text and "new figures" in text
    assert prose in text and f"{trust.BEGIN}\n## Trust\n{trust.END}" in text
    assert text.index("new figures") < text.index(trust.BEGIN)  # the report stays at the top
    report.write_report(out, "# Benchmark report\n\nnewer figures\n")  # now in its own block
    again = out.read_text()
    assert "new figures" not in again and "newer figures" in again and prose in again
    assert again.count(report.BEGIN) == 1 and again.count(trust.BEGIN) == 1
    assert list(tmp_path.iterdir()) == [out]  # written whole: no temporary file left beside it


def test_noise_voltage_windows_are_the_moves_of_the_run() -> None:
    """bench_noise_voltage judges each move over move_time + dwell_time from its start: the run's own starts, on
    the schedule (the moves were once held for a probe, and the windows then fell a move off)."""
    from flexarm_core import Config, apply_overrides, simulate

    noise = _module("bench_noise_voltage")
    cfg = apply_overrides(Config(), {"trajectory.moves": 2, "run.duration": 3.0, "run.known_shadow_max": 0.0})
    starts = [m["t_start"] for m in simulate(cfg, seed=0).summary["moves"]]
    period = cfg.trajectory.move_time + cfg.trajectory.dwell_time
    assert starts == [0.0, period]
    assert noise.move_windows(cfg, t_last=3.0) == [(0.0, period), (period, 2 * period)]

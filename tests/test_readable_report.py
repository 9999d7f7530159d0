"""A report that reads without the docs (issue 24): report.md's numbers (4 significant digits, µJ and %),
the figures for one and for several estimators, `spikeprof energy-models` within the console's width."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from spikeprof import checkpoint
from spikeprof.cli import app
from spikeprof.profiler.energy import TABLES
from spikeprof.reporting.energy_models import parse_specs
from spikeprof.reporting.energy_tables import count, markdown_cell, significant
from spikeprof.reporting.report import markdown_report, markdown_table, write_report
from spikeprof.reporting.rollouts import profile_rollouts
from spikeprof.sweep import plots

MODELS = Path(__file__).resolve().parents[1] / "models"
PNG = b"\x89PNG\r\n\x1a\n"
runner = CliRunner()


def test_significant_digits_are_four_and_never_an_exponent():
    assert [significant(v) for v in (9530581.2, 2168.0, 16.1575, 0.0000795, 9.99996, 0.0, -2.5)] == [
        "9531000", "2168", "16.16", "0.0000795", "10", "0", "-2.5"]
    assert [count(v) for v in (2007512, 146797, 9999, 1384446.683)] == ["2.008 M", "146.8 k", "9999",
                                                                         "1.384 M"]
    assert markdown_cell("density_mean", 0.1615750769) == "16.16"  # %
    assert markdown_cell("energy_pj", 9530581.2) == "9.531"  # µJ
    assert markdown_cell("energy_vs_ann", 1.80840935) == "1.808"


def test_markdown_table_keeps_the_csv_names_and_adds_units():
    rows = [{"model": "a", "density": 0.25, "energy_pj": 1234567.0, "macs": 2007512, "kind": None}]
    lines = markdown_table(rows, ["model", "density", "energy_pj", "macs", "kind"]).splitlines()
    assert lines[0] == "| model | density | energy_pj | macs | kind |"
    assert lines[1] == "|---|---:|---:|---:|---|"
    assert lines[2] == "| *unit* | % | µJ |  |  |"
    assert lines[3] == "| a | 25 | 1.235 | 2.008 M |  |"
    assert markdown_report([], [], "fp32", unit="sample").startswith("# spikeprof profile\n\nPer sample")


def numbers(text: str) -> list[str]:
    """Every number in report.md's table rows (names with digits, like convs.0 or fp32, left out)."""
    found = []
    for line in text.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            found += re.findall(r"(?<![\w.:\-\[])-?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.])", line)
    return found


def digits(number: str) -> int:
    mantissa = number.lstrip("-").split("e")[0].replace(".", "").lstrip("0")
    return len(mantissa.rstrip("0")) if "." not in number else len(mantissa)


@pytest.fixture(scope="module")
def runs():
    """ann-highway and ssa-highway (the trained checkpoints), one greedy episode each."""
    found = []
    for name in ("ann-highway", "ssa-highway"):
        model, info = checkpoint.load(MODELS / f"{name}.pt")
        found.append(profile_rollouts(model, name=name, scenario="highway", preset=info["preset"], episodes=1,
                                      seed=0, meta=info["meta"]))
    return found


@pytest.mark.parametrize("specs", [["compute"], ["compute", "memory:event"], None],
                         ids=["one estimator", "two estimators", "default estimators"])
def test_report_md_and_figures_read_for_one_and_several_estimators(tmp_path, runs, specs):
    out = tmp_path / "r"
    write_report(out, runs, TABLES["fp32"], energy_models=parse_specs(specs) if specs else None)
    for name in ("density_per_layer.png", "density_over_time.png", "energy_per_decision.png",
                 "breakeven.png"):
        assert (out / name).read_bytes()[:8] == PNG, name
    text = (out / "report.md").read_text()
    assert text.startswith("# spikeprof profile\n\nPer decision; energies in µJ")
    found = numbers(text)
    assert found and max(digits(n) for n in found) <= 4, [n for n in found if digits(n) > 4][:10]
    assert "| *unit* |" in text and "| µJ |" in text and "| % |" in text


def test_sweep_density_panels_share_one_x_scale(tmp_path):
    spec = SimpleNamespace(variants=["ssa", "ttsa"], scenario="highway", preset="cpu", episodes=2,
                           dqn=SimpleNamespace(total_timesteps=100))
    row = {"n": 3, "layer": "l0"}
    tables = SimpleNamespace(spec=spec, layers=[
        {**row, "variant": "ssa", "mean": 0.25, "ci_low": 0.2, "ci_high": 0.28},
        {**row, "variant": "ttsa", "mean": 0.1, "ci_low": 0.05, "ci_high": 0.21}])
    import matplotlib.pyplot as plt

    seen = []
    close = plt.close
    plt.close = lambda fig=None: seen.append([ax.get_xlim() for ax in fig.axes]) or close(fig)
    try:
        plots.plot_density_per_layer(tmp_path / "d.png", tables)
    finally:
        plt.close = close
    assert (tmp_path / "d.png").read_bytes()[:8] == PNG
    assert len(seen[0]) == 2 and seen[0][0] == seen[0][1]


@pytest.mark.parametrize("width", [60, 80, 120])
def test_energy_models_fits_the_console_width(width):
    result = runner.invoke(app, ["energy-models"], env={"COLUMNS": str(width)})
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert max(len(line) for line in lines) <= width
    assert "Hardware profile loihi" in result.output and "Davies et al." in result.output

"""`spikeprof energy-models`: lists what exists; a bad --profile is one line and exit 2."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from spikeprof.cli import app

runner = CliRunner()


def test_energy_models_lists_tables_memory_and_profiles(monkeypatch):
    from spikeprof.cli import energy

    monkeypatch.setattr(energy, "_terminal_width", lambda: None)  # a log: no terminal, no COLUMNS
    result = runner.invoke(app, ["energy-models"])
    assert result.exit_code == 0, result.output
    for word in ("fp32 (default)", "int8", "sram 8 KiB", "dram", "1300 - 2600", "sj simple per byte",
                 "Hardware profile loihi", "Hardware profile truenorth", "Hardware profile spinnaker2",
                 "23.6 - 47.2", "Davies et al.", "static power included", "Selecting estimators in reports",
                 "Named estimators", "hardware:truenorth", "memory", "simple", "estimate_simple_energy",
                 "lemaire-exact", "lemaire sram 32 KiB", "1000-word FIFO", "analytical_energy.py"):
        assert word in result.output, word
    assert "User profile" not in result.output


def test_energy_models_validates_and_lists_a_user_profile(tmp_path):
    path = tmp_path / "bench.json"
    path.write_text(json.dumps({"source": "my bench", "synaptic_op": {"low": 20, "central": 25, "high": 40},
                                "neuron_update": 50, "spike_routed": None, "includes": "core only"}))
    result = runner.invoke(app, ["energy-models", "--profile", str(path)])
    assert result.exit_code == 0, result.output
    assert "User profile bench, pJ per event" in result.output and "20 - 40" in result.output
    assert "includes: core only" in result.output and "excludes: (not stated)" in result.output


def test_a_bad_user_profile_is_one_line_and_exit_2(tmp_path):
    good = {"source": "x", "synaptic_op": 1, "neuron_update": 1, "spike_routed": 1}
    without_synop = {key: value for key, value in good.items() if key != "synaptic_op"}
    cases = [({**good, "synaptic_op": -3}, "field synaptic_op must be a finite non-negative number"),
             (without_synop, "lacks field synaptic_op"),
             ({**good, "watts": 2}, "unknown field watts")]
    for data, message in cases:
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(data))
        result = runner.invoke(app, ["energy-models", "--profile", str(path)])
        assert result.exit_code == 2, result.output
        assert message in result.output and str(path) in result.output
        assert result.output.count("Error:") == 1 and "Traceback" not in result.output
        assert "Hardware profile" not in result.output

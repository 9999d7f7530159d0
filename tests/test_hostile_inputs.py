"""Hostile input (issue 22): every bad user file or option is one line on stderr and exit 2, before
any heavy work, never a traceback. JSON, energy tables and hardware profiles, checkpoints, usage
errors, file modes."""

from __future__ import annotations

import json
import os
import pickle
import stat
import subprocess
import sys
import warnings

import pytest
from typer.testing import CliRunner

from spikeprof.cli import app
from spikeprof.errors import SpikeprofError
from spikeprof.files import atomic_write_text, read_json

runner = CliRunner()
PROFILE = {"source": "bench", "synaptic_op": 1.0, "neuron_update": 1.0, "spike_routed": 1.0}


def one_line_error(result, *words: str) -> str:
    """The result is exit 2 with exactly one ``Error:`` line (no traceback) naming ``words``."""
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    assert "Traceback" not in result.output
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


@pytest.fixture
def deep(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 200_000)
    return path


# 1. one safe JSON reader ------------------------------------------------------------------------

def test_read_json_turns_deep_nesting_binary_and_folders_into_one_line_errors(tmp_path, deep):
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00[1]")
    digits = tmp_path / "digits.json"
    digits.write_text("1" * 5000)  # more digits than Python converts to an int
    for path, word in ((deep, "nested too deeply"), (binary, "not UTF-8"), (tmp_path, "cannot read"),
                       (tmp_path / "absent.json", "cannot read"), (digits, "not usable JSON")):
        with pytest.raises(SpikeprofError) as info:
            read_json(path, "thing")
        assert "\n" not in str(info.value) and str(path) in str(info.value) and word in str(info.value)


def test_deeply_nested_json_is_one_line_for_every_command_that_reads_it(deep):
    one_line_error(runner.invoke(app, ["energy-models", "--profile", str(deep)]), str(deep), "nested")
    for option in (["--energy-table", str(deep)], ["--energy-model", f"hardware:{deep}"]):
        result = runner.invoke(app, ["profile", "absent.pt", *option])
        one_line_error(result, str(deep), "nested too deeply")


# 7. one validation of a hardware profile, at read time ------------------------------------------

@pytest.mark.parametrize("change, words", [
    ({"synaptic_op": 1e308}, ("field synaptic_op", "at most 1e+12")),
    ({"neuron_update": {"low": 1, "central": 2, "high": 1e13}}, ("field neuron_update", "at most")),
    ({"synaptic_op": 0}, ("field synaptic_op", "positive")),
    ({"name": "loihi"}, ("'loihi'", "built-in")),
])
def test_a_bad_hardware_profile_is_refused_the_same_by_energy_models_and_profile(tmp_path, change, words):
    path = tmp_path / "bench.json"
    path.write_text(json.dumps({**PROFILE, **change}))
    first = one_line_error(runner.invoke(app, ["energy-models", "--profile", str(path)]), str(path), *words)
    result = runner.invoke(app, ["profile", "absent.pt", "--energy-model", f"hardware:{path}"])
    assert one_line_error(result) == first


def test_a_profile_file_named_like_a_built_in_is_refused_by_both(tmp_path):
    path = tmp_path / "truenorth.json"
    path.write_text(json.dumps(PROFILE))
    one_line_error(runner.invoke(app, ["energy-models", "--profile", str(path)]), "'truenorth'", "built-in")
    result = runner.invoke(app, ["profile", "absent.pt", "--energy-model", f"hardware:{path}"])
    one_line_error(result, "'truenorth'", "built-in")


def test_an_energy_table_json_above_the_cap_is_refused(tmp_path):
    path = tmp_path / "big.json"
    path.write_text(json.dumps({"e_mac": 1e300, "e_ac": 1}))
    result = runner.invoke(app, ["profile", "absent.pt", "--energy-table", str(path)])
    one_line_error(result, "e_mac", "at most")


# 8. --e-mac / --e-ac messages name options that exist -------------------------------------------

@pytest.mark.parametrize("mac, ac, word", [("1e308", "1e308", "at most"), ("5", "5", "must exceed"),
                                           ("nan", "1", "positive")])
def test_e_mac_e_ac_errors_never_ask_for_a_missing_e_mult_option(mac, ac, word):
    line = one_line_error(runner.invoke(app, ["profile", "absent.pt", "--e-mac", mac, "--e-ac", ac]),
                          "--e-mac", word)
    assert "--e-mult" not in line and "give e_mult" not in line


# 9. a raw pickle: no torch warning before the one line ------------------------------------------

def test_a_raw_pickle_checkpoint_is_refused_without_torch_warnings(tmp_path):
    from spikeprof.rl import checkpoint

    path = tmp_path / "raw.pt"
    path.write_bytes(pickle.dumps({"a": [1, 2, 3]}, protocol=4))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(SpikeprofError):
            checkpoint.load(path)
    assert not [w for w in caught if "pickle protocol" in str(w.message)], [str(w.message) for w in caught]


# 10. usage errors: one compact line, exit 2 -----------------------------------------------------

@pytest.mark.parametrize("args, words", [
    (["profile", "--foo"], ("no such option: --foo", "(see spikeprof profile --help)")),
    (["nosuch"], ("no such command 'nosuch'", "(see spikeprof --help)")),
    (["profile", "x.pt", "--episodes", "abc"], ("--episodes", "(see spikeprof profile --help)")),
    (["train", "--total-timesteps", "abc"], ("--total-timesteps", "(see spikeprof train --help)")),
    (["energy-models", "--profile"], ("--profile", "requires an argument")),
])
def test_usage_errors_are_one_compact_line(args, words):
    result = runner.invoke(app, args)
    line = one_line_error(result, *words)
    assert "╭" not in result.output and "Usage:" not in result.output, line


def test_usage_error_of_the_console_script_is_one_line_on_stderr():
    command = [sys.executable, "-c", "from spikeprof.cli import main; main()", "profile", "--foo"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.splitlines() == [
        "Error: no such option: --foo; possible options: --format, --out (see spikeprof profile --help)"]


def test_help_and_success_still_exit_0():
    assert runner.invoke(app, ["version"]).exit_code == 0
    result = runner.invoke(app, ["profile", "--help"])
    assert result.exit_code == 0 and "--energy-table" in result.output


# 12. the atomic writer honours the umask and keeps a replaced file's mode -----------------------

@pytest.fixture
def umask():
    old = os.umask(0o022)
    yield lambda mask: os.umask(mask)
    os.umask(old)


def test_atomic_write_gives_new_files_0666_less_the_umask(tmp_path, umask):
    atomic_write_text(tmp_path / "a.txt", "x")
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
    umask(0o077)
    atomic_write_text(tmp_path / "b.txt", "x")
    assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o600


def test_atomic_write_keeps_the_mode_of_the_file_it_replaces(tmp_path, umask):
    path = tmp_path / "report.csv"
    path.write_text("old")
    for mode in (0o644, 0o640, 0o664):
        path.chmod(mode)
        atomic_write_text(path, "new")
        assert stat.S_IMODE(path.stat().st_mode) == mode and path.read_text() == "new"


def _baseline_doc():
    return {"format": "spikeprof-baseline", "format_version": 3, "subject": "models", "seed": None,
            "episodes": None, "env": None,
            "energy_table": {"name": "fp32", "e_mac": 4.6, "e_ac": 0.9, "e_add": 0.9, "e_mult": 3.7},
            "energy_models": [], "models": {"m": {"variant": "snn", "global": {"density_mean": 0.1},
                                                  "layers": {"1": {"density": 0.1}}, "unclassified": []}}}


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(format_version=-7), "format_version -7 is not a format"),
    (lambda d: d["models"]["m"].update(unclassified=["aten.foo", 3]), "not a list of op names"),
    (lambda d: d["models"]["m"].update({"global": {}, "layers": {}}), "gates nothing"),
    (lambda d: d["models"]["m"]["global"].update(density_mean=float("inf")), "not a finite number"),
    (lambda d: d.update(subject="agents"), "subject is 'agents'"),
])
def test_a_baseline_that_cannot_gate_is_refused_naming_the_field(tmp_path, change, message):
    from spikeprof.reporting.baseline import read_baseline

    document = _baseline_doc()
    change(document)
    path = tmp_path / "b.json"
    path.write_text(json.dumps(document))
    with pytest.raises(SpikeprofError, match=message):
        read_baseline(path)
    document = _baseline_doc()
    path.write_text(json.dumps(document))
    assert read_baseline(path).subject == "models"

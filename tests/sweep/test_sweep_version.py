"""The code version a trial records: the training sources and library versions, nothing else."""

from __future__ import annotations

import csv
import json
import shutil

import pytest
from test_sweep_stats_permutation import fake_trial  # tests/sweep is on sys.path under pytest

from spikeprof.errors import SpikeprofError
from spikeprof.files import json_text
from spikeprof.sweep import aggregate, grid, version


def _copy_package(tmp_path):
    for entry in version.TRAINING_SOURCES:
        src = version.PACKAGE / entry
        dst = tmp_path / entry
        if src.is_dir():
            shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, dst)
    return tmp_path


def test_the_code_version_is_the_same_for_the_same_sources(tmp_path, monkeypatch):
    assert version.code_version() == version.code_version()
    monkeypatch.setattr(version, "PACKAGE", _copy_package(tmp_path))
    assert version.code_version().startswith("train-") and len(version.code_version()) == 18


def test_a_changed_training_source_or_library_changes_it_and_reporting_code_does_not(tmp_path, monkeypatch):
    monkeypatch.setattr(version, "PACKAGE", _copy_package(tmp_path))
    before = version.code_version()
    (tmp_path / "profiler").mkdir()
    (tmp_path / "profiler" / "energy.py").write_text("E_MAC = 4.6\n")  # not a training source
    assert version.code_version() == before
    nets = tmp_path / "nets" / "models.py"
    nets.write_text(nets.read_text() + "\n# one more line\n")
    changed = version.code_version()
    assert changed != before
    monkeypatch.setattr(version, "_library", lambda name: "9.9" if name == "torch" else "1.0")
    assert version.code_version() != changed


def _sweep_with_versions(out, versions):
    """A 2-trial sweep whose trials recorded ``versions`` (None: a trial.json without one)."""
    spec = grid.make_spec("ssa,ttsa", "0", "highway", "cpu", 2)
    grid.write_spec(out, spec)
    for trial, code in zip(spec.trials, versions, strict=True):
        folder = grid.trial_folder(out, trial)
        fake_trial(folder, trial.variant, trial.seed)
        status = {"trial": trial.name, "status": "done", "attempts": 1}
        if code is not None:
            status["code_version"] = code
        (folder / "trial.json").write_text(json_text(status))
    return spec


def test_a_sweep_refuses_trials_of_another_code_version_unless_told(tmp_path):


    spec = _sweep_with_versions(tmp_path / "s", ["train-aaa", None])
    with pytest.raises(SpikeprofError, match=r"ssa-s0 by train-aaa; ttsa-s0 by unknown; this code is "
                                             r"train-bbb.*--allow-mixed-versions") as info:
        grid.check_versions(tmp_path / "s", spec, "train-bbb")
    assert "\n" not in str(info.value)
    grid.check_versions(tmp_path / "s", spec, "train-bbb", allow_mixed=True)
    same = _sweep_with_versions(tmp_path / "t", ["train-bbb", "train-bbb"])
    grid.check_versions(tmp_path / "t", same, "train-bbb")  # one version: nothing to refuse


def test_aggregate_records_each_trials_version_and_refuses_a_mix(tmp_path):



    _sweep_with_versions(tmp_path / "s", ["train-aaa", "train-bbb"])
    with pytest.raises(SpikeprofError, match="2 code versions"):
        aggregate.aggregate(tmp_path / "s")
    assert not (tmp_path / "s" / "sweep.csv").exists()  # refused before anything is written
    aggregate.aggregate(tmp_path / "s", allow_mixed=True)
    rows = {r["trial"]: r["code_version"] for r in csv.DictReader((tmp_path / "s" / "sweep.csv").open())}
    assert rows == {"ssa-s0": "train-aaa", "ttsa-s0": "train-bbb"}
    spec = grid.read_spec(tmp_path / "s")
    grid.write_spec(tmp_path / "s", spec)
    summary = json.loads((tmp_path / "s" / "sweep.json").read_text())["code_versions"]
    assert summary == {"train-aaa": ["ssa-s0"], "train-bbb": ["ttsa-s0"]}


def test_committed_text_files_of_finished_trials_finish_the_grid_on_a_fresh_clone(tmp_path, monkeypatch):
    from spikeprof.sweep import runner

    out = tmp_path / "s"
    spec = _sweep_with_versions(out, [version.code_version()] * 2)  # text files only, no checkpoint
    assert not list(out.rglob("*.pt"))
    monkeypatch.setattr(runner, "connect", lambda *a, **k: pytest.fail("nothing should start Ray"))
    said: list[str] = []
    outcome, tables = runner.run_sweep(out, spec, log=said.append)
    assert outcome.finished_before == ["ssa-s0", "ttsa-s0"] and said[0].startswith("nothing to do")
    assert {row["trial"]: row["status"] for row in tables.trials} == {"ssa-s0": "done", "ttsa-s0": "done"}


def test_a_finished_grid_of_older_code_is_read_and_an_unfinished_one_refused(tmp_path, monkeypatch):
    from spikeprof.sweep import runner

    monkeypatch.setattr(runner, "connect", lambda *a, **k: pytest.fail("nothing should start Ray"))
    out = tmp_path / "s"
    spec = _sweep_with_versions(out, ["train-old", "train-old"])  # every trial done, by other code
    said: list[str] = []
    outcome, tables = runner.run_sweep(out, spec, log=said.append)
    assert outcome.finished_before == ["ssa-s0", "ttsa-s0"] and said[0].startswith("nothing to do")
    assert {row["code_version"] for row in tables.trials} == {"train-old"}
    status = json.loads((grid.trial_folder(out, spec.trials[1]) / "trial.json").read_text())
    status["status"] = "running"  # left unfinished: running it now would mix two versions
    (grid.trial_folder(out, spec.trials[1]) / "trial.json").write_text(json_text(status))
    with pytest.raises(SpikeprofError, match=r"ssa-s0, ttsa-s0 by train-old; this code is train-"):
        runner.run_sweep(out, spec, log=said.append)

"""The code version a trial records: the training sources and library versions, nothing else."""

from __future__ import annotations

import shutil

from spikeprof.sweep import version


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

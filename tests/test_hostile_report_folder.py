"""A report folder is written as a unit (files.write_folder): never two runs mixed, nothing
littered, other files kept, bad output locations refused before any work."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from spikeprof.errors import SpikeprofError
from spikeprof.files import atomic_write_text, check_unit_folder, write_folder

OWNED = {"a.csv", "b.csv", "c.png"}


def _writer(tag, names=("a.csv", "b.csv"), fail_at=None):
    def write(folder):
        written = []
        for name in names:
            if name == fail_at:
                raise RuntimeError("killed")
            written.append(atomic_write_text(folder / name, tag))
        return written
    return write


def test_a_failed_write_leaves_the_old_report_whole_and_no_staging_folder(tmp_path):
    out = tmp_path / "report"
    write_folder(out, OWNED, _writer("run0", ("a.csv", "b.csv", "c.png")))
    with pytest.raises(RuntimeError):
        write_folder(out, OWNED, _writer("run5", ("a.csv", "b.csv", "c.png"), fail_at="c.png"))
    now = {p.name: p.read_text() for p in out.iterdir()}
    assert now == {"a.csv": "run0", "b.csv": "run0", "c.png": "run0"}
    assert [p.name for p in tmp_path.iterdir()] == ["report"]


def test_a_new_report_drops_the_old_runs_owned_files_and_keeps_the_users(tmp_path):
    out = tmp_path / "report"
    write_folder(out, OWNED, _writer("run0", ("a.csv", "b.csv", "c.png")))
    (out / "notes.txt").write_text("mine")
    (out / ".c.png.abc.tmp").write_text("")  # a half-written temporary of a killed run
    written = write_folder(out, OWNED, _writer("run1", ("a.csv", "b.csv")))
    assert sorted(p.name for p in out.iterdir()) == ["a.csv", "b.csv", "notes.txt"]
    assert (out / "a.csv").read_text() == "run1" and (out / "notes.txt").read_text() == "mine"
    assert written == [out / "a.csv", out / "b.csv"]


def test_a_staging_folder_of_a_killed_writer_is_removed_by_the_next_write(tmp_path):
    out = tmp_path / "report"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = tmp_path / f".report.spikeprof-{dead}-abcdef-new"
    stale.mkdir()
    (stale / "a.csv").write_text("half")
    write_folder(out, OWNED, _writer("run2"))
    assert not stale.exists() and (out / "a.csv").read_text() == "run2"


def test_the_folder_and_its_files_honour_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        out = tmp_path / "report"
        write_folder(out, OWNED, _writer("x"))
        assert oct(out.stat().st_mode & 0o777) == oct(0o755)
        assert oct((out / "a.csv").stat().st_mode & 0o777) == oct(0o644)
    finally:
        os.umask(old)


def test_unusable_output_folders_are_refused_upfront(tmp_path):
    (tmp_path / "report" / "data").mkdir(parents=True)
    with pytest.raises(SpikeprofError, match="holds folders that are not a report's"):
        check_unit_folder(tmp_path / "report", OWNED)
    (tmp_path / "file").write_text("x")
    with pytest.raises(SpikeprofError, match="is a file"):
        check_unit_folder(tmp_path / "file", OWNED)
    with pytest.raises(SpikeprofError, match="cannot write into"):
        check_unit_folder(__import__("pathlib").Path("/proc/x"), OWNED)
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o555)
        try:
            with pytest.raises(SpikeprofError, match="cannot write into"):
                check_unit_folder(locked / "report", OWNED)
        finally:
            locked.chmod(0o755)


def test_profile_refuses_an_unwritable_out_before_any_rollout(tmp_path):
    from typer.testing import CliRunner

    from spikeprof.cli import app

    args = ["profile", "models/ann-highway.pt", "--episodes", "50", "--out", "/proc/x"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "cannot write into /proc" in result.output
    assert "profiling" not in result.output  # no rollout started


def _nan_checkpoint(tmp_path, variant):
    import torch

    from spikeprof import checkpoint

    model, info = checkpoint.load(f"models/{variant}-highway.pt")
    with torch.no_grad():
        for p in model.parameters():
            p.fill_(float("nan"))
    return checkpoint.save(tmp_path / f"nan-{variant}.pt", model, scenario="highway", preset=info["preset"],
                           meta={"steps": 0, "seed": 0})


def test_nan_weights_warn_fail_the_gate_and_are_never_a_baseline(tmp_path):
    from typer.testing import CliRunner

    from spikeprof.cli import app

    runner = CliRunner()
    path = _nan_checkpoint(tmp_path, "ann")
    wrote = runner.invoke(app, ["check", str(path), "--baseline", str(tmp_path / "b.json"),
                                "--write-baseline", "--episodes", "1"])
    assert wrote.exit_code == 2 and "refusing to write a baseline: NaN or infinite parameters" in wrote.output
    assert not (tmp_path / "b.json").exists()
    gate = runner.invoke(app, ["check", str(path), "--baseline", "reports/baseline.json"])
    assert gate.exit_code == 1 and "NaN or infinite parameters in nan-ann" in gate.output


def test_profile_model_warns_on_nan_parameters_and_the_pytest_gate_fails(tmp_path):
    import torch

    from spikeprof import profile_model
    from spikeprof.testing import assert_within_baseline, write_baseline

    net = torch.nn.Sequential(torch.nn.Linear(4, 3))
    x = torch.rand(2, 5, 4)
    write_baseline(profile_model(net, x), tmp_path / "b.json")
    with torch.no_grad():
        net[0].weight[0, 0] = float("nan")
    with pytest.warns(UserWarning, match="parameters of 0 hold NaN"):
        result = profile_model(net, x)
    assert result.nonfinite_layers == ("0",)
    with pytest.raises(AssertionError, match="NaN or infinite"):
        assert_within_baseline(result, tmp_path / "b.json")
    with pytest.raises(SpikeprofError, match="refusing to write a baseline"):
        write_baseline(result, tmp_path / "c.json")

"""Hostile input to sweeps and run folders (issue 22): unreadable trial files are named (exit 2, or left
out with --allow-missing), seed ranges are linear and bounded, a killed driver leaves no Ray agents."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from spikeprof.cli import app
from spikeprof.errors import SpikeprofError
from spikeprof.files import csv_text, json_text
from spikeprof.sweep import grid

runner = CliRunner()
EPISODE = ("episode", "seed", "return", "length", "crashed", "crashes", "mean_speed")


def one_line_error(result, *words: str) -> str:
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def fake_trial(folder: Path, seed: int) -> None:
    """A finished trial's files, as a sweep writes them (numbers made up)."""
    (folder / "profile").mkdir(parents=True)
    (folder / "trial.json").write_text(json_text({"trial": folder.name, "status": "done", "attempts": 1}))
    episodes = [dict(zip(EPISODE, (i, i, 10.0 + seed + i, 30, 0, 0, 20.0), strict=True)) for i in range(2)]
    (folder / "evaluate.csv").write_text(csv_text(episodes, EPISODE))
    evals = [{"step": 100, "return_mean": 9.0 + seed}]
    (folder / "eval.csv").write_text(csv_text(evals, ("step", "return_mean")))
    summary = {"density_mean": 0.1, "density_max": 0.2, "dense_macs": 100, "macs": 100, "acs": 0,
               "other_ops": 5, "energy_pj": 460.0}
    (folder / "profile" / "summary.csv").write_text(csv_text([summary], tuple(summary)))
    (folder / "profile" / "layers.csv").write_text(csv_text([{"layer": "fc1", "density": 0.1}],
                                                            ("layer", "density")))


@pytest.fixture
def sweep_dir(tmp_path):
    """A sweep folder with 3 finished trials of ann, seeds 0-2 (no training: the files only)."""
    out = tmp_path / "sweep"
    spec = grid.make_spec("ann", "0-2", "highway", "cpu", 2)
    grid.write_spec(out, spec)
    for trial in spec.trials:
        fake_trial(grid.trial_folder(out, trial), trial.seed)
    return out


def test_the_fake_sweep_aggregates(sweep_dir):
    result = runner.invoke(app, ["aggregate", str(sweep_dir)])
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(open(sweep_dir / "aggregate.csv")))
    assert next(r for r in rows if r["metric"] == "return_mean")["n"] == "3"


# 4. unreadable trial files: named, exit 2, nothing written; --allow-missing leaves them out -------

BROKEN = {
    "binary evaluate.csv": ("evaluate.csv", b"\xff\xfe\x00\x81binary"),
    "binary eval.csv": ("eval.csv", b"\x89PNG\r\n\x1a\n\xff\xff"),
    "empty eval.csv": ("eval.csv", b""),
    "header-only eval.csv": ("eval.csv", b"step,return_mean\n"),
    "truncated trial.json": ("trial.json", b'{"trial": "ann-s1", "status": "do'),
    "binary layers.csv": ("profile/layers.csv", b"\xff\x00\xfe"),
}


@pytest.mark.parametrize("case", BROKEN)
def test_an_unreadable_trial_file_is_named_and_nothing_is_written(sweep_dir, case):
    name, data = BROKEN[case]
    path = sweep_dir / "trials" / "ann-s1" / name
    path.write_bytes(data)
    one_line_error(runner.invoke(app, ["aggregate", str(sweep_dir)]), str(path), "--allow-missing")
    assert not (sweep_dir / "sweep.csv").exists() and not (sweep_dir / "aggregate.csv").exists()


@pytest.mark.parametrize("case", ["binary eval.csv", "truncated trial.json", "empty eval.csv"])
def test_allow_missing_aggregates_the_rest_and_names_what_it_left_out(sweep_dir, case):
    name, data = BROKEN[case]
    (sweep_dir / "trials" / "ann-s1" / name).write_bytes(data)
    result = runner.invoke(app, ["aggregate", str(sweep_dir), "--allow-missing"])
    assert result.exit_code == 0, result.output
    assert "left out: ann-s1:" in result.output and "1 trials left out" in result.output
    rows = {r["trial"]: r for r in csv.DictReader(open(sweep_dir / "sweep.csv"))}
    assert rows["ann-s1"]["status"] == "unreadable" and name.split("/")[-1] in rows["ann-s1"]["error"]
    aggregate = list(csv.DictReader(open(sweep_dir / "aggregate.csv")))
    row = next(r for r in aggregate if r["metric"] == "return_mean")
    assert (row["n"], row["seeds"]) == ("2", "0 2")


def test_curves_names_a_binary_eval_csv(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json_text({"variant": "ann", "scenario": "highway", "preset": "cpu"}))
    (run / "eval.csv").write_bytes(b"\xff\xfe\x00\x81")
    result = runner.invoke(app, ["curves", str(run), "--out", str(tmp_path / "out")])
    one_line_error(result, str(run / "eval.csv"), "UTF-8")
    (run / "config.json").write_text("[" * 100_000)
    one_line_error(runner.invoke(app, ["curves", str(run), "--out", str(tmp_path / "out")]),
                   str(run / "config.json"))


# 6. seed ranges: linear, bounded ---------------------------------------------------------------

def test_a_huge_seed_range_is_refused_at_once():
    started = time.monotonic()
    for text in ("0-60000", "0-99999999999999999999", "0-5000,10000-15000"):
        with pytest.raises(SpikeprofError, match=f"at most {grid.MAX_TRIALS} trials"):
            grid.parse_seeds(text)
    assert time.monotonic() - started < 1.0


def test_parsing_the_largest_grid_is_linear():
    started = time.monotonic()
    assert len(grid.parse_seeds(f"0-{grid.MAX_TRIALS - 1}")) == grid.MAX_TRIALS
    with pytest.raises(SpikeprofError, match=r"repeated seed\(s\): 0, 1, 2, .*\(5000 in all\)"):
        grid.parse_seeds("0-4999,0-4999")
    assert time.monotonic() - started < 1.0


def test_variants_times_seeds_above_the_maximum_is_refused():
    with pytest.raises(SpikeprofError, match="20000 trials; a sweep has at most 10000"):
        grid.make_spec("ann,ssa", "0-9999", "highway", "cpu", 2)


def test_sweep_refuses_a_too_large_grid_with_exit_2_before_starting_ray(tmp_path):
    out = tmp_path / "big"
    result = runner.invoke(app, ["sweep", "--variants", "ann", "--seeds", "0-60000", "--out", str(out)])
    one_line_error(result, "at most 10000 trials")
    assert not out.exists()
    assert "10000 trials" in runner.invoke(app, ["sweep", "--help"]).output


# 13. a killed driver: the reaper ends what it started ------------------------------------------

def _state(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/stat", "rb") as handle:
            return handle.read().rsplit(b")", 1)[1].split()[0].decode()
    except OSError:
        return None


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="the reaper reads /proc (Linux)")
def test_a_sigkilled_driver_leaves_no_descendants_behind():
    """A stand-in for Ray: the driver starts the reaper, then a grandchild (as the raylet starts the
    agents); SIGKILL the driver; the grandchild ends within seconds, not Ray's 60 s."""
    code = ("import subprocess, time\n"
            "from spikeprof.sweep.runner import start_reaper\n"
            "start_reaper()\n"
            "child = subprocess.Popen(['sh', '-c', 'sleep 60 & echo $!; wait'],\n"
            "                         stdout=subprocess.PIPE, text=True)\n"
            "print(child.stdout.readline().strip(), flush=True)\n"
            "time.sleep(60)\n")
    driver = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        grandchild = int(driver.stdout.readline())
        time.sleep(1.2)  # the reaper records descendants every 0.5 s
        assert _state(grandchild) not in (None, "Z")
        driver.send_signal(signal.SIGKILL)
        driver.wait(timeout=10)
        deadline = time.monotonic() + 5
        while _state(grandchild) not in (None, "Z") and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _state(grandchild) in (None, "Z"), "the grandchild outlived the killed driver"
    finally:
        driver.kill()
        driver.wait(timeout=10)


def test_the_local_ray_instance_has_no_dashboard_and_a_reaper(monkeypatch):
    ray = pytest.importorskip("ray")
    from spikeprof.sweep import runner as sweep_runner

    calls = {}
    monkeypatch.setattr(ray, "is_initialized", lambda: False)  # this process has no Ray yet
    monkeypatch.setattr(ray, "init", lambda **kwargs: calls.update(kwargs))
    monkeypatch.setattr(sweep_runner, "start_reaper", lambda: calls.setdefault("reaper", True))
    assert sweep_runner.connect(None, 1) is True  # started here: the sweep shuts it down
    assert calls["include_dashboard"] is False and calls["reaper"] is True and calls["address"] == "local"


def test_a_process_connected_to_ray_already_keeps_its_ray(monkeypatch):
    ray = pytest.importorskip("ray")
    from spikeprof.sweep import runner as sweep_runner

    def no_second_ray(**kwargs):
        raise AssertionError("ray.init called again")

    monkeypatch.setattr(ray, "is_initialized", lambda: True)
    monkeypatch.setattr(ray, "init", no_second_ray)
    monkeypatch.setattr(sweep_runner, "start_reaper", no_second_ray)
    assert sweep_runner.connect(None, 1) is False  # not started here: the sweep leaves it running

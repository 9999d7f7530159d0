import os
from pathlib import Path

import pytest

# Offscreen rendering for highway-env's pygame renderer and a non-interactive matplotlib.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")
# One torch (OpenMP) thread per test process: the two xdist workers and the sweeps' Ray workers share
# the cores, and idle OpenMP threads spinning beside them only take CPU from the others.
os.environ.setdefault("OMP_NUM_THREADS", "1")

#: Test modules that share the session's :func:`untrained_report` (one worker builds it once).
_REPORT_USERS = {"test_profile_cli.py", "test_energy_reports.py", "test_training_step_cli.py"}


def pytest_collection_modifyitems(config, items):
    """Group the tests for ``--dist loadgroup`` (pytest-xdist): a module's tests run on one worker, so
    its module fixtures are built once; the sweep tests share one worker (one Ray instance for the
    session's 2 x 2 sweep and the fault tests' sweep), as do the users of :func:`untrained_report`."""
    for item in items:
        path = Path(str(item.path))
        group = ("sweep" if path.parent.name == "sweep" else
                 "untrained-report" if path.name in _REPORT_USERS else str(path))
        item.add_marker(pytest.mark.xdist_group(group))


#: The episodes and seed of :func:`untrained_report`.
REPORT_EPISODES, REPORT_SEED = 1, 3


@pytest.fixture(scope="session")
def untrained_checkpoints(tmp_path_factory):
    """Untrained ann / ssa / ttsa checkpoints for the cpu preset (real networks, fixed seed)."""
    import torch

    import spikeprof
    from spikeprof import checkpoint, nets

    folder = tmp_path_factory.mktemp("untrained")
    space = spikeprof.make_env("highway", preset="cpu", seed=0).observation_space
    paths = {}
    for variant in ("ann", "ssa", "ttsa"):
        torch.manual_seed(0)
        model = nets.build(variant, space)
        paths[variant] = checkpoint.save(folder / f"{variant}.pt", model, scenario="highway", preset="cpu",
                                         meta={"steps": 0, "seed": 0})
    return paths


@pytest.fixture(scope="session")
def untrained_report(tmp_path_factory, untrained_checkpoints):
    """One `spikeprof profile` of the three untrained checkpoints (default estimators, report.md, counted
    in a worker process beside the rollout; the tables only, ``--no-figures``): ``(folder, stdout)``.
    Shared by the report tests: read only."""
    from typer.testing import CliRunner

    from spikeprof.cli import app

    out = tmp_path_factory.mktemp("report") / "r"
    args = [str(untrained_checkpoints[v]) for v in ("ann", "ssa", "ttsa")]
    result = CliRunner().invoke(app, ["profile", *args, "--episodes", str(REPORT_EPISODES), "--seed",
                                      str(REPORT_SEED), "--out", str(out), "--format", "md", "--overlap",
                                      "--no-figures"])
    assert result.exit_code == 0, result.output
    return out, result.stdout

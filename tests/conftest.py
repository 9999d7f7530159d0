import os

import pytest

# Offscreen rendering for highway-env's pygame renderer and a non-interactive matplotlib.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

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

"""`spikeprof show-obs`: bad input gives one line and exit 2; a real run writes a PNG."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from spikeprof.cli import app

runner = CliRunner()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--env", "city"], "Error: unknown scenario 'city'; valid choices: highway, roundabout"),
        (["--preset", "gpu"], "Error: unknown preset 'gpu'; valid choices: paper, cpu"),
        (["--steps", "0"], "Error: --steps must be positive, got 0"),
        (["--seed", "-1"], "Error: --seed must be a non-negative integer, got -1"),
        (["--out", "{tmp}/missing/obs.png"], "Error: output folder does not exist:"),
        (["--out", "{tmp}/obs.jpg"], "Error: --out must name a .png file"),
    ],
)
def test_bad_input_prints_one_error_line_and_exits_2(tmp_path, args, message):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "obs.png")]
    result = runner.invoke(app, ["show-obs", *args])
    assert result.exit_code == 2
    assert result.stderr.startswith(message) and result.stderr.count("\n") == 1
    assert "Traceback" not in result.output
    assert list(tmp_path.iterdir()) == []  # nothing written, not even a temp file


def test_show_obs_writes_a_png(tmp_path):
    import matplotlib.image

    out = tmp_path / "obs.png"
    result = runner.invoke(
        app,
        [
            "show-obs",
            "--env",
            "roundabout",
            "--preset",
            "cpu",
            "--seed",
            "0",
            "--steps",
            "1",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(out)
    assert image.shape[0] > 300 and image.shape[1] > 600  # two panels side by side
    assert [p.name for p in tmp_path.iterdir()] == ["obs.png"]  # the temp file was renamed away

"""A user's own model through the CLI and the pytest gate: `profile --model`, `check --model`,
spikeprof.testing; and its bad input, each one line and exit 2."""

from __future__ import annotations

import csv
import json
import re
import textwrap

import pytest
import torch
from typer.testing import CliRunner

from spikeprof import profile_model
from spikeprof.cli import app
from spikeprof.errors import SpikeprofError
from spikeprof.testing import assert_within_baseline, write_baseline

runner = CliRunner()

MODEL = textwrap.dedent('''
    import snntorch as snn
    import torch
    from torch import nn

    SCALE = {scale}

    def build():
        torch.manual_seed(0)
        net = nn.Sequential(nn.Conv2d(1, 4, 3, padding=1), snn.Leaky(beta=0.9, init_hidden=True),
                            nn.Flatten(), nn.Linear(4 * 6 * 6, 5),
                            snn.Leaky(beta=0.9, init_hidden=True, output=True))
        with torch.no_grad():
            net[0].weight.mul_(SCALE)
        return net
''')


@pytest.fixture()
def user_files(tmp_path):
    (tmp_path / "mynet.py").write_text(MODEL.format(scale=1.0))
    torch.manual_seed(1)
    torch.save(torch.rand(4, 3, 1, 6, 6) * 2, tmp_path / "x.pt")  # [T, B, ...]
    return tmp_path


def _cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_profile_model_writes_the_full_report_per_sample(user_files):
    out = user_files / "report"
    result = _cli("profile", "--model", f"{user_files / 'mynet.py'}:build", "--inputs", user_files / "x.pt",
                  "--out", out)
    assert result.exit_code == 0, result.output
    names = {p.name for p in out.iterdir()}
    assert {"layers.csv", "timesteps.csv", "energy.csv", "summary.csv", "breakeven.csv", "report.md",
            "density_per_layer.png", "density_over_time.png", "energy_per_decision.png",
            "breakeven.png"} <= names
    rows = list(csv.DictReader((out / "layers.csv").open()))
    lif = next(r for r in rows if r["layer"] == "1")
    assert lif["spike_kind"] == "binary" and 0 < float(lif["density"]) < 1
    summary = json.loads((out / "summary.json").read_text())["models"][0]
    assert summary["decisions"] == 3  # samples: B of the [T, B, ...] input
    steps = [r for r in csv.DictReader((out / "timesteps.csv").open()) if r["layer"] == "1"]
    assert [r["t"] for r in steps] == ["0", "1", "2", "3"]
    assert (out / "report.md").read_text().startswith("# spikeprof profile\n\nPer sample")


def test_check_model_passes_and_fails_on_a_scaled_layer(user_files):
    base = user_files / "b.json"
    x = user_files / "x.pt"
    wrote = _cli("check", "--model", f"{user_files / 'mynet.py'}:build", "--inputs", x, "--baseline", base,
                 "--write-baseline")
    assert wrote.exit_code == 0, wrote.output
    same = _cli("check", "--model", f"{user_files / 'mynet.py'}:build", "--inputs", x, "--baseline", base)
    assert same.exit_code == 0 and same.output.startswith("OK: 1 model, "), same.output
    (user_files / "mynet.py").write_text(MODEL.format(scale=3.0))
    moved = _cli("check", "--model", f"{user_files / 'mynet.py'}:build", "--inputs", x, "--baseline", base)
    assert moved.exit_code == 1, moved.output
    # the scaled conv drives its neuron harder: its density, the next layer's ACs and the energy move
    assert re.search(r"mynet\s+1\s+density\s", moved.output)
    assert re.search(r"mynet\s+3\s+energy_pj\s", moved.output)
    assert re.search(r"mynet\s+\(global\)\s+density_mean\s", moved.output)


def test_the_pytest_gate_in_three_lines(user_files, monkeypatch):
    monkeypatch.syspath_prepend(str(user_files))
    import mynet  # noqa: F401 - the user's module

    x = torch.load(user_files / "x.pt")
    path = user_files / "gate.json"
    write_baseline(profile_model(mynet.build(), x), path)
    assert_within_baseline(profile_model(mynet.build(), x), path)  # the three lines: profile, assert
    net = mynet.build()
    with torch.no_grad():
        net[0].weight.mul_(3.0)
    with pytest.raises(AssertionError) as moved:
        assert_within_baseline(profile_model(net, x), path)
    text = str(moved.value)
    assert re.search(r"Sequential\s+1\s+density\s+\S+\s+\S+\s+[+-]\d", text)
    # a looser per-layer tolerance still gates the globals
    with pytest.raises(AssertionError, match=r"\(global\)"):
        assert_within_baseline(profile_model(net, x), path, layer_rtol=100.0)


def test_a_small_move_is_printed_with_the_digits_that_show_it(user_files):
    path = user_files / "gate.json"
    x = torch.load(user_files / "x.pt")
    import importlib.util

    spec = importlib.util.spec_from_file_location("mynet_small", user_files / "mynet.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    result = profile_model(module.build(), x)
    write_baseline(result, path)
    document = json.loads(path.read_text())
    document["models"]["Sequential"]["global"]["energy_pj"] *= 1.0004
    path.write_text(json.dumps(document))
    with pytest.raises(AssertionError, match=r"-0\.04%"):
        assert_within_baseline(result, path, rtol=0.0001)


@pytest.mark.parametrize("case, args, message", [
    ("no file", ["--model", "nofile.py:build"], "no such file"),
    ("no factory", ["--model", "{dir}/mynet.py:nothere"], "defines no callable 'nothere'"),
    ("not a module", ["--model", "{dir}/bad.py:build"], "returned int, not an nn.Module"),
    ("raises", ["--model", "{dir}/bad.py:broken"], "broken() failed: ValueError: nope"),
    ("bad spec", ["--model", "{dir}/mynet.py"], "FILE.py:FACTORY"),
    ("junk inputs", ["--model", "{dir}/mynet.py:build", "--inputs", "{dir}/junk.pt"], "not a tensor file"),
    ("dict inputs", ["--model", "{dir}/mynet.py:build", "--inputs", "{dir}/dict.pt"], "holds dict"),
    ("no inputs file", ["--model", "{dir}/mynet.py:build", "--inputs", "{dir}/none.pt"], "no such file"),
    ("1-d inputs", ["--model", "{dir}/mynet.py:build", "--inputs", "{dir}/short.pt"], "at least 2 dim"),
    ("wrong shape", ["--model", "{dir}/mynet.py:build", "--inputs", "{dir}/wide.pt"], "failed on --inputs"),
    ("nan inputs", ["--model", "{dir}/mynet.py:build", "--inputs", "{dir}/nan.pt"], "NaN"),
    ("both", ["{dir}/x.pt", "--model", "{dir}/mynet.py:build"], "not both"),
    ("unknown deployment", ["--model", "{dir}/mynet.py:build", "--deployment", "highway"],
     "unknown deployment scenario 'highway'"),
    ("bad deployment file", ["--model", "{dir}/mynet.py:build", "--deployment", "{dir}/dep.json"],
     "buffer_kib must be a positive integer"),
])
def test_bad_user_model_input_is_one_line_and_exit_2(user_files, case, args, message):
    (user_files / "bad.py").write_text(
        "def build():\n    return 3\n\ndef broken():\n    raise ValueError('nope')\n"
    )
    (user_files / "junk.pt").write_bytes(b"not a tensor")
    torch.save({"a": 1}, user_files / "dict.pt")
    torch.save(torch.rand(3), user_files / "short.pt")
    torch.save(torch.rand(4, 3, 2, 6, 6), user_files / "wide.pt")
    torch.save(torch.full((4, 3, 1, 6, 6), float("nan")), user_files / "nan.pt")
    (user_files / "dep.json").write_text('{"snn": {"platform": "loihi"}, "ann": {"platform": "accel45", '
                                         '"dataflow": "dense", "buffer_kib": -1}}')
    args = [a.format(dir=user_files) for a in args]
    if "--inputs" not in args and case not in ("both",):
        args += ["--inputs", str(user_files / "x.pt")]
    result = _cli("profile", *args, "--out", user_files / "o")
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1


def test_the_gate_refuses_a_baseline_of_the_other_subject(user_files):
    path = user_files / "gate.json"
    write_baseline(profile_model(torch.nn.Sequential(torch.nn.Linear(3, 2)), torch.rand(2, 4, 3)), path)
    result = _cli("check", user_files / "x.pt", "--baseline", path)
    assert result.exit_code == 2


def test_testing_refuses_a_result_without_samples():
    from spikeprof.profiler import profile

    net = torch.nn.Linear(3, 2)
    with profile(net) as prof:
        net(torch.rand(2, 3))
    with pytest.raises(SpikeprofError, match="how many samples"):
        write_baseline(prof.result(), "unused.json")


def test_a_newcomers_commands_work_in_a_fresh_folder(user_files, monkeypatch):
    # A factory with random initialisation and no seed of its own: the CLI seeds torch, so the
    # gate passes on the same command; --out runs/NAME is created with its parent.
    (user_files / "unseeded.py").write_text(MODEL.format(scale=1.0).replace("    torch.manual_seed(0)\n", ""))
    monkeypatch.chdir(user_files)
    spec = "unseeded.py:build"
    made = _cli("profile", "--model", spec, "--inputs", "x.pt", "--out", "runs/mynet")
    assert made.exit_code == 0, made.output
    assert (user_files / "runs" / "mynet" / "layers.csv").is_file()
    wrote = _cli("check", "--model", spec, "--inputs", "x.pt", "--baseline", "b.json", "--write-baseline")
    assert wrote.exit_code == 0, wrote.output
    again = _cli("check", "--model", spec, "--inputs", "x.pt", "--baseline", "b.json")
    assert again.exit_code == 0, again.output
    other = _cli("check", "--model", spec, "--inputs", "x.pt", "--baseline", "b.json", "--seed", "3")
    assert other.exit_code == 2 and "--seed only goes with --write-baseline" in other.output


ANN = textwrap.dedent("""
    import torch
    from torch import nn

    def build():
        torch.manual_seed(0)
        return nn.Sequential(nn.Conv2d(1, 4, 3, padding=1), nn.ReLU(), nn.Flatten(), nn.Linear(4 * 6 * 6, 5))
""")


def test_an_ann_stepped_over_the_time_axis_is_named_and_one_forward_per_sample_is_not(user_files):
    (user_files / "ann.py").write_text(ANN)
    (user_files / "ann_once.py").write_text(ANN + "\n\ndef run(model, inputs):\n    model(inputs.mean(0))\n")
    snn_model = f"{user_files / 'mynet.py'}:build"
    stepped = _cli("profile", "--model", snn_model, "--model", f"{user_files / 'ann.py'}:build",
                   "--inputs", user_files / "x.pt", "--out", user_files / "a", "--no-figures")
    assert stepped.exit_code == 0, stepped.output
    assert "warning: ann has no spiking neuron but ran over 4 time steps per sample" in stepped.output
    once = _cli("profile", "--model", snn_model, "--model", f"{user_files / 'ann_once.py'}:build",
                "--inputs", user_files / "x.pt", "--out", user_files / "b", "--no-figures")
    assert once.exit_code == 0, once.output
    assert "no spiking neuron but ran over" not in once.output
    rows = list(csv.DictReader((user_files / "b" / "verdict.csv").open()))
    assert rows and {r["baseline"] for r in rows} == {"ann_once"}

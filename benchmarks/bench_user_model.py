"""How long ``spikeprof.profile_model`` takes on a user's tutorial-size SNN, against its plain forward.

Two models, untrained (seeded weights), on seeded inputs:

* **snnTorch tutorial 5**: ``Linear(784, 1000)`` - ``snn.Leaky(beta=0.95)`` - ``Linear(1000, 10)`` -
  ``snn.Leaky``; its ``forward`` loops over ``num_steps = 25`` on a static input ``[B, 784]`` (``B = 8``),
  so it is profiled with ``profile_model(net, x, time_layout="static")``;
* **SpikingJelly** multi-step CSNN of ``cross_check_frameworks.py`` (its conv_fashion_mnist tutorial:
  128 channels, T = 4, the image repeated over T, ``[T, B, 1, 28, 28]``; BatchNorm statistics set from
  the batch so that it fires), profiled with ``profile_model(net, x)`` (time-major).

Modes, each one call on the same batch: (a) ``plain``: the forward under ``torch.no_grad`` (after the
framework's state reset, as profile_model does it); (b) ``spikeprof``: ``profile_model`` (set-up,
the counted forward, the folds and the ``ProfileResult``); (c) ``sj-counter``: SpikingJelly 2.0's op
counter, ``DispatchCounterMode([SynOpCounter(), ACCounter(), MACCounter()])`` under ``torch.no_grad``
(the three counts spikeprof's ``acs`` / ``macs`` compare with; SpikingJelly model only). ``--repeats``
paired repeats, the modes' order rotated from one repeat to the next (as ``bench_profile.py`` does), one
warm-up of each mode first; CPU time of this process (``time.process_time``, 1 torch thread) and wall
time. Printed: the medians, and the ratios (b)/(a) and (c)/(a): median of the repeats' paired ratios with
a distribution-free interval of that median (order statistics). The issue's target: (b)/(a) <= 2.
Where it is not met, a cProfile of ``profile_model`` on that model (top ``--top`` by cumulative time).

spikingjelly is not a spikeprof dependency (its declared dependencies pull a CUDA torch)::

    pip install --no-deps spikingjelly==2.0.0 loguru norse==1.1.0 sinabs==3.1.3 pbr nir nirtorch h5py
    python benchmarks/bench_user_model.py --repeats 9
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from math import comb
from statistics import median

import snntorch as snn
import torch
from cross_check_frameworks import INSTALL, calibrate_bn, sj_csnn, sj_input
from torch import nn

import spikeprof
from spikeprof.profiler import profile_model

CLOCK = time.process_time  # CPU time of this process: less sensitive to other jobs than wall time
TARGET = 2.0  # profile_model / plain forward


class TutorialNet(nn.Module):
    """snnTorch tutorial 5's fully connected SNN, as the tutorial writes it."""

    def __init__(self, num_inputs=784, num_hidden=1000, num_outputs=10, num_steps=25, beta=0.95):
        super().__init__()
        self.num_steps = num_steps
        self.fc1 = nn.Linear(num_inputs, num_hidden)
        self.lif1 = snn.Leaky(beta=beta)
        self.fc2 = nn.Linear(num_hidden, num_outputs)
        self.lif2 = snn.Leaky(beta=beta)

    def forward(self, x):
        mem1 = self.lif1.init_leaky()
        mem2 = self.lif2.init_leaky()
        spk2_rec, mem2_rec = [], []
        for _step in range(self.num_steps):
            cur1 = self.fc1(x)
            spk1, mem1 = self.lif1(cur1, mem1)
            cur2 = self.fc2(spk1)
            spk2, mem2 = self.lif2(cur2, mem2)
            spk2_rec.append(spk2)
            mem2_rec.append(mem2)
        return torch.stack(spk2_rec, dim=0), torch.stack(mem2_rec, dim=0)


def median_interval(values: list[float], level: float = 0.95) -> tuple[float, float, float, float]:
    """(median, low, high, coverage): the sample median and an order-statistics interval for the true
    median of coverage >= ``level`` (with too few values: the whole range and its lower coverage)."""
    xs, n = sorted(values), len(values)
    k, tail = 0, 0.0
    while k < n // 2 and tail + comb(n, k) / 2**n <= (1 - level) / 2:
        tail += comb(n, k) / 2**n
        k += 1
    if k == 0:
        k, tail = 1, 1 / 2**n
    return median(xs), xs[k - 1], xs[n - k], 1 - 2 * tail


# ------------------------------------------------------------------------------------------- the modes


def models(args) -> list[tuple[str, nn.Module, torch.Tensor, dict, bool]]:
    """(name, model, input, profile_model kwargs, whether SpikingJelly's counter applies)."""
    gen = torch.Generator().manual_seed(args.seed)
    torch.manual_seed(args.seed)
    fc = TutorialNet(num_steps=args.snntorch_steps).eval()
    x_fc = torch.rand(args.batch, 784, generator=gen)
    out = [(f"snnTorch tutorial 5 (T={args.snntorch_steps}, B={args.batch})", fc, x_fc,
            {"time_layout": "static"}, False)]
    try:
        from loguru import logger

        logger.remove()
        torch.manual_seed(args.seed)
        sj = sj_csnn(args.sj_channels)
        x_sj = sj_input(args.sj_steps, args.batch, args.seed)
        calibrate_bn(sj, x_sj)
        name = f"SJ CSNN ({args.sj_channels} ch, T={args.sj_steps}, B={args.batch})"
        out.append((name, sj, x_sj, {}, True))
    except ImportError:
        print(f"spikingjelly not installed: its CSNN skipped ({INSTALL})")
    return out


def reset(model: nn.Module) -> None:
    if any(type(m).__module__.startswith("spikingjelly") for m in model.modules()):
        from spikingjelly.activation_based import functional

        functional.reset_net(model)


def run_plain(model, x, kwargs):
    reset(model)
    with torch.no_grad():
        model(x)


def run_spikeprof(model, x, kwargs):
    return profile_model(model, x, **kwargs)


def run_sj_counter(model, x, kwargs):
    from spikingjelly.activation_based.op_counter import (
        ACCounter,
        DispatchCounterMode,
        MACCounter,
        SynOpCounter,
    )

    reset(model)
    counters = [SynOpCounter(), ACCounter(), MACCounter()]
    with torch.no_grad(), DispatchCounterMode(counters):
        model(x)
    return tuple(c.get_total() for c in counters)


MODES = {"plain": run_plain, "spikeprof": run_spikeprof, "sj-counter": run_sj_counter}


def timed(fn, model, x, kwargs) -> tuple[float, float, object]:
    cpu, wall = CLOCK(), time.perf_counter()
    out = fn(model, x, kwargs)
    return CLOCK() - cpu, time.perf_counter() - wall, out


def cprofile_top(model, x, kwargs, top: int) -> str:
    profiler = cProfile.Profile()
    profiler.enable()
    profile_model(model, x, **kwargs)
    profiler.disable()
    stream = io.StringIO()
    pstats.Stats(profiler, stream=stream).sort_stats("cumulative").print_stats(top)
    return stream.getvalue()


# ------------------------------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=9, help="paired repeats (9: a 96 %% median interval)")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--snntorch-steps", type=int, default=25, help="num_steps (snnTorch tutorial 5: 25)")
    parser.add_argument("--sj-steps", type=int, default=4, help="T of the SJ CSNN (its tutorial: 4)")
    parser.add_argument("--sj-channels", type=int, default=128, help="its tutorial: 128")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--top", type=int, default=15, help="cProfile rows where the target is not met")
    parser.add_argument("--cprofile", action="store_true", help="cProfile even where the target is met")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # steadier timings on a shared machine
    print(f"spikeprof {spikeprof.__version__}, torch {torch.__version__}, 1 thread; {args.repeats} paired "
          "repeats in rotated order after one warm-up per mode; CPU ms of this process (wall ms in brackets)")
    rows, verdicts, slow = [], [], []
    for name, model, x, kwargs, sj in models(args):
        modes = [m for m in MODES if sj or m != "sj-counter"]
        warm = {m: timed(MODES[m], model, x, kwargs)[0] for m in modes}  # warm-up: imports, C kernels
        cpu = {m: [] for m in modes}
        wall = {m: [] for m in modes}
        results = []
        for repeat in range(args.repeats):
            shift = repeat % len(modes)
            for mode in modes[shift:] + modes[:shift]:
                c, w, out = timed(MODES[mode], model, x, kwargs)
                cpu[mode].append(c)
                wall[mode].append(w)
                if mode == "spikeprof":
                    results.append(out)
        same = all(r == results[0] for r in results)
        ratios = {m: median_interval([a / p for a, p in zip(cpu[m], cpu["plain"], strict=True)])
                  for m in modes if m != "plain"}
        wall_ratios = {m: median([a / p for a, p in zip(wall[m], wall["plain"], strict=True)])
                       for m in modes if m != "plain"}
        rows.append((name, modes, cpu, wall, ratios, wall_ratios, same, warm))
        mid, _, high, _ = ratios["spikeprof"]
        met = mid <= TARGET
        verdict = f"{name}: {mid:.2f}x {'met' if met else 'NOT met'}"
        if met and high > TARGET:
            verdict += f" (interval up to {high:.2f}x)"
        verdicts.append(verdict)
        if not met or args.cprofile:
            slow.append((name, model, x, kwargs))
    coverage = 100 * median_interval(list(range(args.repeats)))[3]
    print(f"\n{'model':34} {'plain ms':>16} {'spikeprof ms':>16} {'sj-counter ms':>16} "
          f"{'(b)/(a) CPU [interval]':>25} {'(c)/(a) CPU [interval]':>25} {'(b)/(a) wall':>12} "
          f"{'(c)/(a) wall':>12} same-counts")
    for name, modes, cpu, wall, ratios, wall_ratios, same, _ in rows:
        cells = []
        for mode in MODES:
            if mode in modes:
                cells.append(f"{1e3 * median(cpu[mode]):7.1f} ({1e3 * median(wall[mode]):6.1f})")
            else:
                cells.append(f"{'-':>16}")
        shown = []
        for mode in ("spikeprof", "sj-counter"):
            if mode in ratios:
                mid, lo, hi, _ = ratios[mode]
                shown.append(f"{mid:7.2f}x [{lo:5.2f}, {hi:5.2f}]")
            else:
                shown.append(f"{'-':>25}")
        walls = [f"{wall_ratios[m]:11.2f}x" if m in wall_ratios else f"{'-':>12}"
                 for m in ("spikeprof", "sj-counter")]
        print(f"{name:34} {' '.join(f'{c:>16}' for c in cells)} {shown[0]:>25} {shown[1]:>25} "
              f"{walls[0]} {walls[1]} {'yes' if same else 'NO'}")
    print(f"(ratios: median of the {args.repeats} paired ratios, interval of the median of coverage "
          f"{coverage:.0f} %; ms: medians)")
    for name, _, _, _, _, _, _, warm in rows:
        print(f"first (warm-up) call, CPU ms, not in the medians: {name}: "
              + ", ".join(f"{m} {1e3 * v:.1f}" for m, v in warm.items()))
    print(f"target (b)/(a) <= {TARGET:g}x (CPU time, median): " + "; ".join(verdicts))
    for name, model, x, kwargs in slow:
        print(f"\ncProfile of profile_model on {name}, top {args.top} by cumulative time:")
        print(cprofile_top(model, x, kwargs, args.top))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""spikeprof.profile_model per layer beside SpikingJelly 2.0's op counters and sinabs' SNNAnalyzer.

The same models, written as each framework's own tutorial writes them, untrained (seeded weights),
on the same seeded inputs:

* **SpikingJelly** multi-step CSNN, ``spikingjelly.activation_based.examples.conv_fashion_mnist``'s
  ``CSNN.conv_fc``: ``layer.Conv2d`` / ``layer.BatchNorm2d`` / ``neuron.IFNode`` (``--sj-neuron lif``:
  ``LIFNode``) / ``layer.MaxPool2d`` x2, ``layer.Flatten``, ``layer.Linear`` / ``IFNode`` x2,
  ``functional.set_step_mode(net, "m")``, on the tutorial's input: a static image repeated T times,
  ``[T, B, 1, 28, 28]`` (real-valued: the first conv is MACs for every tool). Eval mode; by default the
  BatchNorm running statistics are first set from this batch (one train-mode pass, ``momentum=None``)
  so that the untrained net fires at all (``--no-bn-calibration``: the initial statistics).
* **sinabs** squeeze CSNN (its BPTT tutorials' style): ``nn.Conv2d`` / ``sl.IAFSqueeze(batch_size=B)`` /
  ``sl.SumPool2d`` x2, ``nn.Flatten``, ``nn.Linear`` / ``IAFSqueeze``; input Bernoulli spikes merged
  ``[B*T, 1, 28, 28]`` for sinabs, ``[B, T, ...]`` for ``profile_model(..., time_layout="batch-major")``.
* **norse** ``norse.torch.models.conv.ConvNet`` (the net of norse's MNIST task: conv-LIFCell-maxpool x2,
  ``10 * conv2``, fc-LIFCell, ``LILinearCell`` read-out; its ``forward`` loops over a time-major
  ``[T, B, 1, 28, 28]``), Bernoulli spikes in. norse has no op counter of its own: only SpikingJelly's.

Counted by: SpikingJelly's ``SynOpCounter`` (spike-driven mm / conv), ``ACCounter`` and ``MACCounter``
under one ``DispatchCounterMode`` (aten-level, so they run on any framework's model; per module scope,
shown here exclusive of child modules), the mean of each neuron's output for firing rates (SpikingJelly
nets, as its ``monitor.OutputMonitor`` records it); sinabs' ``SNNAnalyzer`` (synops of ``nn.Conv2d`` /
``nn.Linear``, firing rates of spiking layers; sinabs net only); ``spikeprof.profile_model``
(``acs``, ``macs``, ``dense_macs``, other ops = adds + mults of norms, neurons, pools, bias, scales;
``density`` = non-zero outputs / outputs, and the mean count per output ``events_per_neuron_step``
for count neurons). Every tool sees a fresh deep copy of
the model (no tool's hooks in another's counts). All counts **per sample** (T steps included):
SpikingJelly's totals are per batch and divided by B here; sinabs' synops are already means over the
batch, summed over time; spikeprof's are divided by ``result.samples``. Nothing is tuned to agree:
each row's ``why`` column names the definition behind any difference (legend printed under each table).

spikingjelly, norse and sinabs are not spikeprof dependencies (their declared dependencies pull a CUDA
torch), so install them without their dependencies::

    pip install --no-deps spikingjelly==2.0.0 loguru norse==1.1.0 sinabs==3.1.3 pbr nir nirtorch h5py
    python benchmarks/cross_check_frameworks.py --batch 8
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import warnings

import torch
from torch import nn

import spikeprof
from spikeprof.profiler import profile_model

INSTALL = "pip install --no-deps spikingjelly==2.0.0 loguru norse==1.1.0 sinabs==3.1.3 pbr nir nirtorch h5py"

# Why a row's counts differ between the tools: a difference of definition, found in each tool's source.
REASONS = {
    "bn": "SJ counts BatchNorm (eval) as numel MACs (x*gamma+beta) and C+numel ACs (var+eps, x-mean); "
          "spikeprof counts it as norm ops (other ops), neither MACs nor ACs",
    "neuron": "SJ's ACCounter counts a neuron's own aten add/sub/rsub (charge, reset) as ACs; spikeprof "
              "counts the update, threshold and reset as neuron ops (other ops), not ACs",
    "pool": "SJ's ACCounter counts avg_pool2d as out x (k^2 - 1) ACs (sinabs' SumPool2d is LPPool2d, p=1: "
            "an avg_pool2d inside); spikeprof counts pooling as other ops",
    "count": "the input holds integer spike counts above 1 (sinabs MultiSpike, summed by SumPool2d): "
             "SJ's spike test (all values 0 or 1) fails, so SJ counts the whole op as dense MACs, no SynOps; "
             "spikeprof and sinabs count value-weighted ACs (n accumulates per count n)",
    "bias": "bias adds: spikeprof counts one add per output (other ops); SJ's conv / addmm rules ignore bias",
    "root": "norse ConvNet's forward runs 10 * conv2, F.max_pool2d and F.relu itself (the root row): "
            "spikeprof counts them (scale ops, 1 add per pooled input element, 1 per relu); SJ has no rule "
            "for mul, max_pool2d or relu",
    "maxpool": "max pooling: SJ has no rule for max_pool2d (not counted); spikeprof counts 1 add (compare) "
               "per input element in other ops",
    "rate": "sinabs' firing_rate is the mean output (spike count) per neuron and step; spikeprof's "
            "density is non-zero outputs / outputs (a count of 2 is one); spikeprof's mean count, "
            "events_per_neuron_step, is the like of sinabs' (shown in brackets)",
    "lint": "a LI read-out (norse LILinearCell): SJ's ACCounter counts its voltage add/sub ops as ACs; "
            "spikeprof counts them as elementwise ops (other ops) and no neuron (it emits voltages)",
}


def require_frameworks():
    try:
        import sinabs  # noqa: F401
        import spikingjelly  # noqa: F401
        from loguru import logger
    except ImportError:
        print(f"spikingjelly / sinabs are not installed (not spikeprof dependencies); install them with:\n"
              f"  {INSTALL}")
        sys.exit(1)
    logger.remove()  # SpikingJelly logs through loguru
    try:
        import norse  # noqa: F401
        return True
    except ImportError:
        return False


# ---------------------------------------------------------------------------------------------- models


def sj_csnn(channels: int = 128, neuron_kind: str = "if") -> nn.Module:
    """SpikingJelly's conv_fashion_mnist ``CSNN.conv_fc``, multi-step: takes ``[T, B, 1, 28, 28]``."""
    from spikingjelly.activation_based import functional, layer, neuron, surrogate

    def node():
        if neuron_kind == "lif":
            return neuron.LIFNode(tau=2.0, surrogate_function=surrogate.ATan())
        return neuron.IFNode(surrogate_function=surrogate.ATan())

    net = nn.Sequential(
        layer.Conv2d(1, channels, kernel_size=3, padding=1, bias=False),
        layer.BatchNorm2d(channels),
        node(),
        layer.MaxPool2d(2, 2),  # 14 * 14
        layer.Conv2d(channels, channels, kernel_size=3, padding=1, bias=False),
        layer.BatchNorm2d(channels),
        node(),
        layer.MaxPool2d(2, 2),  # 7 * 7
        layer.Flatten(),
        layer.Linear(channels * 7 * 7, channels * 4 * 4, bias=False),
        node(),
        layer.Linear(channels * 4 * 4, 10, bias=False),
        node(),
    )
    functional.set_step_mode(net, step_mode="m")
    return net


def sj_input(steps: int, batch: int, seed: int) -> torch.Tensor:
    """The tutorial's input: seeded images ``[B, 1, 28, 28]`` repeated over T, ``[T, B, 1, 28, 28]``."""
    gen = torch.Generator().manual_seed(seed)
    image = torch.rand(batch, 1, 28, 28, generator=gen)
    return image.unsqueeze(0).expand(steps, -1, -1, -1, -1).contiguous()


def calibrate_bn(net: nn.Module, x: torch.Tensor) -> None:
    """Set every BatchNorm's running statistics from ``x`` (one train-mode pass, cumulative average)."""
    from spikingjelly.activation_based import functional

    for module in net.modules():
        if isinstance(module, nn.modules.batchnorm._BatchNorm):
            module.reset_running_stats()
            module.momentum = None
    net.train()
    with torch.no_grad():
        net(x)
    functional.reset_net(net)
    net.eval()


def sinabs_csnn(batch: int, channels: int = 16) -> nn.Module:
    """A sinabs squeeze CSNN: input merged ``[B*T, 1, 28, 28]``."""
    import sinabs.layers as sl

    return nn.Sequential(
        nn.Conv2d(1, channels, 3, padding=1, bias=False),
        sl.IAFSqueeze(batch_size=batch),
        sl.SumPool2d(2),
        nn.Conv2d(channels, 2 * channels, 3, padding=1, bias=False),
        sl.IAFSqueeze(batch_size=batch),
        sl.SumPool2d(2),
        nn.Flatten(),
        nn.Linear(2 * channels * 7 * 7, 10, bias=False),
        sl.IAFSqueeze(batch_size=batch),
    )


def spike_input(steps: int, batch: int, seed: int) -> torch.Tensor:
    """Bernoulli spikes of seeded images, time-major ``[T, B, 1, 28, 28]``."""
    gen = torch.Generator().manual_seed(seed)
    image = torch.rand(batch, 1, 28, 28, generator=gen)
    return (torch.rand(steps, *image.shape, generator=gen) < image).float()


def norse_convnet() -> nn.Module:
    from norse.torch.models.conv import ConvNet

    return ConvNet()


def reset(model: nn.Module) -> None:
    """Each framework's own state reset (SpikingJelly reset_net, sinabs reset_states)."""
    for module in model.modules():
        for name in ("reset", "reset_states"):
            fn = getattr(module, name, None)
            if callable(fn) and type(module).__module__.split(".")[0] in ("spikingjelly", "sinabs"):
                fn()
                break


# ------------------------------------------------------------------------------------------- the tools


def run_spikeprof(model: nn.Module, x: torch.Tensor, layout: str):
    result = profile_model(copy.deepcopy(model), x, time_layout=layout)
    n = result.samples
    rows = {}
    for lay in result.layers:
        rows[lay.name] = {
            "kind": lay.kind, "dense": lay.dense_macs / n, "macs": lay.macs / n, "acs": lay.acs / n,
            "other": lay.other_ops / n, "density": lay.density if lay.is_neuron else math.nan,
            "mean_count": lay.events_per_neuron_step if lay.spike_kind == "count" else math.nan,
        }
    return result, rows


def _exclusive(records: dict[str, dict], root: str) -> dict[str, float]:
    """{module name (spikeprof's, root ``(root)``): count of its own ops, children's subtracted}."""
    totals = {scope: sum(v.values()) for scope, v in records.items() if scope != "Global"}
    out = {}
    for scope, value in totals.items():
        children = sum(v for s, v in totals.items() if s.startswith(scope + ".") and s.count(".") ==
                       scope.count(".") + 1)
        name = "(root)" if scope == root else scope[len(root) + 1:]
        out[name] = value - children
    return out


def run_sj_counters(model: nn.Module, x: torch.Tensor, batch: int) -> dict[str, dict[str, float]]:
    """SpikingJelly's SynOps / ACs / MACs per module (exclusive), per sample."""
    from spikingjelly.activation_based.op_counter import (
        ACCounter,
        DispatchCounterMode,
        MACCounter,
        SynOpCounter,
    )

    model = copy.deepcopy(model)
    reset(model)
    counters = {"synops": SynOpCounter(), "acs": ACCounter(), "macs": MACCounter()}
    with torch.no_grad(), DispatchCounterMode(list(counters.values())):
        model(x)
    root = type(model).__name__
    rows: dict[str, dict[str, float]] = {}
    for key, counter in counters.items():
        for name, value in _exclusive(counter.get_counts(), root).items():
            rows.setdefault(name, {})[key] = value / batch
    return rows


def run_sj_rates(model: nn.Module, x: torch.Tensor) -> dict[str, float]:
    """Firing rates of SpikingJelly's neurons: the mean of each ``BaseNode``'s output, from a forward hook
    (what its tutorials' ``monitor.OutputMonitor(net, neuron.BaseNode, cal_firing_rate)`` records; the
    monitor module itself imports tensorboard, not installed here)."""
    from spikingjelly.activation_based import neuron

    model = copy.deepcopy(model)
    reset(model)
    names = {module: name for name, module in model.named_modules()}
    means: dict[str, list[float]] = {}

    def hook(module, _inputs, output):
        means.setdefault(names[module], []).append(output.float().mean().item())

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, neuron.BaseNode)]
    with torch.no_grad():
        model(x)
    for handle in handles:
        handle.remove()
    return {name: sum(v) / len(v) for name, v in means.items()}


def run_sinabs(model: nn.Module, merged: torch.Tensor) -> tuple[dict[str, float], dict[str, float]]:
    """sinabs' SNNAnalyzer: ({layer: synops per sample}, {layer: firing rate})."""
    import sinabs

    model = copy.deepcopy(model)
    reset(model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "SNNAnalyzer is deprecated"
        analyzer = sinabs.SNNAnalyzer(model)
    with torch.no_grad():
        model(merged)
    stats = analyzer.get_layer_statistics()
    synops = {name: float(v["synops"]) for name, v in stats["parameter"].items()}
    rates = {name: float(v["firing_rate"]) for name, v in stats["spiking"].items()}
    return synops, rates


# ------------------------------------------------------------------------------------------- the table


def _fmt(v: float | None, width: int = 13) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return f"{'-':>{width}}"
    if float(v).is_integer():
        return f"{v:{width},.0f}"
    return f"{v:{width},.2f}"


def _pct(v: float | None) -> str:
    return f"{'-':>8}" if v is None or math.isnan(v) else f"{100 * v:7.2f}%"


def reasons_for(kind: str, sp: dict, sj: dict, model: str, sinabs: float | None) -> list[str]:
    """The definitions behind this row's differences (``REASONS`` keys); "?" where none explains it."""
    d_mac = sp["macs"] - sj.get("macs", 0.0)
    d_ac = sp["acs"] - sj.get("synops", 0.0)
    sj_ac_extra = sj.get("acs", 0.0) - sj.get("synops", 0.0)
    why = []
    synaptic = kind in ("Conv2d", "Linear")
    if synaptic and (d_mac or d_ac) and sj.get("macs", 0.0) and not sp["macs"]:
        why.append("count")
    if kind == "BatchNorm2d" and (sj.get("macs") or sj.get("acs")):
        why.append("bn")
    if sp["density"] == sp["density"] and sj_ac_extra:  # a neuron row
        why.append("neuron")
    if kind in ("SumPool2d", "AvgPool2d") and sj_ac_extra:
        why.append("pool")
    if kind.startswith("MaxPool") and sp["other"] and not sj:
        why.append("maxpool")
    if kind.startswith("LI") and not kind.startswith("LIF") and sj_ac_extra:
        why.append("lint")
    if model == "norse" and synaptic and sp["other"]:
        why.append("bias")
    if model == "norse" and kind == "ConvNet" and sp["other"]:
        why.append("root")
    if synaptic and not why and (d_mac or d_ac):
        why.append("?")
    if sinabs is not None and synaptic and abs(sp["acs"] - sinabs) > 1e-6 * max(sinabs, 1.0) and not why:
        why.append("?")
    return why


def print_table(title: str, model: str, sp_rows: dict, sj_rows: dict, sj_rates: dict | None,
                sinabs_synops: dict | None = None, sinabs_rates: dict | None = None) -> list[str]:
    print(f"\n{title} (per sample; SJ = SpikingJelly; other = spikeprof's other ops, adds + mults)")
    head = (f"{'layer':16} {'kind':12} {'sp dense MACs':>13} {'sp MACs':>13} {'SJ MACs':>13} {'dMACs':>13} "
            f"{'sp ACs':>13} {'SJ SynOps':>13} {'dAC-SynOp':>13} {'SJ ACs':>13} {'dAC-SJ AC':>13}")
    if sinabs_synops is not None:
        head += f" {'sinabs synops':>13} {'dAC-sinabs':>13}"
    head += f" {'sp other':>13} {'sp rate':>8} {'SJ rate':>8}"
    if sinabs_rates is not None:
        head += f" {'sinabs':>8}"
    head += "  why"
    print(head)
    used: list[str] = []
    names = list(sp_rows) + [n for n in sj_rows if n not in sp_rows]
    totals = {k: 0.0 for k in ("dense", "macs", "sjmacs", "acs", "synops", "sjacs", "sinabs", "other")}
    for name in names:
        sp = sp_rows.get(name, {"kind": "(not in spikeprof)", "dense": 0.0, "macs": 0.0, "acs": 0.0,
                                "other": 0.0, "density": math.nan, "mean_count": math.nan})
        sj = sj_rows.get(name, {})
        if name not in sp_rows and not any(sj.values()):
            continue  # a scope of SpikingJelly's with nothing of its own (the root of a Sequential)
        sn = sinabs_synops.get(name) if sinabs_synops is not None else None
        why = reasons_for(sp["kind"], sp, sj, model, sn)
        line = (f"{name:16} {sp['kind']:12} {_fmt(sp['dense'])} {_fmt(sp['macs'])} {_fmt(sj.get('macs'))} "
                f"{_fmt(sp['macs'] - sj.get('macs', 0.0))} {_fmt(sp['acs'])} {_fmt(sj.get('synops'))} "
                f"{_fmt(sp['acs'] - sj.get('synops', 0.0))} {_fmt(sj.get('acs'))} "
                f"{_fmt(sp['acs'] - sj.get('acs', 0.0))}")
        if sinabs_synops is not None:
            line += f" {_fmt(sn)} {_fmt(None if sn is None else sp['acs'] - sn)}"
        rate = sp["mean_count"] if sp["mean_count"] == sp["mean_count"] else sp["density"]
        line += f" {_fmt(sp['other'])} {_pct(sp['density'])} {_pct((sj_rates or {}).get(name))}"
        if sinabs_rates is not None:
            line += f" {_pct(sinabs_rates.get(name))}"
            if sp["mean_count"] == sp["mean_count"]:
                why = [*why, "rate", f"(sp mean count {100 * rate:.2f}%)"]
        used += [w for w in why if w not in used]
        print(line + "  " + ", ".join(why))
        for key, value in (("dense", sp["dense"]), ("macs", sp["macs"]), ("sjmacs", sj.get("macs", 0.0)),
                           ("acs", sp["acs"]), ("synops", sj.get("synops", 0.0)),
                           ("sjacs", sj.get("acs", 0.0)), ("sinabs", sn or 0.0), ("other", sp["other"])):
            totals[key] += value
    line = (f"{'total':16} {'':12} {_fmt(totals['dense'])} {_fmt(totals['macs'])} {_fmt(totals['sjmacs'])} "
            f"{_fmt(totals['macs'] - totals['sjmacs'])} {_fmt(totals['acs'])} {_fmt(totals['synops'])} "
            f"{_fmt(totals['acs'] - totals['synops'])} {_fmt(totals['sjacs'])} "
            f"{_fmt(totals['acs'] - totals['sjacs'])}")
    if sinabs_synops is not None:
        line += f" {_fmt(totals['sinabs'])} {_fmt(totals['acs'] - totals['sinabs'])}"
    print(line + f" {_fmt(totals['other'])}")
    for key in used:
        if key.startswith("("):
            continue
        print(f"  {key}: {REASONS.get(key, 'a difference no listed definition explains')}")
    return used


# ------------------------------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=8, help="B, samples per batch")
    parser.add_argument("--sj-steps", type=int, default=4, help="T of the SJ CSNN (its tutorial: 4)")
    parser.add_argument("--sj-channels", type=int, default=128, help="channels (its tutorial: 128)")
    parser.add_argument("--sj-neuron", choices=("if", "lif"), default="if")
    parser.add_argument("--no-bn-calibration", action="store_true",
                        help="keep the BatchNorms' initial statistics (the untrained net barely fires)")
    parser.add_argument("--steps", type=int, default=10, help="T of the sinabs and norse nets")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    has_norse = require_frameworks()
    import sinabs
    import spikingjelly

    torch.set_num_threads(1)
    versions = f"spikingjelly {getattr(spikingjelly, '__version__', '2.0.0')}, sinabs {sinabs.__version__}"
    if has_norse:
        import norse

        versions += f", norse {getattr(norse, '__version__', '?')}"
    print(f"spikeprof {spikeprof.__version__}, torch {torch.__version__}, {versions}; batch {args.batch}, "
          f"seed {args.seed}")
    unexplained = 0

    # SpikingJelly multi-step CSNN
    torch.manual_seed(args.seed)
    net = sj_csnn(args.sj_channels, args.sj_neuron)
    x = sj_input(args.sj_steps, args.batch, args.seed)
    if args.no_bn_calibration:
        net.eval()
    else:
        calibrate_bn(net, x)
    result, sp_rows = run_spikeprof(net, x, "time-major")
    used = print_table(
        f"SpikingJelly CSNN ({args.sj_neuron.upper()}Node, {args.sj_channels} channels, T={args.sj_steps}, "
        f"input [T, B, 1, 28, 28] real, BN {'initial' if args.no_bn_calibration else 'calibrated'})",
        "spikingjelly", sp_rows, run_sj_counters(net, x, args.batch), run_sj_rates(net, x))
    unexplained += "?" in used
    print(f"  spikeprof: {result!r}")

    # sinabs squeeze CSNN
    torch.manual_seed(args.seed)
    net = sinabs_csnn(args.batch)
    spikes = spike_input(args.steps, args.batch, args.seed)  # [T, B, ...]
    batch_major = spikes.transpose(0, 1).contiguous()  # [B, T, ...]
    merged = batch_major.reshape(-1, *spikes.shape[2:])  # [B*T, ...]
    result, sp_rows = run_spikeprof(net, batch_major, "batch-major")
    synops, rates = run_sinabs(net, merged)
    sj_rows = run_sj_counters(net, merged, args.batch)
    used = print_table(f"sinabs squeeze CSNN (IAFSqueeze, MultiSpike, T={args.steps}, Bernoulli spikes "
                       "merged [B*T, 1, 28, 28])", "sinabs", sp_rows, sj_rows, None, synops, rates)
    unexplained += "?" in used
    print(f"  spikeprof: {result!r}")

    # norse ConvNet
    if has_norse:
        torch.manual_seed(args.seed)
        net = norse_convnet()
        result, sp_rows = run_spikeprof(net, spikes, "time-major")
        used = print_table(f"norse ConvNet (LIFCell, forward loops over T={args.steps}, Bernoulli spikes "
                           "[T, B, 1, 28, 28])", "norse", sp_rows, run_sj_counters(net, spikes, args.batch),
                           None)
        unexplained += "?" in used
        print(f"  spikeprof: {result!r}")
    else:
        print(f"\nnorse not installed: its net skipped ({INSTALL})")
    if unexplained:
        print("\nSome rows differ with no listed definition to explain it ('?'): see above.")
    return 0


if __name__ == "__main__":
    sys.exit(main())

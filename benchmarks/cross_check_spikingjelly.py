"""spikeprof's ``simple`` / ``lemaire`` / ``lemaire-exact`` next to SpikingJelly 2.0's estimators.

On the same models and the same inputs (rate encoders re-seeded, so both tools see the same spikes):
the shipped highway nets (``models/{ann,ssa,ttsa}-highway.pt``, a few real highway-env observations,
one decision per forward) and a tutorial-style snnTorch CSNN (conv-LIF-pool x2, linear-LIF, T steps
of a seeded rate-coded image; its ANN twin: the same layers with ReLU on the intensities, one step).
Prints pJ per decision, spikeprof / SpikingJelly, and each tool's SNN/ANN ratio; then, for
``lemaire``, a walk from SpikingJelly's view of the net to spikeprof's figure, one difference at a
time, each evaluated with spikeprof's counts and formulas (``lemaire.lemaire_model``).

Why they differ (the walk's first line, SpikingJelly's view evaluated with spikeprof's counts, equals
SpikingJelly's figure on every model here; each later line adds one difference):

* SpikingJelly's module hooks see only ``nn.Linear`` / ``nn.Conv*`` and its own ``IFNode`` /
  ``LIFNode``: they miss ``nn.MultiheadAttention`` (functional projections and products), the
  attention products of SSA / TTSA, and every spikeprof / snnTorch neuron, so on these nets it
  charges no membrane update, spike write, reset or leak per neuron-step; without a SpikingJelly
  neuron in the net it also writes every real-valued layer's output. spikeprof charges every neuron;
  ``lemaire-exact`` also the attention products (``lemaire`` keeps to the paper's conv / FC layers).
* SpikingJelly sizes a layer's membrane array by the whole call's outputs (T x B) unless the module
  is in its multi-step mode; spikeprof by one time step (the largest difference on the shipped SNNs,
  whose layers run T time-batched steps per call: a 5x larger array costs more per byte).
* Lemaire's fan-out approximation (both tools' ``lemaire``): per conv input event C_out/g x k^2
  weight and membrane accesses, whatever the stride (8-9x the exact fan-out on SSA / TTSA);
  ``lemaire-exact`` uses the exact fan-out.
* ``simple``: SpikingJelly counts a MAC / AC per aten op at dispatch (no rule for CPU fused attention:
  the ANN's attention products count 0; a ternary product is MACs; elementwise adds / subs, the
  neurons' own membrane ops, batch norm and sums are ACs / MACs too), reads weights only in hooked
  modules (not nn.MultiheadAttention's), a bias per output, and state only for its own neurons.
  spikeprof's ``simple`` counts synaptic MACs / ACs only, no bias, every neuron's state, and weight
  reads for every MAC / AC of a row that has parameters (the ANN's attention row: its products too).
spikingjelly is not a dependency of spikeprof (its declared dependencies pull a CUDA torch)::

    pip install --no-deps spikingjelly==2.0.0 loguru
    python benchmarks/cross_check_spikingjelly.py --observations 4
"""

from __future__ import annotations

import argparse
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import snntorch as snn
import torch
from torch import nn

import spikeprof
from spikeprof import checkpoint
from spikeprof.nets.encoding import seed_encoders
from spikeprof.profiler import profile
from spikeprof.profiler.energy import lemaire
from spikeprof.profiler.energy.estimators import estimate
from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.ranges import Range
from spikeprof.reporting.net_rules import MODULE_RULES
from spikeprof.sim.actions import IDLE

INSTALL = "pip install --no-deps spikingjelly==2.0.0 loguru"
ESTIMATORS = ("simple", "lemaire", "lemaire-exact")
SJ_NAME = {"simple": "simple", "lemaire": "lemaire", "lemaire-exact": "lemaire"}  # SJ has one Lemaire
ROOT = Path(__file__).resolve().parents[1]


def require_spikingjelly():
    try:
        from spikingjelly.activation_based.op_counter import analytical_energy, simple_energy
    except ImportError:
        print(f"spikingjelly is not installed (not a spikeprof dependency); install it with:\n  {INSTALL}")
        sys.exit(1)
    return analytical_energy, simple_energy


# ---------------------------------------------------------------------------------------------- models


class CSNN(nn.Module):
    """snnTorch tutorial 6's CSNN: conv(1->12, 5) - pool 2 - LIF - conv(12->64, 5) - pool 2 - LIF -
    linear(1024->10) - LIF, over T steps of an input ``[T, B, 1, 28, 28]`` (``spiking=False``: ReLU,
    one step of ``[B, 1, 28, 28]``: the ANN twin)."""

    def __init__(self, num_steps: int, spiking: bool = True, beta: float = 0.9):
        super().__init__()
        self.num_steps, self.spiking = num_steps, spiking
        self.conv1, self.conv2, self.fc = nn.Conv2d(1, 12, 5), nn.Conv2d(12, 64, 5), nn.Linear(64 * 4 * 4, 10)
        self.pool = nn.MaxPool2d(2)
        act = (lambda: snn.Leaky(beta=beta, init_hidden=True)) if spiking else nn.ReLU
        self.act1, self.act2, self.act3 = act(), act(), act()

    def step(self, x: torch.Tensor) -> torch.Tensor:
        x = self.act1(self.pool(self.conv1(x)))
        x = self.act2(self.pool(self.conv2(x)))
        return self.act3(self.fc(x.flatten(1)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.spiking:
            return self.step(x)
        for act in (self.act1, self.act2, self.act3):
            act.reset_mem()
        return torch.stack([self.step(x[t]) for t in range(x.shape[0])])


def csnn_models(num_steps: int, samples: int, seed: int) -> list[tuple[str, nn.Module, list, dict]]:
    """(name, model, inputs (one per decision), module rules) for the CSNN and its ANN twin."""
    gen = torch.Generator().manual_seed(seed)
    images = [torch.rand(1, 1, 28, 28, generator=gen) for _ in range(samples)]
    spikes = [(torch.rand(num_steps, *img.shape, generator=gen) < img).float() for img in images]
    torch.manual_seed(seed)
    snn_net = CSNN(num_steps).eval()
    ann_net = CSNN(num_steps, spiking=False).eval()
    ann_net.load_state_dict(snn_net.state_dict(), strict=False)  # the same synaptic weights
    return [("csnn-ann", ann_net, images, {}), (f"csnn-snn (T={num_steps})", snn_net, spikes, {})]


def highway_models(observations: int, seed: int) -> list[tuple[str, nn.Module, list, dict]]:
    """The shipped highway nets and ``observations`` real observations of one seeded episode (IDLE)."""
    models = []
    for variant in ("ann", "ssa", "ttsa"):
        model, info = checkpoint.load(ROOT / "models" / f"{variant}-highway.pt")
        models.append((f"{variant}-highway", model.eval(), info))
    first, info = models[0][1], models[0][2]
    env = spikeprof.make_env(info["scenario"], info["preset"], modalities=first.input_keys)
    obs, _ = env.reset(seed=seed)
    frames = []
    for _ in range(observations):
        frames.append({key: torch.as_tensor(value).unsqueeze(0) for key, value in obs.items()})
        obs, *_ = env.step(IDLE)
    env.close()
    return [(name, model, [{k: f[k] for k in model.input_keys} for f in frames], MODULE_RULES)
            for name, model, _ in models]


# ------------------------------------------------------------------------------------------- the tools


def run_spikeprof(model: nn.Module, inputs: list, rules: dict, seed: int):
    seed_encoders(model, seed)
    with torch.no_grad(), profile(model, module_rules=rules) as prof:
        for x in inputs:
            model(x)
    return prof.result()


def run_sj(profiler, model: nn.Module, inputs: list, seed: int):
    seed_encoders(model, seed)
    profiler.bind_model(model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "Lemaire formulas do not support ReLU / Leaky / ..."
        with profiler, torch.no_grad():
            for x in inputs:
                model(x)
    return profiler.get_report()


def sj_estimates(model: nn.Module, inputs: list, seed: int, analytical, simple) -> dict[str, float]:
    """SpikingJelly's totals per decision, pJ (non-strict: unsupported modules are warned and omitted)."""
    lem = run_sj(analytical.LemaireEnergyProfiler(config=analytical.LemaireEnergyConfig(strict=False)),
                 model, inputs, seed)
    sim = run_sj(simple.SimpleEnergyProfiler(), model, inputs, seed)
    n = len(inputs)
    return {"simple": sim.energy_total_pj / n, "lemaire": lem.total_pj / n,
            "lemaire_parts": {k: v / n for k, v in lem.breakdown_pj.items()},
            "simple_counts": {k: v / n for k, v in sim.counts.items()}}


def simple_counts(result, sj: dict) -> list[tuple[str, float, float]]:
    """(what, spikeprof, SpikingJelly) per decision: the counts behind the two ``simple`` figures."""
    est = estimate("simple", result).per(result.forwards)
    n, c = result.forwards, sj["simple_counts"]
    return [("MACs", result.total("macs") / n, c["mac"]), ("ACs", result.total("acs") / n, c["ac"]),
            ("weight bytes read", est.counts["weight_bytes"], c["weight_read_bytes"]),
            ("bias bytes read", 0.0, c["bias_read_bytes"]),
            ("neuron state bytes", est.counts["state_bytes"],
             c["neuron_state_read_bytes"] + c["neuron_state_write_bytes"])]


def fanout_factor(result) -> float:
    """Lemaire's weight reads per conv / linear event over the exact ones, whole net (event ops)."""
    approx = sum(layer.synapses.event_weights.lemaire_weight_uses for layer in result.layers)
    exact = sum(layer.synapses.event_weights.acs for layer in result.layers)
    return approx / exact if exact else float("nan")


# -------------------------------------------------------------------- the walk from SJ's view to ours


def _is_hooked(model: nn.Module, name: str) -> bool:
    """A row SpikingJelly's Lemaire hooks see: an nn.Linear / nn.Conv1-3d module."""
    try:
        module = model.get_submodule("" if name == "(root)" else name)
    except AttributeError:
        return False
    return isinstance(module, (nn.Linear, nn.Conv1d, nn.Conv2d, nn.Conv3d))


def _total(result, layers, ctx: Context, **kwargs) -> float:
    return sum(Range.sum(lemaire.lemaire_model(layer, ctx, **kwargs)[0].values()).central for layer in layers)


def walk(model: nn.Module, result) -> list[tuple[str, float]]:
    """``lemaire`` per decision, pJ, from SpikingJelly's view of the net to spikeprof's, cumulatively."""
    ctx = Context().derive(result)
    n = result.forwards
    hooked = [layer for layer in result.layers if _is_hooked(model, layer.name)]
    as_ann = replace(ctx, spiking=False)
    weights_rows = [layer for layer in result.layers if not layer.is_neuron]
    steps = [
        ("SJ's view: nn.Linear / nn.Conv rows, membranes per call, outputs written",
         _total(result, hooked, as_ann, exact=False, membranes_per_call=True)),
        ("+ membranes sized per time step", _total(result, hooked, as_ann, exact=False)),
        ("+ no dense output write in a spiking net", _total(result, hooked, ctx, exact=False)),
        ("+ functional projections (nn.MultiheadAttention)", _total(result, weights_rows, ctx, exact=False)),
        ("+ spiking neurons (= spikeprof lemaire)", _total(result, result.layers, ctx, exact=False)),
        ("+ exact fan-outs, attention products (= lemaire-exact)",
         _total(result, result.layers, ctx, exact=True)),
    ]
    return [(label, value / n) for label, value in steps]


# ------------------------------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--observations", type=int, default=4, help="highway observations (decisions)")
    parser.add_argument("--steps", type=int, default=25, help="T of the CSNN (snnTorch tutorial: 25)")
    parser.add_argument("--samples", type=int, default=4, help="CSNN inputs (decisions)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    analytical, simple = require_spikingjelly()
    import spikingjelly
    from loguru import logger

    logger.remove()  # SpikingJelly logs every counter summary
    print(f"spikeprof {spikeprof.__version__}, spikingjelly {getattr(spikingjelly, '__version__', '2.0.0')}, "
          f"torch {torch.__version__}; pJ per decision (one forward; CSNN: T steps)")
    groups = [highway_models(args.observations, args.seed), csnn_models(args.steps, args.samples, args.seed)]
    rows, walks = [], []
    for group in groups:
        ann: dict[str, tuple[float, float]] = {}
        for name, model, inputs, rules in group:
            result = run_spikeprof(model, inputs, rules, args.seed)
            ours = {key: estimate(key, result).per(result.forwards).total.central for key in ESTIMATORS}
            sj = sj_estimates(model, inputs, args.seed, analytical, simple)
            spiking = bool(result.neuron_layers)
            for key in ESTIMATORS:
                theirs = sj[SJ_NAME[key]]
                if not spiking:
                    ann[key] = (ours[key], theirs)
                base = ann.get(key) if spiking else None
                rows.append((name, key, ours[key], theirs, ours[key] / theirs,
                             ours[key] / base[0] if base else None, theirs / base[1] if base else None))
            walks.append((name, walk(model, result), sj["lemaire"], sj["lemaire_parts"],
                          simple_counts(result, sj), fanout_factor(result)))
    print(f"\n{'model':22} {'estimator':14} {'spikeprof':>14} {'SpikingJelly':>14} {'sp / SJ':>8} "
          f"{'SNN/ANN sp':>11} {'SNN/ANN SJ':>11}")
    for name, key, ours, theirs, r, snn_sp, snn_sj in rows:
        fmt = (lambda v: f"{v:11.2f}" if v is not None else f"{'-':>11}")  # noqa: E731
        print(f"{name:22} {key:14} {ours:14.4g} {theirs:14.4g} {r:8.3f} {fmt(snn_sp)} {fmt(snn_sj)}")
    print("\nlemaire, from SpikingJelly's view of each net to spikeprof's (pJ per decision, cumulative):")
    for name, steps, sj_total, parts, _, factor in walks:
        print(f"  {name}: SpikingJelly estimate_lemaire_energy {sj_total:.6g} "
              f"({', '.join(f'{k} {v:.4g}' for k, v in parts.items() if k != 'memory_pj')})")
        for label, value in steps:
            print(f"    {label:62} {value:14.6g}  ({value / sj_total:.3f} x SJ)")
        if factor == factor:  # not NaN: the net has spike-driven parameter ops
            print(f"    Lemaire's weight / membrane accesses per event over the exact fan-out: {factor:.2f}")
    print("\nsimple, the counts behind it (per decision: spikeprof | SpikingJelly):")
    for name, _, _, _, counts, _ in walks:
        print(f"  {name}: " + "; ".join(f"{what} {ours:.4g} | {theirs:.4g}" for what, ours, theirs in counts))
    return 0


if __name__ == "__main__":
    sys.exit(main())

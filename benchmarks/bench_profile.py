"""Profiler overhead on seeded greedy rollouts, and a side-by-side with NeuroBench's SynapticOperations.

For each variant: the same seeded episodes are played with and without the profiler (same
actions: checked), alternating, best of ``--repeats``; the overhead is reported in % of the
plain rollout time and per forward. Then the observations of those episodes are fed, with the
same encoder seed, to (a) spikeprof's profiler and (b) NeuroBench 2.3's SynapticOperations
(``pip install --no-deps neurobench==2.3.0``; skipped if absent), timing both and printing
their per-decision counts side by side.

Models are built untrained from a fixed seed (``torch.manual_seed(0)``) unless ``--checkpoints
DIR`` holds ``VARIANT.pt`` files. Timings are CPU time of this process (less sensitive than
wall time to other jobs on a shared machine), still noisy; ratios come from one run.
Rollout overhead = (profiled rollout - plain rollout) / plain rollout, whole CPU time of the
same seeded episodes: the profiled one includes the profiler's set-up, its folds and building the
result (``prof.result()``), not only the slower forwards. Also printed: the forward alone, and the
rest of the profiler's cost (set-up, folds, result) per decision; and the profiled forward with the
operand and spike counts in C (``profiler.nonzero``, the default) against the PyTorch path, side by
side on the same observations (their counts must be equal).

Then ``spikeprof profile``'s rollouts against ``spikeprof evaluate``'s as a user runs them
(``--cli-episodes``, default 20, torch's default threads), wall time: ``evaluate`` ("plain", and
"plain/2" with half the threads, as the overlapped rollout keeps), ``profile_rollouts`` counting
in this process ("in-process") and in the worker process ("overlapped", ``profile_worker``); the
overhead is against the faster of the two plain runs of the same repeat. Each overlapped run starts
its worker (~2 s of imports, beside the rollout), as a ``spikeprof profile`` of one checkpoint does.
``--cli-repeats`` paired repeats, their order rotated; the verdict on the 5 % target is the median
of the repeats' overheads, printed with a distribution-free 95 % interval of the median (order
statistics), beside the same statistic between the two plain runs (the machine's noise floor).

    python benchmarks/bench_profile.py --episodes 1 --repeats 2
"""

from __future__ import annotations

import argparse
import contextlib
import math
import time
from math import comb
from pathlib import Path
from statistics import median
from unittest import mock

import torch

import spikeprof
from spikeprof import checkpoint, nets
from spikeprof.nets.encoding import seed_encoders
from spikeprof.profiler import nonzero
from spikeprof.reporting import profile_worker
from spikeprof.reporting.net_rules import profile_net
from spikeprof.reporting.rollouts import profile_rollouts
from spikeprof.rl.rollout import greedy_policy, run_episodes

# CPU time of this process: far less sensitive than wall time to other jobs on a shared machine.
CLOCK = time.process_time


def build(variant: str, scenario: str, preset: str, checkpoints: Path | None):
    if checkpoints is not None and (checkpoints / f"{variant}.pt").is_file():
        model, info = checkpoint.load(checkpoints / f"{variant}.pt")
        return model, f"checkpoint {info['scenario']}/{info['preset']}"
    modalities = ("bev_stack",) if variant == "dqn-4frame" else ("bev", "lidar", "heading", "speed")
    space = spikeprof.make_env(scenario, preset, modalities=modalities).observation_space
    torch.manual_seed(0)
    return nets.build(variant, space).eval(), "untrained, seed 0"


class TimedPolicy:
    """Wraps a policy and adds up the CPU time of its calls (the forward, incl. any profiling)."""

    def __init__(self, policy):
        self.policy, self.input_keys, self.seconds = policy, policy.input_keys, 0.0

    def reset(self, seed):
        self.policy.reset(seed)

    def __call__(self, obs):
        start = CLOCK()
        action = self.policy(obs)
        self.seconds += CLOCK() - start
        return action


def timed_rollouts(model, scenario, preset, episodes, seed, profiled: bool, env):
    """(total s, policy s, episode stats) of the same seeded episodes, with or without the profiler."""
    policy = TimedPolicy(greedy_policy(model, seed=seed))
    start = CLOCK()
    if profiled:
        with profile_net(model) as prof:
            stats = run_episodes(policy, scenario, preset, episodes, seed, env=env)
        prof.result()  # the folds and the result are part of what profiling costs
    else:
        stats = run_episodes(policy, scenario, preset, episodes, seed, env=env)
    return CLOCK() - start, policy.seconds, stats


def cli_rollouts(model, scenario, preset, episodes, seed, mode: str, threads: int):
    """(wall s, CPU s of this process, episode stats) of ``spikeprof evaluate``'s rollouts ("plain", with
    ``threads`` torch threads; "plain/2": half of them, as the overlapped rollout keeps) or ``spikeprof
    profile``'s (``profile_rollouts``: "in-process" or "overlapped"), env creation included."""
    torch.set_num_threads(max(1, threads // 2) if mode == "plain/2" else threads)
    if mode == "overlapped":  # a cold start, as in a `spikeprof profile` of one checkpoint
        profile_worker.discard(profile_worker.shared_worker())
    wall, cpu = time.perf_counter(), CLOCK()
    if mode.startswith("plain"):
        policy = greedy_policy(model, seed=seed)
        stats = run_episodes(policy, scenario, preset, episodes, seed)
        policy.release()
    else:
        run = profile_rollouts(model, name="bench", scenario=scenario, preset=preset, episodes=episodes,
                               seed=seed, overlap=mode == "overlapped")
        stats = list(run.episodes)
    elapsed = time.perf_counter() - wall, CLOCK() - cpu
    torch.set_num_threads(threads)
    return *elapsed, stats


CLI_MODES = ("plain", "plain/2", "in-process", "overlapped")
OVERHEAD_TARGET = 5.0  # %, issue 12: profiler overhead on a rollout, every variant


def median_interval(values: list[float], level: float = 0.95) -> tuple[float, float, float, float]:
    """(median, low, high, coverage): the sample median and a distribution-free interval for the true
    median from order statistics, of coverage >= ``level`` (or, with too few values, the whole range
    and its lower coverage)."""
    xs, n = sorted(values), len(values)
    # The largest k with P(Binomial(n, 1/2) < k) <= (1 - level) / 2: [x_(k), x_(n-k+1)] covers the median.
    k, tail = 0, 0.0
    while k < n // 2 and tail + comb(n, k) / 2**n <= (1 - level) / 2:
        tail += comb(n, k) / 2**n
        k += 1
    if k == 0:  # too few values for ``level``: the range, covering with 1 - 2 / 2^n
        k, tail = 1, 1 / 2**n
    return median(xs), xs[k - 1], xs[n - k], 1 - 2 * tail


def cli_overhead(variants, args, threads: int) -> None:
    """Wall-time overhead of ``spikeprof profile``'s rollouts over ``evaluate``'s, both ways of counting.

    Paired repeats: each repeat runs the four modes back to back, its order rotated from one repeat to
    the next (a machine that slows down over minutes then weighs on every mode alike), and its overhead
    is against that repeat's faster plain run. The median of the repeats' overheads, with its 95 %
    interval, decides the target; "plain/2 vs plain" is the same statistic between two runs that do
    the same work, the noise floor of this machine."""
    print(
        f"\nspikeprof profile's rollouts (profile_rollouts) vs evaluate's, {args.cli_episodes} episodes, "
        f"torch's default {threads} thread(s) (plain/2: {max(1, threads // 2)}), wall time incl. env "
        f"creation and the worker's start; {args.cli_repeats} paired repeats in rotated order; median "
        "s per mode, then the overhead against each repeat's faster plain run: median [interval of "
        f"the median, coverage {100 * median_interval(list(range(args.cli_repeats)))[3]:.0f} %]:"
    )
    print(f"{'variant':10s} {'decisions':>9s} " + " ".join(f"{m + ' s':>11s}" for m in CLI_MODES)
          + f" {'plain/2 vs plain':>24s} {'in-process':>24s} {'overlapped':>24s} same-episodes")
    verdicts = []
    for variant in variants:
        model, _ = build(variant, args.scenario, args.preset, args.checkpoints)
        cli_rollouts(model, args.scenario, args.preset, 1, args.seed, "overlapped", threads)  # warm-up
        runs = {mode: [] for mode in CLI_MODES}
        where = (args.scenario, args.preset, args.cli_episodes, args.seed)
        for repeat in range(args.cli_repeats):
            shift = repeat % len(CLI_MODES)
            for mode in CLI_MODES[shift:] + CLI_MODES[:shift]:
                runs[mode].append(cli_rollouts(model, *where, mode, threads))
        plain = [min(a[0], b[0]) for a, b in zip(runs["plain"], runs["plain/2"], strict=True)]
        overheads = {
            "plain/2 vs plain": [100 * (b[0] - a[0]) / a[0] for a, b in zip(runs["plain"], runs["plain/2"],
                                                                             strict=True)],
            **{m: [100 * (r[0] - p) / p for r, p in zip(runs[m], plain, strict=True)] for m in CLI_MODES[2:]},
        }
        n = sum(ep.length for ep in runs["plain"][0][2])
        cells = " ".join(f"{median(r[0] for r in runs[m]):11.2f}" for m in CLI_MODES)
        stats = {name: median_interval(v) for name, v in overheads.items()}
        percents = " ".join(f"{mid:+7.1f}% [{lo:+6.1f}, {hi:+6.1f}]" for mid, lo, hi, _ in stats.values())
        same = "yes" if all(r[2] == runs["plain"][0][2] for m in CLI_MODES for r in runs[m]) else "NO"
        print(f"{variant:10s} {n:9d} {cells} {percents} {same}")
        mid, _, high, _ = stats["overlapped"]
        verdict = "met" if mid <= OVERHEAD_TARGET else "NOT met"
        if mid <= OVERHEAD_TARGET < high:
            verdict += f" (interval up to {high:+.1f} %)"
        verdicts.append(f"{variant} {verdict}")
    print(f"overlapped overhead target <= {OVERHEAD_TARGET:g} % (issue 12), median: {', '.join(verdicts)}")
    torch.set_num_threads(1)


def collect_observations(model, scenario, preset, seed, env, limit):
    policy = greedy_policy(model, seed=seed)
    observations = []

    def recording(obs):
        if len(observations) < limit:
            observations.append({k: torch.from_numpy(obs[k])[None] for k in policy.input_keys})
        return policy(obs)

    recording.input_keys = policy.input_keys
    run_episodes(recording, scenario, preset, 1, seed, env=env)
    return observations


def spikeprof_counts(model, observations, seed):
    seed_encoders(model, seed)
    start = CLOCK()
    with torch.no_grad(), profile_net(model) as prof:
        for obs in observations:
            model(obs)
        result = prof.result()
    elapsed = CLOCK() - start
    n = len(observations)
    return elapsed, {
        "dense": result.total("dense_macs") / n,
        "macs": result.total("macs") / n,
        "acs": result.total("acs") / n,
    }


def c_counts_side_by_side(model, observations, seed, repeats: int):
    """(plain, C counts, PyTorch counts) ms per forward, best of ``repeats``, and whether the two
    profiles are equal."""

    def forwards(profiled: bool):
        seed_encoders(model, seed)
        start = CLOCK()
        with torch.no_grad(), contextlib.ExitStack() as stack:
            prof = stack.enter_context(profile_net(model)) if profiled else None
            for obs in observations:
                model(obs)
        result = prof.result() if profiled else None
        return 1e3 * (CLOCK() - start) / len(observations), result

    best = {"plain": math.inf, "c": math.inf, "torch": math.inf}
    results = {}
    for _ in range(repeats):
        for mode in best:
            with contextlib.ExitStack() as stack:
                if mode == "torch":
                    stack.enter_context(mock.patch.object(nonzero, "count", lambda x, dims: None))
                    stack.enter_context(mock.patch.object(nonzero, "spike_counts", lambda s, steps: None))
                ms, results[mode] = forwards(mode != "plain")
            best[mode] = min(best[mode], ms)
    return best["plain"], best["c"], best["torch"], results["c"] == results["torch"]


def neurobench_counts(model, observations, seed):
    try:
        from neurobench.metrics.workload import SynapticOperations
        from neurobench.models import TorchModel
    except ImportError:
        return None
    seed_encoders(model, seed)
    start = CLOCK()
    wrapped = TorchModel(model)
    wrapped.register_hooks()
    metric = SynapticOperations()
    with torch.no_grad():
        for obs in observations:
            preds = wrapped(obs)
            metric(wrapped, preds, (torch.zeros(1), None))  # one sample per call
            wrapped.reset_hooks()
    counts = metric.compute()
    wrapped.cleanup_hooks()
    elapsed = CLOCK() - start
    return elapsed, {
        "dense": counts["Dense"],
        "macs": counts["Effective_MACs"],
        "acs": counts["Effective_ACs"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["ann", "ssa", "ttsa"], choices=nets.VARIANTS)
    parser.add_argument("--scenario", default="highway")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoints", type=Path, default=None)
    parser.add_argument(
        "--forwards", type=int, default=20, help="Observations for the NeuroBench comparison."
    )
    parser.add_argument("--cli-episodes", type=int, default=20,
                        help="Episodes of the profile-vs-evaluate table (profile's default: 20); 0: skip.")
    parser.add_argument("--cli-repeats", type=int, default=9,
                        help="Paired repeats of the profile-vs-evaluate table (9: a 96 %% median interval).")
    args = parser.parse_args()
    default_threads = torch.get_num_threads()
    torch.set_num_threads(1)  # steadier timings on a shared machine
    print(
        f"torch {torch.__version__}, 1 thread, {args.scenario}/{args.preset}, {args.episodes} episode(s), "
        f"best of {args.repeats}"
    )
    print(
        f"{'variant':10s} {'model':18s} {'decisions':>9s} {'plain ms':>8s} {'prof ms':>8s} {'fwd ms':>7s} "
        f"{'prof fwd':>8s} {'fold+':>6s} {'rollout overhead':>16s} same-actions"
    )
    comparisons, kernel_rows = [], []
    for variant in args.variants:
        model, origin = build(variant, args.scenario, args.preset, args.checkpoints)
        keys = tuple(model.input_keys)
        env = spikeprof.make_env(args.scenario, args.preset, modalities=keys)
        timed_rollouts(model, args.scenario, args.preset, 1, args.seed, True, env)  # warm-up (imports)
        total, fwd, stats = {False: [], True: []}, {False: [], True: []}, {}
        for _ in range(args.repeats):
            for flag in (False, True):
                total_s, policy_s, episode_stats = timed_rollouts(
                    model, args.scenario, args.preset, args.episodes, args.seed, flag, env
                )
                total[flag].append(total_s)
                fwd[flag].append(policy_s)
                stats[flag] = episode_stats
        n = sum(ep.length for ep in stats[False])
        # Best of the repeats (the least disturbed by other jobs), per decision, in ms.
        best = {flag: min(range(args.repeats), key=total[flag].__getitem__) for flag in (False, True)}
        plain_ms, prof_ms = (1e3 * total[flag][best[flag]] / n for flag in (False, True))
        plain_fwd, prof_fwd = (1e3 * fwd[flag][best[flag]] / n for flag in (False, True))
        # What the profiled run spent outside the policy and beyond the plain run's environment time.
        rest = (prof_ms - prof_fwd) - (plain_ms - plain_fwd)
        overhead = 100 * (prof_ms - plain_ms) / plain_ms
        same = "yes" if stats[False] == stats[True] else "NO"
        print(
            f"{variant:10s} {origin:18s} {n:9d} {plain_ms:8.2f} {prof_ms:8.2f} {plain_fwd:7.2f} "
            f"{prof_fwd:8.2f} {rest:6.2f} {overhead:15.1f}% {same}"
        )
        observations = collect_observations(model, args.scenario, args.preset, args.seed, env, args.forwards)
        ours = spikeprof_counts(model, observations, args.seed)
        kernel_rows.append(
            (variant, len(observations), *c_counts_side_by_side(model, observations, args.seed, args.repeats))
        )
        theirs = neurobench_counts(model, observations, args.seed)
        comparisons.append((variant, len(observations), ours, theirs))
        env.close()

    print("\nThe profiled forward on the first episode's observations (at most --forwards), the operand "
          "and spike counts in C\n(profiler.nonzero, the default) and in PyTorch, alternating, best of "
          "--repeats, ms per forward:")
    for variant, n, plain, c_ms, torch_ms, same in kernel_rows:
        print(f"{variant:6s} {n:3d} obs  plain {plain:6.2f}  profiled, C counts {c_ms:6.2f} "
              f"(+{c_ms - plain:.2f})  PyTorch counts {torch_ms:6.2f} (+{torch_ms - plain:.2f})  same: "
              f"{'yes' if same else 'NO'}")

    if args.cli_episodes > 0:
        cli_overhead(args.variants, args, default_threads)

    print("\nSame observations and encoder seed, per decision (dense MACs, effective MACs, ACs) and time:")
    for variant, n, (t_ours, ours), theirs in comparisons:
        print(
            f"{variant:6s} spikeprof  dense {ours['dense']:12.0f}  macs {ours['macs']:12.0f}  "
            f"acs {ours['acs']:12.0f}  {1e3 * t_ours / n:7.2f} ms/forward"
        )
        if theirs is None:
            print(f"{'':6s} neurobench not installed (pip install --no-deps neurobench==2.3.0)")
            continue
        t_nb, nb = theirs
        print(
            f"{'':6s} neurobench dense {nb['dense']:12.0f}  macs {nb['macs']:12.0f}  acs {nb['acs']:12.0f}  "
            f"{1e3 * t_nb / n:7.2f} ms/forward  (neurobench / spikeprof time: {t_nb / t_ours:.2f}x)"
        )
    print(
        "\nWhy counts differ: NeuroBench hooks only nn.Linear/Conv modules, so attention products "
        "(Q K^T, A V via @ or SDPA) and nn.MultiheadAttention's functional projections are not "
        "counted; it calls a layer's whole input AC or MAC (one graded value makes it MAC); its "
        "effective counts skip zero weights and zero inputs of MAC layers; and it ignores bias, "
        "norms and membrane updates. spikeprof counts every aten product per operand (ternary "
        "and scaled spikes as ACs) and keeps other arithmetic in separate columns."
    )


if __name__ == "__main__":
    main()

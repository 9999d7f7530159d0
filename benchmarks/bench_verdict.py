"""Time the energy verdict of a report (deployment scenarios with shared-constant ranges, the
sensitivity tornado) on the shipped highway ANN and TTSA, profiled over one greedy episode.

    python benchmarks/bench_verdict.py [--repeats 3]

Prints the seconds of each part (best of the repeats), measured in this one run.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    import torch

    from spikeprof.profiler.energy import resolve_table
    from spikeprof.profiler.energy.scenarios import SCENARIOS
    from spikeprof.reporting.energy_breakeven import analyse
    from spikeprof.reporting.energy_models import energy_report, parse_specs
    from spikeprof.reporting.energy_sensitivity import sensitivity
    from spikeprof.reporting.energy_verdict import verdict_rows
    from spikeprof.reporting.rollouts import profile_rollouts
    from spikeprof.rl import checkpoint

    torch.set_num_threads(1)
    runs = []
    for name in ("ann-highway", "ttsa-highway"):
        model, info = checkpoint.load(f"models/{name}.pt")
        runs.append(profile_rollouts(model, name=name, scenario=info["scenario"], preset=info["preset"],
                                     episodes=1, seed=0, meta=info["meta"], overlap=False))
    report = energy_report(runs, parse_specs(None), resolve_table(None))
    scenarios = tuple(SCENARIOS.values())
    parts = {
        "breakeven (analyse)": lambda: analyse(report),
        "verdict rows (11+ scenarios)": lambda: verdict_rows(report, analyse(report).rows, scenarios),
        "sensitivity (tornado)": lambda: sensitivity(runs, report.reference, scenarios[0]),
    }
    for label, work in parts.items():
        best = min(_timed(work) for _ in range(args.repeats))
        print(f"{label:32s} {best:8.3f} s")


def _timed(work) -> float:
    start = time.perf_counter()
    work()
    return time.perf_counter() - start


if __name__ == "__main__":
    main()

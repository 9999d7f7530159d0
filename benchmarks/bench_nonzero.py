"""The profiler's C reads of one operand (``spikeprof.profiler.nonzero``), in microseconds per call.

Prints, for a float32 [64, 4096] operand of spikes, of real values and of small integers: the spike
test and non-zero counts (``count``, in total and per column), the same with the count test
(``count_flagged(..., integers=True)``: a second read only for operands that are not spikes), and a
neuron call's spikes per step (``spike_counts``, 4 steps). Medians of ``--repeats`` timed batches.

    python benchmarks/bench_nonzero.py [--repeats 7] [--calls 400]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from spikeprof.profiler import nonzero


def _us(fn, calls: int, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - start) / calls * 1e6)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calls", type=int, default=400)
    args = parser.parse_args()
    torch.manual_seed(0)
    operands = {
        "spikes": (torch.rand(64, 4096) < 0.2).float(),
        "real": torch.randn(64, 4096),
        "counts": torch.randint(0, 4, (64, 4096)).float(),
    }
    print(f"torch {torch.__version__}, 1 thread; us per call, median of {args.repeats} x {args.calls}")
    print(f"{'operand':8} {'count':>8} {'count dim1':>11} {'+integers':>10} {'spike_counts':>13}")
    torch.set_num_threads(1)
    for name, x in operands.items():
        cells = [
            _us(lambda x=x: nonzero.count(x, None), args.calls, args.repeats),
            _us(lambda x=x: nonzero.count(x, (1,)), args.calls, args.repeats),
            _us(lambda x=x: nonzero.count_flagged(x, None, integers=True), args.calls, args.repeats),
            _us(lambda x=x: nonzero.spike_counts(x.view(4, 16, 4096), 4), args.calls, args.repeats),
        ]
        print(f"{name:8} " + " ".join(f"{c:>{w}.1f}" for c, w in zip(cells, (8, 11, 10, 13), strict=True)))


if __name__ == "__main__":
    main()

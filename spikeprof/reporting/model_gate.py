"""A sparsity and energy gate for your own model, in your own test suite.

Three lines in a pytest test::

    from spikeprof import profile_model
    from spikeprof.testing import assert_within_baseline

    def test_my_snn_stays_sparse():
        torch.manual_seed(0)  # the seed `check --write-baseline` builds with
        assert_within_baseline(profile_model(build(), torch.load("x.pt")), "tests/my_snn.baseline.json")

Write (or refresh) the baseline once with ``write_baseline(result, path)``, or with
``spikeprof check --model mynet.py:build --inputs x.pt --baseline B.json --write-baseline``:
both write the same file. The gate watches what ``spikeprof check`` watches (per sample): the
global and per-layer spike densities, the layerwise energy of every layer, the model's energy
under each recorded estimator and the unclassified ops; a value passes when ``|now - baseline| <=
rtol * |baseline|`` (per-layer values: ``layer_rtol``, default ``rtol``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import ProfileResult

__all__ = ["assert_within_baseline", "write_baseline"]


def _runs(result: ProfileResult, name: str | None):
    from spikeprof.reporting.user_models import model_run

    if not isinstance(result, ProfileResult):
        raise SpikeprofError(
            f"expected a ProfileResult (spikeprof.profile_model), got {type(result).__name__}"
        )
    return [model_run(name or result.model, None, result)]


def _check_finite(result: ProfileResult) -> None:
    if result.nonfinite_layers:
        raise SpikeprofError("refusing to write a baseline: the parameters of "
                             f"{', '.join(result.nonfinite_layers)} hold NaN or infinite values")
    bad = [lay.name for lay in result.neuron_layers if lay.neuron_outputs and math.isnan(lay.density)]
    if bad:
        raise SpikeprofError(f"refusing to write a baseline: densities of {', '.join(bad)} are NaN")


def write_baseline(
    result: ProfileResult,
    path: str | os.PathLike,
    *,
    name: str | None = None,
    energy_models: Sequence[str] | None = None,
    energy_table: str | None = None,
) -> Path:
    """Write the baseline of ``result`` (from ``profile_model``) to ``path``, atomically; returns the path.

    ``name``: the model's key in the file (default: the model's class name). ``energy_models``:
    estimator specs as ``spikeprof energy-models`` lists them (default: ``spikeprof profile``'s).
    ``energy_table``: fp32 | fp16 | int32 | int8 | FILE.json (default fp32).
    """
    from spikeprof.profiler.energy import resolve_table
    from spikeprof.reporting import baseline
    from spikeprof.reporting.energy_models import parse_specs

    path = Path(path)
    if not path.expanduser().resolve().parent.is_dir():
        raise SpikeprofError(f"baseline folder does not exist: {path.expanduser().resolve().parent}")
    _check_finite(result)
    runs = _runs(result, name)
    baseline.write_baseline(path, runs, resolve_table(energy_table), seed=None, episodes=None, env=None,
                            energy_models=parse_specs(list(energy_models or [])), subject="models")
    return path


def assert_within_baseline(
    result: ProfileResult,
    path: str | os.PathLike,
    rtol: float = 0.05,
    layer_rtol: float | None = None,
    *,
    name: str | None = None,
) -> None:
    """Raise ``AssertionError`` naming every watched value of ``result`` that moved beyond the tolerance
    from the baseline at ``path`` (old value, new value, relative change); a missing or corrupt
    baseline, or a layer or model absent on either side, is a ``SpikeprofError``."""
    from spikeprof.reporting import baseline

    base = baseline.read_baseline(Path(path))
    if result.nonfinite_layers:
        raise AssertionError(f"the parameters of {', '.join(result.nonfinite_layers)} hold NaN or infinite "
                             "values: the gate fails")
    runs = _runs(result, name)
    if runs[0].name not in base.models and len(base.models) == 1 and name is None:
        runs = _runs(result, next(iter(base.models)))
    changes = baseline.compare(base, runs, rtol, layer_rtol)
    if changes:
        raise AssertionError(baseline.format_changes(changes, rtol, layer_rtol))

"""spikeprof: neuromorphic energy and sparsity profiling for spiking and conventional RL agents."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from spikeprof.profiler import profile as profile
    from spikeprof.profiler import profile_model as profile_model
    from spikeprof.sim.envs import make_env as make_env

_PROFILER = ("profile", "profile_model")


def __getattr__(name: str) -> Any:
    # Lazy so that `spikeprof --help` and light imports do not pay for torch/highway-env.
    if name == "make_env":
        from spikeprof.sim.envs import make_env

        return make_env
    if name in _PROFILER:
        import spikeprof.profiler

        return getattr(spikeprof.profiler, name)
    raise AttributeError(f"module 'spikeprof' has no attribute {name!r}")

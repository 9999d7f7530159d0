"""The `spikeprof` command-line app (Typer).

Each command group lives in its own module that exposes ``register(app)``; heavy imports
(torch, highway-env) happen inside the commands so that ``spikeprof --help`` is instant.
"""

from __future__ import annotations

import os

import typer

from spikeprof.cli import curves, energy, obs, profile, sweep, train

app = typer.Typer(
    name="spikeprof",
    help="Neuromorphic energy and sparsity profiler for spiking and conventional RL agents.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)



@app.callback()
def _root() -> None:
    """Neuromorphic energy and sparsity profiler for spiking and conventional RL agents."""


@app.command()
def version() -> None:
    """Print the versions of spikeprof and of the packages that define its numbers."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as pkg_version

    for name in ("spikeprof", "torch", "snntorch", "highway-env", "gymnasium", "numpy"):
        try:
            typer.echo(f"{name} {pkg_version(name)}")
        except PackageNotFoundError:
            typer.echo(f"{name} (not installed)")


for _module in (obs, train, profile, curves, energy, sweep):
    _module.register(app)


def main() -> None:
    """Console-script entry point."""
    # Transparent huge pages for torch's CPU allocator: ~2x faster large allocations (spiking
    # nets allocate big per-step maps); no effect on results. Must be set before torch loads.
    os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")
    app()

"""The `spikeprof` command-line app (Typer).

Each command group lives in its own module that exposes ``register(app)``; heavy imports
(torch, highway-env) happen inside the commands so that ``spikeprof --help`` is instant.
"""

from __future__ import annotations

import os
import re
import sys
from typing import Any

import typer
from typer.core import TyperGroup

from spikeprof.cli import curves, energy, obs, profile, sweep, train
from spikeprof.cli._common import EXIT_BAD_INPUT
from spikeprof.cli.options import plain_param, tidy_help

#: Help texts of options defined where this pass does not reach (``cli/profile.py``), replacing theirs
#: (move each into its module when that is next edited, and drop it here).
HELP_AMENDMENTS: dict = {}  # (command, option): help text replacing the option's own, if ever needed


def usage_line(exc: typer.TyperException) -> str:
    """A usage error (unknown command or option, a bad value) as one line:
    ``Error: no such option: --foo (see spikeprof profile --help)``."""
    message = " ".join(exc.format_message().split()).rstrip(".")
    message = message[:1].lower() + message[1:]
    message = re.sub(r" \(Possible options: ([^()]*)\)$", r"; possible options: \1", message)
    ctx = getattr(exc, "ctx", None)
    if ctx is not None:
        message += f" (see {ctx.command_path} --help)"
    return f"Error: {message}"


class CompactGroup(TyperGroup):
    """The root group: Typer's handling, but a usage error is one line on stderr (exit 2), not the
    usage text and a boxed panel. Applies to the console script and to ``CliRunner`` alike. Every
    command's help in one style (``options.tidy_help``: no type placeholders, defaults as ``(default:
    X)`` in the text)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        tidy_help(self, HELP_AMENDMENTS)

    def get_help_option(self, ctx: Any) -> Any:
        return plain_param(super().get_help_option(ctx))

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            code = super().main(*args, standalone_mode=False, **kwargs)
        except typer.TyperException as exc:  # Typer's (vendored click's) usage errors
            if type(exc).__name__ == "NoArgsIsHelpError":  # no arguments: the help was printed
                sys.exit(EXIT_BAD_INPUT)
            typer.echo(usage_line(exc), err=True)
            sys.exit(exc.exit_code)
        except typer.Abort:
            typer.echo("Aborted!", err=True)
            sys.exit(1)
        # Not standalone, Typer returns the command's value or an Exit's code (commands return None).
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    name="spikeprof",
    cls=CompactGroup,
    help="Spikes, synaptic operations and energy of spiking and conventional PyTorch models (yours, "
         "from any framework, and the paper's RL agents), reported and gated.",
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
    # Transparent huge pages for torch's CPU allocator: faster large allocations (spiking
    # nets allocate big per-step maps); no effect on results. Must be set before torch loads.
    os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")
    app(prog_name="spikeprof")  # the name error lines give, however the script was started

"""Typer options made from a dataclass: one ``--field-name`` per field, so a new field is a new option.

:func:`dataclass_options` decorates a command whose last parameter is ``**values``: the command
Typer sees has, in its place, one keyword parameter per field of the dataclass, with default None
("not given"), the field's ``metadata["help"]`` and, in the help, each preset's value. The command
receives them in ``values`` under the field names.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import typer


def option_name(field_name: str) -> str:
    """``--field-name`` for ``field_name``."""
    return "--" + field_name.replace("_", "-")


def _flag_decls(name: str) -> str:
    return f"{name}/--no-{name[2:]}"


def _preset_help(values: Mapping[str, Any], is_flag: bool, name: str) -> str:
    def show(value: Any) -> str:
        if is_flag:
            return name if value else f"--no-{name[2:]}"
        return f"{value:g}" if isinstance(value, float) else str(value)

    shown = {preset: show(value) for preset, value in values.items()}
    if len(set(shown.values())) == 1:
        return f"(default: {next(iter(shown.values()))})"
    return "(default: " + ", ".join(f"{preset} {text}" for preset, text in shown.items()) + ")"


def dataclass_options(config_cls: type, presets: Mapping[str, Any],
                      aliases: Mapping[str, Sequence[str]] | None = None) -> Callable[[Callable], Callable]:
    """Decorator: replace the command's ``**values`` by one Typer option per field of ``config_cls``.

    ``presets`` maps a preset name to an instance of ``config_cls``; the help of each option ends
    with the value of every preset. ``aliases`` gives extra option names of a field (for a bool
    field, ``"--name/--no-name"`` pairs). Bool fields become ``--name/--no-name`` flags.
    """
    aliases = aliases or {}
    hints = typing.get_type_hints(config_cls)
    unknown = sorted(set(aliases) - {f.name for f in dataclasses.fields(config_cls)})
    if unknown:
        raise ValueError(f"aliases for fields {config_cls.__name__} does not have: {unknown}")

    def decorate(command: Callable) -> Callable:
        signature = inspect.signature(command)
        params = list(signature.parameters.values())
        if not params or params[-1].kind is not inspect.Parameter.VAR_KEYWORD:
            raise TypeError(f"{command.__name__} must end with **values to take the {config_cls.__name__} "
                            "options")
        fixed = params[:-1]
        taken = {p.name for p in fixed}
        options = []
        for f in dataclasses.fields(config_cls):
            if f.name in taken:
                raise TypeError(f"{command.__name__} already has a parameter {f.name!r}")
            tp = hints[f.name]
            name = option_name(f.name)
            is_flag = tp is bool
            decls = [_flag_decls(name) if is_flag else name, *aliases.get(f.name, ())]
            help_text = f"{f.metadata.get('help', f.name)} " + _preset_help(
                {preset: getattr(cfg, f.name) for preset, cfg in presets.items()}, is_flag, name)
            default = typer.Option(None, *decls, help=help_text, show_default=False)
            options.append(inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=default,
                                             annotation=tp | None))
        field_names = [p.name for p in options]

        @functools.wraps(command)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            values = {name: kwargs.pop(name, None) for name in field_names}
            return command(*args, **kwargs, **values)

        # Real types, not the strings of ``from __future__ import annotations``: Typer reads both.
        hints_of_command = typing.get_type_hints(command)
        fixed = [p.replace(annotation=hints_of_command.get(p.name, Any)) for p in fixed]
        wrapper.__signature__ = signature.replace(parameters=[*fixed, *options],
                                                  return_annotation=hints_of_command.get("return"))
        wrapper.__annotations__ = {p.name: p.annotation for p in (*fixed, *options)}
        wrapper.__annotations__["return"] = hints_of_command.get("return")
        return wrapper

    return decorate

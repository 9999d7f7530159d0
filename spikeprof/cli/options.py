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
import re
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import typer
from typer.core import TyperArgument, TyperCommand, TyperOption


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


# -- one help style for every command ---------------------------------------------------------------

#: ``... Default: X.`` at the end of a help text (the sentence style): rewritten as ``(default: X)``.
_SENTENCE_DEFAULT = re.compile(r"\s*Default: (?P<what>[^.]+(?:\.\d[^.]*)*)\.?$")


class PlainOption(TyperOption):
    """An option whose help shows no type placeholder (``<int>``, ``<list[str]>``, ``<bool>``): the help
    text says what the option takes."""

    def display_type_rich(self, ctx: Any) -> str:
        return ""


class PlainArgument(TyperArgument):
    """An argument whose help shows no type placeholder (see :class:`PlainOption`)."""

    def display_type_rich(self, ctx: Any) -> str:
        return ""


class PlainCommand(TyperCommand):
    """A command whose ``--help`` option shows no ``<bool>`` either (Typer makes it on first use)."""

    def get_help_option(self, ctx: Any) -> Any:
        return plain_param(super().get_help_option(ctx))


def plain_param(param: Any) -> Any:
    """``param`` (a Typer option or argument, or None) without its help's type placeholder."""
    if type(param) is TyperOption:
        param.__class__ = PlainOption
    elif type(param) is TyperArgument:
        param.__class__ = PlainArgument
    return param


def _shown_default(param: Any) -> str | None:
    """The default to state in the help text; None: nothing worth stating (no value, off, empty)."""
    value = param.default
    if value is None or callable(value) or getattr(param, "is_flag", False) and not value:
        return None
    if isinstance(value, (list, tuple)):
        return ", ".join(str(v) for v in value) or None
    if isinstance(value, bool):
        return param.opts[0] if value else (param.secondary_opts or [None])[0]
    return f"{value:g}" if isinstance(value, float) else str(value)


def one_line_paragraphs(text: str) -> str:
    """``text`` with each paragraph's line breaks made spaces (Typer's rich mode keeps single breaks)."""
    return "\n\n".join(" ".join(p.split()) for p in inspect.cleandoc(text).split("\n\n"))


def tidy_help(command: Any, amendments: Mapping[tuple[str, str], str] | None = None) -> None:
    """Give ``command`` (and, for a group, every command in it) one help style: no type placeholders,
    each paragraph one line (rich wraps it to the terminal), and every default stated once, in the
    text, as ``(default: X)`` (Typer's ``[default: X]`` column turned off; ``Default: X.`` sentences
    rewritten). ``amendments``: {(command name, option name): help} replacing an option's help."""
    amendments = amendments or {}
    for sub in getattr(command, "commands", {}).values():
        tidy_help(sub, amendments)
    if type(command) is TyperCommand:
        command.__class__ = PlainCommand
    if command.help:
        command.help = one_line_paragraphs(command.help)
    for param in command.params:
        plain_param(param)
        if not isinstance(param, (TyperOption, TyperArgument)):
            continue
        name = param.opts[0] if param.opts else param.name
        text = amendments.get((command.name, name), param.help or "")
        text = _SENTENCE_DEFAULT.sub(lambda m: f" (default: {m['what']})", text)
        shown = _shown_default(param) if param.show_default is True else None
        if shown is not None and "default" not in text.lower():
            text = f"{text} (default: {shown})".strip()
        param.help, param.show_default = text, False

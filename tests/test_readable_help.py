"""Help that reads cleanly (issue 24): no type placeholders, one default style, every command."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from spikeprof.cli import app

runner = CliRunner()
COMMANDS = ["version", "show-obs", "train", "evaluate", "profile", "check", "curves", "energy-models",
            "sweep", "aggregate"]


def help_of(*command: str) -> str:
    result = runner.invoke(app, [*command, "--help"], env={"COLUMNS": "100"}, terminal_width=100)
    assert result.exit_code == 0, result.output
    return result.output


def flat(text: str) -> str:
    """The help's words on one line (the panels' borders and line breaks gone)."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


@pytest.mark.parametrize("command", [[], *([c] for c in COMMANDS)], ids=lambda c: " ".join(c) or "root")
def test_no_type_placeholders_and_one_default_style(command):
    text = help_of(*command)
    for placeholder in ("<list[", "<bool>", "<str>", "<int>", "<float>", "<path>"):
        assert placeholder not in text, placeholder
    assert not re.search(r"<[a-z]+(\[[A-Za-z]+\])?>", text)
    assert "[default:" not in text  # Typer's column style: every default is stated in the text
    assert "…" not in text  # no option name cut off
    assert max(len(line) for line in text.splitlines()) <= 100


def test_defaults_are_stated_in_the_text_once():
    profile = flat(help_of("profile"))
    for default in ("(default: 20)", "(default: 0)", "(default: cpu)", "(default: time-major)",
                    "(default: overlap on the CPU with 2+ cores)"):
        assert default in profile, default
    assert "Default:" not in profile
    assert "(default: obs.png)" in flat(help_of("show-obs"))
    assert "(default: 0.05)" in flat(help_of("check"))


def test_format_says_what_each_choice_adds():
    text = flat(help_of("profile"))
    assert "json adds layers.json and timesteps.json" in text and "md: report.md" in text


def test_a_command_docstring_is_not_broken_mid_sentence():
    text = help_of()
    assert "inputs: layers.csv, timesteps.csv" in flat(text)
    profile_line = next(line for line in text.splitlines() if "layers.csv," in line)
    assert not profile_line.rstrip(" │").endswith("layers.csv,")  # the line goes on to the panel's edge


def test_usage_errors_still_name_the_option():
    result = runner.invoke(app, ["profile", "x.pt", "--episodes", "abc"])
    assert result.exit_code == 2 and "--episodes" in result.output

"""The one error type that user-facing code raises for bad input."""

from __future__ import annotations


class SpikeprofError(ValueError):
    """Bad input from a user (unknown choice, bad size, unreadable file, ...).

    The message is a single line that says what is wrong and, where there is a closed
    set of valid values, names them. The CLI prints it as ``Error: <message>`` and exits
    with code 2; the Python API lets it propagate (it is a ``ValueError``).
    """


def check_choice(kind: str, value: str, choices: list[str] | tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise a one-line SpikeprofError."""
    if value not in choices:
        raise SpikeprofError(f"unknown {kind} {value!r}; valid choices: {', '.join(choices)}")
    return value


def check_positive(name: str, value: int | float) -> int | float:
    """Return ``value`` if it is > 0, else raise a one-line SpikeprofError."""
    if not value > 0:
        raise SpikeprofError(f"{name} must be positive, got {value}")
    return value


def check_seed(seed: object, name: str = "seed") -> int:
    """Return ``seed`` if it is a non-negative integer, else raise a one-line SpikeprofError."""
    import numbers

    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise SpikeprofError(f"{name} must be a non-negative integer, got {seed!r}")
    return int(seed)

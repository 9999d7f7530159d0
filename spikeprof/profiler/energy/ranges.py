"""``Range(low, central, high)``: a non-negative quantity (pJ, or any unit) with its bounds.

Arithmetic is interval arithmetic on **independent** constants: the low of a sum is the sum of
the lows, the high of a product the product of the highs, the low of a ratio ``a / b`` is
``a.low / b.high``. Every constant is assumed free to sit anywhere in its own range, whatever the
others do, so the result is a conservative bound (the worst and best cases together), not a
confidence interval: no distribution is assumed and the bound is not a probability. The central
value is carried through the same operations on the central values.

Only non-negative quantities are allowed (energies, counts, ratios of energies): with them every
operation here is monotone, which is what makes the endpoint rules above exact bounds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from spikeprof.errors import SpikeprofError


def non_negative(value: object, what: str) -> float:
    """``value`` as a float if it is a finite non-negative real number (not a bool), else a SpikeprofError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpikeprofError(f"{what} must be a number, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise SpikeprofError(f"{what} must be a finite non-negative number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Range:
    """``low <= central <= high``, all finite and >= 0 (unit: the caller's, e.g. pJ per op)."""

    low: float
    central: float
    high: float

    def __post_init__(self) -> None:
        for field in ("low", "central", "high"):
            object.__setattr__(self, field, non_negative(getattr(self, field), f"range {field}"))
        if not self.low <= self.central <= self.high:
            raise SpikeprofError(
                f"range must satisfy low <= central <= high, got {self.low}, {self.central}, {self.high}"
            )

    @classmethod
    def exact(cls, value: float) -> Range:
        """A point: ``low = central = high = value`` (a single published figure, no spread)."""
        return cls(value, value, value)

    def __str__(self) -> str:
        """``central [low, high]`` with 4 significant digits (a point: just the value)."""
        if self.is_exact:
            return f"{self.central:.4g}"
        return f"{self.central:.4g} [{self.low:.4g}, {self.high:.4g}]"

    @property
    def is_exact(self) -> bool:
        """True when the range is a single point."""
        return self.low == self.high

    def __add__(self, other: Range | float) -> Range:
        other = _as_range(other)
        return _unchecked(self.low + other.low, self.central + other.central, self.high + other.high)

    def __radd__(self, other: Range | float) -> Range:  # sum() starts from 0
        return self + other

    def __mul__(self, other: Range | float) -> Range:
        """Times a non-negative count or another (non-negative) Range: endpoint by endpoint."""
        other = _as_range(other)
        return _unchecked(self.low * other.low, self.central * other.central, self.high * other.high)

    __rmul__ = __mul__

    def ratio(self, other: Range) -> Range:
        """``self / other``: low = self.low / other.high, high = self.high / other.low."""
        if not isinstance(other, Range):
            raise SpikeprofError(f"ratio needs a Range denominator, got {other!r}")
        if other.low == 0:
            raise SpikeprofError("ratio of ranges is unbounded: the denominator's low is 0")
        return _unchecked(self.low / other.high, self.central / other.central, self.high / other.low)

    __truediv__ = ratio

    @staticmethod
    def sum(ranges: Iterable[Range | float]) -> Range:
        """The sum of ranges (and non-negative numbers); an empty sum is ``exact(0)``."""
        total = _ZERO
        for item in ranges:
            total = total + item
        return total


def _unchecked(low: float, central: float, high: float) -> Range:
    """A Range from the arithmetic of valid ones, without ``__post_init__``'s checks: sums, products and
    quotients of finite non-negative floats stay non-negative, and IEEE rounding is monotone, so
    ``low <= central <= high`` carries over (this is the hot path of every estimate)."""
    made = object.__new__(Range)
    object.__setattr__(made, "low", low)
    object.__setattr__(made, "central", central)
    object.__setattr__(made, "high", high)
    return made


_ZERO = Range.exact(0.0)


def _as_range(value: Range | float) -> Range:
    """A Range as is; a non-negative number (checked) as an exact Range."""
    if isinstance(value, Range):
        return value
    number = non_negative(value, "count")
    return _unchecked(number, number, number)


def as_range(value: object, what: str) -> Range:
    """A Range from a number (exact) or a mapping ``{"low", "central", "high"}`` (e.g. parsed JSON).

    A missing or unknown key, a non-number or a negative value is a one-line SpikeprofError naming ``what``.
    """
    if isinstance(value, Range):
        return value
    if isinstance(value, dict):
        keys = ("low", "central", "high")
        unknown = sorted(set(value) - set(keys))
        missing = [key for key in keys if key not in value]
        if unknown or missing:
            problem = f"unknown keys {', '.join(unknown)}" if unknown else f"lacks {', '.join(missing)}"
            shape = 'a number or {"low": .., "central": .., "high": ..}'
            raise SpikeprofError(f"{what} {problem}; a range is {shape}")
        parts = [non_negative(value[key], f"{what}.{key}") for key in keys]
        try:
            return Range(*parts)
        except SpikeprofError as exc:
            raise SpikeprofError(f"{what}: {exc}") from None
    return Range.exact(non_negative(value, what))

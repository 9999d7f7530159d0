"""How the exact speed-ups replace pieces of highway-env: installed once, undone together, never with
``SPIKEPROF_FAST_SIM=0``.

Each speed-up module (``neighbours``, ``scalar_clip``, ``closest_lane``, ``lane_drawing``) holds one
:class:`Patch`: the attributes it replaces (on a highway-env class or module) and their originals,
which its own code calls where it leaves a case to highway-env.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from typing import Any

__all__ = ["Patch", "enabled"]

Replacements = Callable[[], Iterable[tuple[Any, str, Any]]]
"""Returns ``(owner, attribute name, replacement)`` triples; called on install, so highway-env is
imported only then."""


def enabled() -> bool:
    """False when ``SPIKEPROF_FAST_SIM=0`` asks for highway-env as it is."""
    return os.environ.get("SPIKEPROF_FAST_SIM", "1") != "0"


class Patch:
    """Attributes of highway-env replaced by a speed-up, and the originals to restore."""

    def __init__(self, replacements: Replacements):
        self._replacements = replacements
        self._originals: list[tuple[Any, str, Any]] = []  # (owner, name, the owner's own entry)

    def install(self) -> None:
        """Replace the attributes (once; a no-op with ``SPIKEPROF_FAST_SIM=0``)."""
        if self._originals or not enabled():
            return
        for owner, name, replacement in self._replacements():
            # The owner's own entry, not getattr: a classmethod stays a classmethod when restored.
            self._originals.append((owner, name, owner.__dict__[name]))
            setattr(owner, name, replacement)

    def uninstall(self) -> None:
        """Put the originals back."""
        for owner, name, original in reversed(self._originals):
            setattr(owner, name, original)
        self._originals.clear()

    def installed(self) -> bool:
        """Whether :meth:`install` has patched highway-env."""
        return bool(self._originals)

    def original(self, name: str) -> Any:
        """highway-env's own ``name`` as :meth:`install` found it (a class's raw entry: a
        ``classmethod`` object for one), or None when not installed."""
        for _, replaced, original in self._originals:
            if replaced == name:
                return original
        return None

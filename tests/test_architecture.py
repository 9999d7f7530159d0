"""The wings of ARCHITECTURE.md: which parts of spikeprof each package may import.

Every import statement counts, also those inside functions (lazy imports are still dependencies).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "spikeprof"

# wing -> the spikeprof modules or packages it may import (besides itself); keep in step with ARCHITECTURE.md
ALLOWED = {
    "profiler": {"errors", "files", "cbuild"},
    "sim": {"errors", "files", "cbuild"},
    "nets": {"errors", "files", "cbuild", "sim.actions"},
    "rl": {"errors", "files", "sim", "nets"},
    "reporting": {"errors", "files", "profiler", "sim", "nets", "rl"},
    "sweep": {"errors", "files", "profiler", "sim", "nets", "rl", "reporting"},
    "cli": {"errors", "files", "profiler", "sim", "nets", "rl", "reporting", "sweep"},
}
FLAT = {"__init__.py", "errors.py", "files.py", "cbuild.py", "energy.py", "envs.py", "checkpoint.py",
        "testing.py"}


def _spikeprof_imports(path: Path) -> set[str]:
    """What ``path`` imports below ``spikeprof``, one dotted name per imported thing: ``import
    spikeprof.sim.envs`` -> ``sim.envs``; ``from spikeprof.sim import actions`` -> ``sim.actions``;
    ``from spikeprof.errors import check_seed`` -> ``errors.check_seed``."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules = [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        names.update(m.removeprefix("spikeprof.") for m in modules if m.startswith("spikeprof."))
        if isinstance(node, ast.ImportFrom) and node.module == "spikeprof":
            names.update(alias.name for alias in node.names)  # from spikeprof import nets, __version__
    return names


def _allowed(name: str, wing: str) -> bool:
    """A dotted name is allowed when it lies inside the wing or inside a module or package it may use."""
    if name == "__version__":  # the package's own version, from spikeprof/__init__.py
        return True
    return any(name == ok or name.startswith(f"{ok}.") for ok in (wing, *ALLOWED[wing]))


@pytest.mark.parametrize("wing", sorted(ALLOWED))
def test_each_wing_imports_only_what_the_architecture_allows(wing):
    offending = []
    for path in sorted((PACKAGE / wing).rglob("*.py")):
        for name in sorted(_spikeprof_imports(path)):
            if not _allowed(name, wing):
                offending.append(f"{path.relative_to(PACKAGE.parent)} imports spikeprof.{name}")
    assert offending == []


def test_only_a_handful_of_modules_sit_flat_at_the_top():
    flat = {p.name for p in PACKAGE.glob("*.py")}
    assert flat <= FLAT, f"new flat modules {sorted(flat - FLAT)}: put them in a wing (see ARCHITECTURE.md)"
    wings = {p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__"}
    assert wings == set(ALLOWED)


def test_the_engine_knows_nothing_of_the_application():
    words = ("highway", "gymnasium", "checkpoint", "dqn", "spikeprof.nets", "spikeprof.rl", "spikeprof.sim")
    found = []
    for path in sorted((PACKAGE / "profiler").rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                text = ast.unparse(node).lower()
                found += [f"{path.name}: {text}" for w in words if w in text]
    assert found == []


def test_no_module_grows_past_the_size_of_one_idea():
    long = [
        f"{p.relative_to(PACKAGE.parent)}: {n} lines"
        for p in sorted(PACKAGE.rglob("*.py"))
        if (n := len(p.read_text().splitlines())) > 450
    ]
    assert long == []

"""The code version a trial was trained with: what decides its weights and its evaluation.

``code_version()`` hashes the sources that decide a trained agent (the networks, the learning loop,
the simulated world, the C kernels and their build) and the versions of the packages they run on
(torch, snntorch, highway-env, gymnasium, numpy). Two trials with the same code version were trained
by the same code on the same libraries, whichever machine or sitting ran them; any change to a
training source or a library version gives another version. The profiler, the energy models and the
reports are left out on purpose: they do not change a trained model (a refactor of them changes no
count, and energies are re-priced from the counts), so a sweep can be completed over several sittings
while the reporting code evolves.
"""

from __future__ import annotations

import hashlib
from importlib import metadata
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent
#: Folders (and files) of the package whose sources decide a trained agent.
TRAINING_SOURCES = ("nets", "rl", "sim", "cbuild.py")
SUFFIXES = (".py", ".c")
LIBRARIES = ("torch", "snntorch", "highway-env", "gymnasium", "numpy")
PREFIX = "train-"


def _files() -> list[Path]:
    found: list[Path] = []
    for entry in TRAINING_SOURCES:
        path = PACKAGE / entry
        if path.is_dir():
            found += [p for p in path.rglob("*") if p.suffix in SUFFIXES and "__pycache__" not in p.parts]
        elif path.is_file():
            found.append(path)
    return sorted(found, key=lambda p: p.relative_to(PACKAGE).as_posix())


def _library(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "absent"


def code_version() -> str:
    """``train-`` and 12 hex digits of the SHA-256 of the training sources (path and bytes, in path
    order) and the libraries' versions."""
    digest = hashlib.sha256()
    for path in _files():
        digest.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    for name in LIBRARIES:
        digest.update(f"{name}=={_library(name)}\0".encode())
    return PREFIX + digest.hexdigest()[:12]

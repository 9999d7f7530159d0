"""Small C sources compiled once per machine (``cc``) and loaded with ctypes; shared by the networks'
kernels (``spikeprof.nets.native``), the LiDAR raster (``spikeprof.sim.lidar_raster``) and the
profiler's non-zero counts (``spikeprof.profiler.nonzero``).

``load(name, source, declare)`` returns the loaded library, or None when there is no C compiler,
the build fails, or ``SPIKEPROF_NATIVE=0``; callers then take their pure-PyTorch paths. A shared
object is cached in ``$XDG_CACHE_HOME/spikeprof`` (else ``~/.cache/spikeprof``) under a name that
hashes the source, the compiler's version, the flags and the CPU, so a build is made once per
machine and a cached ``-march=native`` build never runs on another CPU. ctypes
releases the GIL during a call.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

# -ffp-contract=off: no fused multiply-adds the source does not write (bit-for-bit kernels).
FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-shared", "-fPIC")

def source(package: str, name: str) -> str:
    """The C source ``name`` shipped beside ``package``'s modules (a ``.c`` file: package data)."""
    from importlib.resources import files

    return files(package).joinpath(name).read_text(encoding="utf-8")


Declare = Callable[[ctypes.CDLL], None]
"""Sets the ``argtypes`` / ``restype`` of a library's functions."""


def enabled() -> bool:
    """False when ``SPIKEPROF_NATIVE=0`` asks for the pure-PyTorch paths everywhere."""
    return os.environ.get("SPIKEPROF_NATIVE", "1") != "0"


def _cpu_tag() -> str:
    """What ``-march=native`` depends on: the CPU's feature flags (Linux), else its name."""
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith(("flags", "Features")):  # x86, ARM
                    return line
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()}"


def build(source: str, target: Path, extra_flags: Sequence[str] = (), cc: str | None = None,
          flags: Sequence[str] = FLAGS) -> None:
    """Compile ``source`` with ``flags`` and ``extra_flags`` into the shared object ``target``
    (atomically: a concurrent build leaves one whole file). Raises ``OSError`` /
    ``subprocess.SubprocessError`` where it cannot."""
    cc = cc or os.environ.get("CC", "cc")
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src, so = Path(tmp) / "kernel.c", Path(tmp) / "kernel.so"
        src.write_text(source)
        command = [cc, *flags, *extra_flags, "-o", str(so), str(src), "-lm"]
        subprocess.run(command, check=True, capture_output=True, timeout=120)
        os.replace(so, target)


def load_built(path: Path, declare: Declare) -> ctypes.CDLL:
    """The shared object at ``path``, loaded, its functions declared."""
    loaded = ctypes.CDLL(str(path))
    declare(loaded)
    return loaded


def load(name: str, source: str, declare: Declare, flags: Sequence[str] = FLAGS) -> ctypes.CDLL | None:
    """``source`` built with ``flags`` (or taken from the cache) and loaded as ``name-<hash>.so``;
    None where it cannot be built or ``SPIKEPROF_NATIVE=0``."""
    if not enabled():
        return None
    cc = os.environ.get("CC", "cc")
    try:
        version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
        key = hashlib.sha256("\0".join((source, version, *flags, _cpu_tag())).encode()).hexdigest()[:16]
        cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "spikeprof"
        target = cache / f"{name}-{key}.so"
        if not target.is_file():
            build(source, target, cc=cc, flags=flags)
        return load_built(target, declare)
    except (OSError, subprocess.SubprocessError):
        return None

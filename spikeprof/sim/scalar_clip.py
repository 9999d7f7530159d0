"""``np.clip`` of one number, for highway-env's vehicle models: the same result, 25x cheaper.

highway-env's IDM / MOBIL drivers and their controllers clip scalars with ``np.clip`` about 800
times per policy step at the ``cpu`` preset; on a float that goes through numpy's array
machinery, a sixth of a highway step in all. :func:`clip` returns what ``np.clip``
returns for a Python or numpy float between two real bounds (an ``np.float64``, the same bits:
numpy's ``min(max(x, lo), hi)`` with its NaN and signed-zero rules) and for a Python int
between two ints (an ``np.int64``); anything else (arrays, ``out=``, other dtypes) goes to
``np.clip`` itself.

:func:`install` gives the highway-env modules that call ``np.clip`` a copy of the numpy module
whose ``clip`` is this one (their other ``np.*`` lookups are unchanged and as fast);
``spikeprof.sim.envs.make_env`` calls it, ``SPIKEPROF_FAST_SIM=0`` leaves highway-env untouched.
"""

from __future__ import annotations

import importlib
import math
import types
from typing import Any

import numpy as np

from spikeprof.sim.patching import Patch

__all__ = ["MODULES", "PATCH", "clip", "install", "installed", "uninstall"]

#: The highway-env modules whose simulation calls ``np.clip`` on scalars.
MODULES = (
    "highway_env.utils",
    "highway_env.vehicle.behavior",
    "highway_env.vehicle.controller",
    "highway_env.vehicle.dynamics",
    "highway_env.envs.highway_env",
    "highway_env.envs.common.action",
)

_FLOATS = (float, np.float64)
_REALS = (int, float, np.float64)
_np_clip = np.clip
_float64, _int64 = np.float64, np.int64
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def clip(a: Any, a_min: Any = None, a_max: Any = None, *args: Any, **kwargs: Any) -> Any:
    """``np.clip(a, a_min, a_max, ...)``, computed without numpy for a scalar (see the module doc)."""
    if not args and not kwargs:
        ta, tlo, thi = type(a), type(a_min), type(a_max)
        if ta in _FLOATS and tlo in _REALS and thi in _REALS:
            lo, hi = float(a_min), float(a_max)
            if math.isnan(lo) or math.isnan(hi):
                return _np_clip(a, a_min, a_max)
            # numpy's clip: max with lo, then min with hi, a NaN x kept; a bound equal to x (0.0 and
            # -0.0) leaves x as it is (checked against np.clip in the tests, signed zeros included).
            x = float(a)
            if x == x:
                x = x if x >= lo else lo
                x = x if x <= hi else hi
            return _float64(x)
        if ta is int and tlo is int and thi is int and _INT64_MIN <= a <= _INT64_MAX:
            lo, hi = a_min, a_max
            x = a if a >= lo else lo
            x = x if x <= hi else hi
            if _INT64_MIN <= x <= _INT64_MAX:
                return _int64(x)
    return _np_clip(a, a_min, a_max, *args, **kwargs)


def _replacements():
    fast_np = types.ModuleType("numpy")
    fast_np.__dict__.update(np.__dict__)
    fast_np.clip = clip
    modules = [importlib.import_module(name) for name in MODULES]
    return [(module, "np", fast_np) for module in modules if module.__dict__.get("np") is np]


#: The :data:`MODULES`' ``np`` pointed at numpy with :func:`clip` (their other ``np.*`` lookups are
#: numpy's own); ``spikeprof.sim.envs.make_env`` installs it.
PATCH = Patch(_replacements)
install, uninstall, installed = PATCH.install, PATCH.uninstall, PATCH.installed

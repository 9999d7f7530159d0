"""Shared fixtures of the highway-env speed-up tests."""

from __future__ import annotations

from typing import Any

import pytest


@pytest.fixture
def highway_env_original():
    """``get(module, name)``: the speed-up ``module`` installed, and highway-env's own ``name`` it
    replaced (the tests' reference); skips the test under ``SPIKEPROF_FAST_SIM=0``."""

    def get(module: Any, name: str) -> Any:
        module.install()
        if not module.installed():
            pytest.skip("SPIKEPROF_FAST_SIM=0")
        return module.PATCH.original(name)

    return get

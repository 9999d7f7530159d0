"""The paper's Q-networks and their spiking parts: builders (``build``, ``build_from_config``),
neurons, spiking attention and the rate encoder."""

from spikeprof.nets.models import (
    INPUT_KEYS,
    NUM_ACTIONS,
    SPIKING_VARIANTS,
    VARIANTS,
    build,
    build_from_config,
)

__all__ = ["INPUT_KEYS", "NUM_ACTIONS", "SPIKING_VARIANTS", "VARIANTS", "build", "build_from_config"]

"""The paper's Q-networks and their spiking parts: builders (``build``, ``build_from_config``),
blocks, neurons, spiking attention and the rate encoder."""

from spikeprof.nets.models import INPUT_KEYS, SPIKING_VARIANTS
from spikeprof.nets.variants import VARIANTS, build, build_from_config
from spikeprof.sim.actions import NUM_ACTIONS

__all__ = ["INPUT_KEYS", "NUM_ACTIONS", "SPIKING_VARIANTS", "VARIANTS", "build", "build_from_config"]

"""Public path kept for users and scripts: the energy models live in ``spikeprof.profiler.energy``."""

from spikeprof.profiler.energy import *  # noqa: F403  (exactly its __all__)
from spikeprof.profiler.energy import __all__  # noqa: F401

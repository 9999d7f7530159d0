"""Public path for users' test suites: the sparsity / energy gate of your own model lives in
``spikeprof.reporting.model_gate`` (``write_baseline``, ``assert_within_baseline``)."""

from spikeprof.reporting.model_gate import *  # noqa: F403  (exactly its __all__)
from spikeprof.reporting.model_gate import __all__  # noqa: F401

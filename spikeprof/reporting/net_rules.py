"""Module rules for spikeprof's own nets, passed to the profiler by ``rollouts.profile_rollouts``.

The profiler counts these modules on entry instead of intercepting their aten ops; the counts
equal the aten path's (tests compare both), so they only make profiling faster. Model code
carries no profiler bookkeeping: this is where the knowledge of what the modules compute lives.
"""

from __future__ import annotations

import torch
from torch import nn

from spikeprof.nets.attention import TokenBatchNorm
from spikeprof.nets.encoding import BernoulliRateEncoder
from spikeprof.profiler import Profiler, leaves, profile, rules


def rate_encoder_counts(encoder: BernoulliRateEncoder, image: torch.Tensor) -> dict[str, tuple[int, int]]:
    """Other arithmetic of one ``BernoulliRateEncoder`` call, {column: (adds, mults)}, exactly as the
    profiler's aten rules count its forward: per output one comparison; for a uint8 image also per
    pixel one scaling multiply and one offset subtraction."""
    n = image.numel()
    compares = encoder.num_steps * n
    if image.dtype == torch.uint8:
        return {rules.SCALE: (0, n), rules.ELEMENTWISE: (n + compares, 0)}
    return {rules.ELEMENTWISE: (compares, 0)}


MODULE_RULES: dict[type[nn.Module], object] = {
    TokenBatchNorm: leaves.BATCH_NORM,  # reshapes around BatchNorm1d's arithmetic only
    BernoulliRateEncoder: rate_encoder_counts,
}


def profile_net(model: nn.Module) -> Profiler:
    """The profiler as rollouts run it on spikeprof's nets: these module rules, and ``"forward"``
    sequences (the nets run every neuron's T steps inside one forward)."""
    return profile(model, sequence="forward", module_rules=MODULE_RULES)

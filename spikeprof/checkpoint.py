"""Public path kept for users and scripts: checkpoints live in ``spikeprof.rl.checkpoint``."""

from spikeprof.rl.checkpoint import FORMAT, FORMAT_VERSION, load, save

__all__ = ["FORMAT", "FORMAT_VERSION", "load", "save"]

"""Public path kept for users and scripts: the environments live in ``spikeprof.sim.envs``."""

from spikeprof.sim.envs import DEFAULT_MODALITIES, MODALITIES, MultiModalObservation, make_env

__all__ = ["DEFAULT_MODALITIES", "MODALITIES", "MultiModalObservation", "make_env"]

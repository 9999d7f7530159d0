"""The agents' action space: highway-env's ``DiscreteMetaAction``, the one place its size is defined."""

from __future__ import annotations

ACTIONS = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")
"""Action names by index (highway-env's ``DiscreteMetaAction.ACTIONS_ALL``)."""

NUM_ACTIONS = len(ACTIONS)
IDLE = ACTIONS.index("IDLE")

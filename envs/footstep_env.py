"""Gymnasium environment ``Solo12Footstep-v0``: a policy chooses the footholds of Solo-12,
the foundation controller (force MPC + swing + 1 kHz leg control) walks on them.

The code lives in :mod:`envs.footstep` (``env.py``, ``scenario.py``, ``observation.py``,
``reward.py``, ``gait_tables.py``, ``render.py``); this module re-exports its public names
and is the registered entry point (``envs.footstep_env:Solo12FootstepEnv``). See
:class:`Solo12FootstepEnv` for the full description (spaces, rewards, episode end,
arguments). ``import envs`` registers the id; ``gym.make("Solo12Footstep-v0")``.
"""

from __future__ import annotations

from .footstep import (
    DECISIONS,
    DEFAULT_REWARD_WEIGHTS,
    OBS_FIELDS,
    OBS_LAYOUT,
    OBS_SIZE,
    Scenario,
    TERRAIN_OBS_FIELDS,
    TERRAIN_OBS_SIZE,
    Solo12FootstepEnv,
    check_command_option,
    sample_scenario,
)

__all__ = ["DECISIONS", "DEFAULT_REWARD_WEIGHTS", "OBS_FIELDS", "OBS_LAYOUT", "OBS_SIZE", "Scenario",
           "Solo12FootstepEnv", "TERRAIN_OBS_FIELDS", "TERRAIN_OBS_SIZE", "check_command_option", "sample_scenario"]

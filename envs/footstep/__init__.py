"""``Solo12Footstep-v0``, split by concern:

* ``env.py``: :class:`Solo12FootstepEnv` (arguments, spaces, reset/step, the decision loop,
  foothold helpers) and its full documentation;
* ``scenario.py``: :class:`Scenario` and :func:`sample_scenario` (the per-seed draws);
* ``observation.py``: :data:`OBS_FIELDS` (+ :data:`TERRAIN_OBS_FIELDS` off flat ground) →
  :data:`OBS_LAYOUT`, the observation builder and the height scan;
* ``reward.py``: :data:`DEFAULT_REWARD_WEIGHTS` and the raw reward terms;
* ``gait_tables.py``: per-node lift-off / touchdown tables of the gait;
* ``render.py``: camera and foothold markers.

``envs.footstep_env`` re-exports the public names (the registered entry point).
"""

from .env import DECISIONS, Solo12FootstepEnv, check_command_option
from .observation import OBS_FIELDS, OBS_LAYOUT, OBS_SIZE, TERRAIN_OBS_FIELDS, TERRAIN_OBS_SIZE
from .reward import DEFAULT_REWARD_WEIGHTS
from .scenario import Scenario, sample_scenario

__all__ = ["DECISIONS", "DEFAULT_REWARD_WEIGHTS", "OBS_FIELDS", "OBS_LAYOUT", "OBS_SIZE", "Scenario",
           "Solo12FootstepEnv", "TERRAIN_OBS_FIELDS", "TERRAIN_OBS_SIZE", "check_command_option", "sample_scenario"]

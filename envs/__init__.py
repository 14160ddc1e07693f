"""solostep.envs: PyBullet simulation, controller and the Gymnasium env of Solo-12.

Importing this package only registers ``Solo12Footstep-v0`` with Gymnasium; PyBullet,
pinocchio and the controller are imported when the env is built
(``envs.footstep_env:Solo12FootstepEnv``), so ``gym.make("envs:Solo12Footstep-v0")``
and ``import envs; gym.make("Solo12Footstep-v0")`` both work.
"""

from __future__ import annotations

import math

#: Default episode length (s) of ``Solo12Footstep-v0``.
DEFAULT_EPISODE_SECONDS = 10.0
#: Time between two decisions with ``decision="step"`` and the default trot (s):
#: one lift-off every half period of 16 nodes × 20 ms.
DEFAULT_STEP_SECONDS = 0.16
#: ``max_episode_steps`` of the registered env: 10 s / 0.16 s → 62 decisions.
MAX_EPISODE_STEPS = math.floor(DEFAULT_EPISODE_SECONDS / DEFAULT_STEP_SECONDS + 1e-9)

try:  # the simulator and controller do not need Gymnasium; only the env does
    from gymnasium.envs.registration import register, registry
except ImportError:  # pragma: no cover - gymnasium is a declared dependency
    pass
else:
    if "Solo12Footstep-v0" not in registry:
        register(
            id="Solo12Footstep-v0",
            entry_point="envs.footstep_env:Solo12FootstepEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
        )

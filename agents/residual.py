"""Residual actions on top of a base policy."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["ResidualWrapper"]


class ResidualWrapper(gym.Wrapper):
    """The agent's action is a residual ``r ∈ Box(-1, 1, (8,))`` on a base policy.

    The env receives ``clip(a_base + residual_scale · r, -1, 1)``, where ``a_base`` is the
    base policy's action at the same decision. The observation is the env's observation
    followed by ``a_base``::

        obs = [env_obs (67,) | a_base (8,)]      # Box of shape (75,)

    (``OBS_LAYOUT`` slices of the env stay valid for the first 67 entries; ``BASE_ACTION``
    is ``slice(67, 75)``.) ``reset`` and ``step`` compute the base action of the next
    decision right after the env returns, so planner base policies (built on the *inner*
    env, e.g. ``MPCExpert(env)``) see the state they plan for. ``info["base_action"]`` and
    ``info["env_action"]`` (``step`` only) record both.

    :param env: the footstep env (or a wrapper of it).
    :param base_policy: anything with SB3's ``predict(obs)`` on the inner env's observation.
    :param residual_scale: action units per residual unit (default 0.3).
    """

    def __init__(self, env: gym.Env, base_policy, residual_scale: float = 0.3):
        super().__init__(env)
        if not np.isfinite(residual_scale) or residual_scale < 0:
            raise ValueError(f"residual_scale must be finite and >= 0, got {residual_scale!r}")
        self.base_policy = base_policy
        self.residual_scale = float(residual_scale)
        inner = env.observation_space
        n = inner.shape[0]
        self.BASE_ACTION = slice(n, n + 8)
        low = np.concatenate([inner.low, -np.ones(8, dtype=np.float32)]).astype(np.float32)
        high = np.concatenate([inner.high, np.ones(8, dtype=np.float32)]).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(8,), dtype=np.float32)
        self._base_action = np.zeros(8, dtype=np.float32)

    def _with_base(self, obs, info):
        a, _ = self.base_policy.predict(obs, deterministic=True)
        self._base_action = np.clip(np.asarray(a, dtype=np.float32).reshape(8), -1.0, 1.0)
        info["base_action"] = self._base_action.copy()
        return np.concatenate([np.asarray(obs, dtype=np.float32), self._base_action]), info

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._with_base(obs, info)

    def combined_action(self, action) -> np.ndarray:
        """``a_base + residual_scale · clip(r, -1, 1)`` of this decision, before the env's box
        (float64, (8,)): what the env receives, clipped to ``[-1, 1]``, from :meth:`step`.

        :param action: the residual ``r``, 8 finite numbers.
        :raises ValueError: on another shape or a non-finite entry.
        """
        r = np.asarray(action, dtype=np.float64).reshape(-1)
        if r.shape != (8,) or not np.all(np.isfinite(r)):
            raise ValueError(f"action (residual) must be 8 finite numbers, got {action!r}")
        return self._base_action + self.residual_scale * np.clip(r, -1.0, 1.0)

    def step(self, action):
        env_action = np.clip(self.combined_action(action), -1.0, 1.0).astype(np.float32)
        obs, reward, term, trunc, info = self.env.step(env_action)
        info["env_action"] = env_action
        obs, info = self._with_base(obs, info)
        return obs, reward, term, trunc, info

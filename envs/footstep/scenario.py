"""The randomised scenario of an episode: initial command, command changes, ground
friction, added base mass, pushes and initial joint noise, a function of the reset seed
only (not of the actions or the decision mode)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Scenario", "sample_scenario"]

#: Sub-stream of each draw (``np.random.default_rng([base, k])``): changing one range does
#: not change the other draws.
_STREAM_COMMAND, _STREAM_FRICTION, _STREAM_MASS, _STREAM_NOISE, _STREAM_PUSHES, _STREAM_CHANGES = range(6)


@dataclass(frozen=True)
class Scenario:
    """One episode's scenario (``info["scenario"]`` is :meth:`to_dict`).

    :param command: initial command ``(vx, vy, wz)`` (m/s, m/s, rad/s).
    :param command_changes: ``((t, vx, vy, wz), ...)``, re-drawn commands at whole seconds.
    :param friction: ground friction coefficient.
    :param added_mass: mass added at the base origin (kg).
    :param pushes: ``((t, ix, iy), ...)``, horizontal impulses (N·s) at times on the tick grid.
    :param joint_noise: ``(12,)`` initial joint-angle offsets from the standing pose (rad).
    """

    command: tuple[float, float, float]
    command_changes: tuple[tuple[float, float, float, float], ...]
    friction: float
    added_mass: float
    pushes: tuple[tuple[float, float, float], ...]
    joint_noise: tuple[float, ...]

    def to_dict(self) -> dict:
        """A new plain dict of the fields (the ``info["scenario"]`` of the env, as saved in
        datasets and evaluations)."""
        return {
            "command": self.command,
            "command_changes": self.command_changes,
            "friction": self.friction,
            "added_mass": self.added_mass,
            "pushes": self.pushes,
            "joint_noise": self.joint_noise,
        }


def sample_scenario(base_seed: int, *, command_range, command_change_prob: float, push_impulse_range,
                    push_interval_range, friction_range, added_mass_range, init_noise: float,
                    dt: float, episode_seconds: float, command=None) -> Scenario:
    """Draw a scenario (the ranges are the env's validated arguments).

    :param base_seed: root of the six sub-streams (one per kind of draw).
    :param command_range: 3 ``(min, max)`` of vx, vy, wz.
    :param command_change_prob: probability of a re-draw at each whole second ``< episode_seconds``.
    :param push_impulse_range: ``(min, max)`` push magnitude (N·s); ``max == 0``: no pushes.
    :param push_interval_range: ``(min, max)`` time before the first push and between pushes (s).
    :param friction_range, added_mass_range: ``(min, max)`` of each.
    :param init_noise: half-width of the uniform joint noise (rad).
    :param dt: tick (s); push times lie on its grid.
    :param episode_seconds: episode length (s).
    :param command: validated ``(3,)`` initial command overriding the drawn one, or None.
    """
    streams = [np.random.default_rng([base_seed, k]) for k in range(6)]
    lo = np.array([r[0] for r in command_range])
    hi = np.array([r[1] for r in command_range])
    drawn = streams[_STREAM_COMMAND].uniform(lo, hi)
    if command is not None:
        drawn = command
    friction = float(streams[_STREAM_FRICTION].uniform(*friction_range))
    added_mass = float(streams[_STREAM_MASS].uniform(*added_mass_range))
    noise = streams[_STREAM_NOISE].uniform(-init_noise, init_noise, 12)
    T = episode_seconds
    pushes = []
    if push_impulse_range[1] > 0.0:
        rng, t = streams[_STREAM_PUSHES], 0.0
        while True:
            t += float(rng.uniform(*push_interval_range))
            tick = int(round(t / dt))
            if tick * dt >= T - 1e-12:
                break
            mag = float(rng.uniform(*push_impulse_range))
            ang = float(rng.uniform(0.0, 2.0 * math.pi))
            pushes.append((tick * dt, mag * math.cos(ang), mag * math.sin(ang)))
    changes = []
    if command_change_prob > 0.0:
        rng = streams[_STREAM_CHANGES]
        second = 1
        while second < T - 1e-12:
            if rng.random() < command_change_prob:
                c = rng.uniform(lo, hi)
                changes.append((float(second), float(c[0]), float(c[1]), float(c[2])))
            second += 1
    return Scenario(
        command=tuple(float(v) for v in drawn),
        command_changes=tuple(changes),
        friction=friction,
        added_mass=added_mass,
        pushes=tuple(pushes),
        joint_noise=tuple(float(v) for v in noise),
    )

"""The randomised scenario of an episode: initial command, command changes, ground
friction, added base mass, pushes, initial joint noise and, on a terrain, its difficulty and
seed; a function of the reset seed only (not of the actions or the decision mode)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from envs.terrain import make_terrain

__all__ = ["Scenario", "sample_scenario"]

#: Sub-stream of each draw (``np.random.default_rng([base, k])``): changing one range does
#: not change the other draws.
_STREAM_COMMAND, _STREAM_FRICTION, _STREAM_MASS, _STREAM_NOISE, _STREAM_PUSHES, _STREAM_CHANGES = range(6)
#: The terrain's own sub-stream, drawn only off flat ground: the flat scenarios' draws (and
#: their ``to_dict``) stay exactly those of the env before terrains.
_STREAM_TERRAIN = 6


@dataclass(frozen=True)
class Scenario:
    """One episode's scenario (``info["scenario"]`` is :meth:`to_dict`).

    :param command: initial command ``(vx, vy, wz)`` (m/s, m/s, rad/s).
    :param command_changes: ``((t, vx, vy, wz), ...)``, re-drawn commands at whole seconds.
    :param friction: ground friction coefficient.
    :param added_mass: mass added at the base origin (kg).
    :param pushes: ``((t, ix, iy), ...)``, horizontal impulses (N·s) at times on the tick grid.
    :param joint_noise: ``(12,)`` initial joint-angle offsets from the standing pose (rad).
    :param terrain: terrain kind (``"stones"``, ``"gaps"``); ``None`` on flat ground.
    :param terrain_difficulty: the episode's difficulty in [0, 1] (``None`` on flat ground).
    :param terrain_seed: the episode's terrain seed (``None`` on flat ground); the terrain is
        ``envs.terrain.make_terrain(terrain, terrain_difficulty, terrain_seed)``.
    """

    command: tuple[float, float, float]
    command_changes: tuple[tuple[float, float, float, float], ...]
    friction: float
    added_mass: float
    pushes: tuple[tuple[float, float, float], ...]
    joint_noise: tuple[float, ...]
    terrain: str | None = None
    terrain_difficulty: float | None = None
    terrain_seed: int | None = None

    def make_terrain(self):
        """The episode's :class:`envs.terrain.Terrain` (the flat one on flat ground)."""
        if self.terrain is None:
            return make_terrain("flat")
        return make_terrain(self.terrain, self.terrain_difficulty, self.terrain_seed)

    def to_dict(self) -> dict:
        """A new plain dict of the fields (the ``info["scenario"]`` of the env, as saved in
        datasets and evaluations); the terrain keys only off flat ground."""
        out = {
            "command": self.command,
            "command_changes": self.command_changes,
            "friction": self.friction,
            "added_mass": self.added_mass,
            "pushes": self.pushes,
            "joint_noise": self.joint_noise,
        }
        if self.terrain is not None:
            out.update(terrain=self.terrain, terrain_difficulty=self.terrain_difficulty,
                       terrain_seed=self.terrain_seed)
        return out


def sample_scenario(base_seed: int, *, command_range, command_change_prob: float, push_impulse_range,
                    push_interval_range, friction_range, added_mass_range, init_noise: float,
                    dt: float, episode_seconds: float, command=None, terrain: str = "flat",
                    terrain_difficulty_range=(0.0, 0.0)) -> Scenario:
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
    :param terrain: terrain kind; off ``"flat"`` the difficulty ``U(terrain_difficulty_range)``
        and a terrain seed are drawn from a seventh sub-stream.
    :param terrain_difficulty_range: ``(min, max)`` in [0, 1].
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
    terrain_fields = {}
    if terrain != "flat":
        rng = np.random.default_rng([base_seed, _STREAM_TERRAIN])
        terrain_fields = {"terrain": terrain,
                          "terrain_difficulty": float(rng.uniform(*terrain_difficulty_range)),
                          "terrain_seed": int(rng.integers(0, 2**31))}
    return Scenario(
        command=tuple(float(v) for v in drawn),
        command_changes=tuple(changes),
        friction=friction,
        added_mass=added_mass,
        pushes=tuple(pushes),
        joint_noise=tuple(float(v) for v in noise),
        **terrain_fields,
    )

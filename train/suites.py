"""Evaluation suites: the env kwargs of each, defined in this one place.

| suite | env kwargs (on top of the env defaults) |
|-------|-----------------------------------------|
| ``flat`` | none: the defaults (friction 0.8, no pushes, no added mass, random command) |
| ``pushes`` | ``push_impulse_range=(0.5, 1.5)`` N·s, ``push_interval_range=(2.0, 4.0)`` s (2–4 pushes per 10 s episode, random horizontal direction) |
| ``pushes-hard`` | ``push_impulse_range=(2.0, 3.5)`` N·s, ``push_interval_range=(2.0, 4.0)`` s, random horizontal direction: pushes of 0.8–1.4 m/s on the 2.5 kg robot, where the capture point leaves the leg's reach and only quick steps recover (balance recovery, what footstep optimisation is for) |
| ``low-friction`` | ``friction_range=(0.4, 0.6)`` |
| ``heavy`` | ``added_mass_range=(0.3, 0.8)`` kg (the controller is not told) |
| ``wide`` | the Solo-12 command range of CaT (Constraints as Terminations): ``command_range=((-0.3, 1.0), (-0.5, 0.5), (-0.78, 0.78))``, re-drawn each second with probability 0.3 (``command_change_prob=0.3``) |
| ``stones`` | ``terrain="stones"``, ``terrain_difficulty=(0.3, 0.7)`` (drawn per episode), forward commands ``command_range=((0.2, 0.5), (-0.05, 0.05), (-0.1, 0.1))``, ``track_nominal=False`` |
| ``gaps`` | ``terrain="gaps"``, ``terrain_difficulty=(0.3, 0.7)``, the same forward commands, ``track_nominal=False`` |
| ``stones-hard``, ``gaps-hard`` | the same terrains at ``terrain_difficulty=(0.7, 1.0)`` |

On a terrain a foothold is a place on a stone, so the terrain suites hold the world target
chosen at the decision (``track_nominal=False``): with the default, the controller re-adds
the offset to its re-computed heuristic foothold at every cycle of the swing and the foot
lands centimetres from the chosen point (measured, stones d = 0.3, 0.3 m/s, 4 s, seeds
0-3: ``heuristic-snap`` walked 3/4 with the target held, 0/4 without, like ``heuristic``).

``all`` means every flat-ground suite (``flat`` to ``wide``): the terrain suites
(:data:`TERRAIN_SUITES`) add the height scan to the observation (167 entries instead of 67),
which a policy trained on flat ground cannot read, so they are named explicitly.
``--env-kwargs`` entries override a suite's.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

SUITES: dict[str, dict] = {
    "flat": {},
    "pushes": {"push_impulse_range": (0.5, 1.5), "push_interval_range": (2.0, 4.0)},
    "pushes-hard": {"push_impulse_range": (2.0, 3.5), "push_interval_range": (2.0, 4.0)},
    "low-friction": {"friction_range": (0.4, 0.6)},
    "heavy": {"added_mass_range": (0.3, 0.8)},
    "wide": {"command_range": ((-0.3, 1.0), (-0.5, 0.5), (-0.78, 0.78)), "command_change_prob": 0.3},
    # Terrain: the action box (±action_scale about the nominal) holds the leg's reach box
    # (MPC_PLANNER_REACH), so that every foothold the expert plans is an action; at the
    # default 0.1 m the clip moved its landings off their stones.
    "stones": {"terrain": "stones", "terrain_difficulty": (0.3, 0.7), "action_scale": 0.2,
               "command_range": ((0.2, 0.5), (-0.05, 0.05), (-0.1, 0.1)), "track_nominal": False},
    "gaps": {"terrain": "gaps", "terrain_difficulty": (0.3, 0.7), "action_scale": 0.2,
             "command_range": ((0.2, 0.5), (-0.05, 0.05), (-0.1, 0.1)), "track_nominal": False},
}
# The hard terrain suites: the same terrains at difficulty 0.7-1.0, where the students and
# the expert differ (smaller stones farther apart, wider gaps).
SUITES["stones-hard"] = {**SUITES["stones"], "terrain_difficulty": (0.7, 1.0)}
SUITES["gaps-hard"] = {**SUITES["gaps"], "terrain_difficulty": (0.7, 1.0)}
#: Suites off flat ground, left out of ``all`` (their observation has the height scan).
TERRAIN_SUITES = ("stones", "gaps", "stones-hard", "gaps-hard")

__all__ = ["SUITES", "TERRAIN_SUITES", "parse_env_kwargs", "resolve_suites", "suite_kwargs", "suite_scenario"]


def resolve_suites(names) -> list[str]:
    """Suite names (``all`` expanded to the flat-ground suites), checked; unknown →
    ``ValueError`` naming it."""
    out = []
    for name in names:
        if name == "all":
            out += [s for s in SUITES if s not in out and s not in TERRAIN_SUITES]
        elif name in SUITES:
            if name not in out:
                out.append(name)
        else:
            raise ValueError(f"unknown suite {name!r}; known: {', '.join(list(SUITES) + ['all'])}")
    return out


def parse_env_kwargs(text: str | None) -> dict:
    """``--env-kwargs`` JSON object → dict; malformed → ``ValueError`` naming the option."""
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--env-kwargs is not valid JSON ({exc.msg} at char {exc.pos}): {text!r}") from None
    if not isinstance(value, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {text!r}")
    if "render_mode" in value:
        raise ValueError("--env-kwargs may not set render_mode")
    if "controller_config" in value and not isinstance(value["controller_config"], dict):
        raise ValueError("--env-kwargs: controller_config must be a JSON object of ControllerConfig fields, "
                         f"got {value['controller_config']!r}")
    return value


def suite_kwargs(suite: str, overrides: dict | None = None) -> dict:
    """The env kwargs of ``suite`` with ``overrides`` applied."""
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; known: {', '.join(SUITES)}")
    return {**SUITES[suite], **(overrides or {})}


def make_env(env_kwargs: dict, render_mode: str | None = None):
    """``gym.make("envs:Solo12Footstep-v0", max_episode_steps=-1, **env_kwargs)``: the env's
    own truncation at ``episode_seconds`` applies (any decision mode); bad kwargs →
    ``ValueError`` naming ``--env-kwargs``."""
    try:
        return gym.make("envs:Solo12Footstep-v0", max_episode_steps=-1, render_mode=render_mode, **env_kwargs)
    except TypeError as exc:
        raise ValueError(f"--env-kwargs: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"--env-kwargs: {exc}") from None


@dataclass
class ExpertEnv:
    """An env (:func:`make_env`) and the MPC expert on it: what ``collect`` and the DAgger
    labelling keep in each worker process (:func:`train.distributed.worker_state`)."""

    env: Any
    expert: Any

    def close(self) -> None:
        self.env.close()


def make_expert_env(env_kwargs: dict) -> ExpertEnv:
    """:class:`ExpertEnv` of ``env_kwargs`` (bad kwargs → ``ValueError``, as :func:`make_env`)."""
    from agents import MPCExpert   # agents loads torch (its BC student): only where episodes run

    env = make_env(env_kwargs)
    return ExpertEnv(env, MPCExpert(env))


def suite_scenario(spec: str, overrides: dict | None = None) -> tuple[dict, float]:
    """The scenario of one env episode, ``"SUITE:SEED"`` → ``(info["scenario"], episode_seconds)``
    (what ``solostep evaluate`` meets with that seed; ``solostep walk --scenario`` replays it).
    Malformed → ``ValueError`` naming ``--scenario``."""
    suite, sep, seed_text = str(spec).partition(":")
    try:
        seed = int(seed_text)
    except ValueError:
        seed = None
    if not sep or seed is None or seed < 0:
        raise ValueError(f"--scenario must be SUITE:SEED (a suite of {', '.join(SUITES)} and a seed >= 0), "
                         f"got {spec!r}")
    if suite not in SUITES:
        raise ValueError(f"--scenario: unknown suite {suite!r}; known: {', '.join(SUITES)}")
    env = make_env(suite_kwargs(suite, overrides))
    try:
        _, info = env.reset(seed=seed)
        return info["scenario"], float(env.unwrapped.episode_seconds)
    finally:
        env.close()

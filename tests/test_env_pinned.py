"""Pinned fingerprints of short Solo12Footstep-v0 episodes: observations, rewards,
termination flags and every ``info`` entry, bit for bit, recorded from the env before it
was split into ``envs/footstep/`` (the split must not change a single bit).

A change that *means* to alter the env's behaviour (or the controller's, or the
simulator's) changes these numbers: re-pin them with ``python -m tests.test_env_pinned``,
which prints the current fingerprints, and say so in the commit.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

_PUSHES = {"push_impulse_range": (0.3, 1.0), "push_interval_range": (0.15, 0.35),
           "friction_range": (0.6, 1.0), "added_mass_range": (0.0, 0.4), "command_change_prob": 1.0}
#: (name, seed, env kwargs, action kind, steps); the pushes cases cross t = 1 s (a command
#: change), "falls" ends terminated (its strong pushes topple the robot at the 5th step).
CASES = (
    ("zero-seed3", 3, {}, "zero", 5),
    ("random-seed3", 3, {}, "random", 5),
    ("zero-seed11-pushes", 11, _PUSHES, "zero", 8),
    ("random-seed11-pushes", 11, _PUSHES, "random", 8),
    ("random-seed3-cycle", 3, {"decision": "cycle"}, "random", 5),
    ("zero-seed11-falls", 11, {**_PUSHES, "push_impulse_range": (1.0, 2.5)}, "zero", 8),
)

#: name -> (sum of observations, sum of rewards, sha256 of everything), recorded from the
#: pre-split env (commit 1aea2f0).
PINNED = {
    "zero-seed3": (-31.78045859096892, 6.578343204503758, "c257309797f270b520af9ce726c46635cd8c6e830f522ef5a369a940ab362c2a"),
    "random-seed3": (-24.92911526822718, 5.988638594174969, "83f03f193e1cca98effa0d25868433151dda4e10ae1e7a85ee4228cd9d2b4b10"),
    "zero-seed11-pushes": (-111.49698451098811, 9.332666334320644, "248de7b19e1445266cdf467885eeec7716a38b1c53551c2d201b519681e3ecab"),
    "random-seed11-pushes": (-29.52976523185498, 7.653322492259305, "1b1e532eb6b78c5b0a580dfc81919b8579df90db450fd8179b2f5ca4c67f08b7"),
    "random-seed3-cycle": (63.20988590678826, 7.588308204167706, "c853f18967f3a631f6aadc25c7c4af8f6bd57d73d92f5eef3b254cb60f227be3"),
    "zero-seed11-falls": (-18.765372656227555, 4.107182079080626, "5f224e2c1117d44c6099d8b93619536db5833319ef926bfa4777e3bcea9c370a"),
}


def _feed(h, value) -> None:
    """Hash ``value`` canonically (type, shape and bytes; dict keys sorted)."""
    if isinstance(value, dict):
        h.update(b"{")
        for key in sorted(value):
            h.update(repr(key).encode())
            _feed(h, value[key])
        h.update(b"}")
    elif isinstance(value, (tuple, list)):
        h.update(f"{type(value).__name__}{len(value)}(".encode())
        for v in value:
            _feed(h, v)
        h.update(b")")
    elif isinstance(value, np.ndarray):
        h.update(f"{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, (bool, np.bool_)):
        h.update(b"T" if value else b"F")
    elif isinstance(value, (int, np.integer)):
        h.update(f"i{int(value)}".encode())
    elif isinstance(value, (float, np.floating)):
        h.update(b"f" + np.float64(value).tobytes())
    elif value is None or isinstance(value, str):
        h.update(repr(value).encode())
    else:  # pragma: no cover - a new info type: extend the canonical form
        raise TypeError(f"cannot fingerprint {type(value).__name__}")


def fingerprint(seed: int, kwargs: dict, kind: str, steps: int) -> tuple[float, float, str]:
    from envs.footstep_env import Solo12FootstepEnv

    actions = (np.zeros((steps, 8), dtype=np.float32) if kind == "zero"
               else np.random.default_rng(1234).uniform(-1.2, 1.2, (steps, 8)).astype(np.float32))
    env = Solo12FootstepEnv(**kwargs)
    try:
        h = hashlib.sha256()
        obs, info = env.reset(seed=seed)
        obs_sum, rew_sum = float(np.sum(obs, dtype=np.float64)), 0.0
        _feed(h, obs)
        _feed(h, info)
        for a in actions:
            obs, reward, term, trunc, info = env.step(a)
            obs_sum += float(np.sum(obs, dtype=np.float64))
            rew_sum += reward
            for v in (obs, reward, term, trunc, info):
                _feed(h, v)
            if term or trunc:
                break
    finally:
        env.close()
    return obs_sum, rew_sum, h.hexdigest()


@pytest.mark.parametrize("name, seed, kwargs, kind, steps", CASES, ids=[c[0] for c in CASES])
def test_short_episodes_are_bit_identical_to_the_pinned_ones(name, seed, kwargs, kind, steps):
    obs_sum, rew_sum, digest = fingerprint(seed, kwargs, kind, steps)
    want_obs, want_rew, want_digest = PINNED[name]
    got = (obs_sum, rew_sum, digest)
    assert obs_sum == want_obs and rew_sum == want_rew, f"{name}: got {got!r}"
    assert digest == want_digest, f"{name}: got {got!r}"


if __name__ == "__main__":
    for case in CASES:
        print(f"    {case[0]!r}: {fingerprint(*case[1:])!r},")

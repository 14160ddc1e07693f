"""Pinned fingerprints of short Solo12Footstep-v0 episodes: observations, rewards,
termination flags and every ``info`` entry, bit for bit, recorded from the env before it
was split into ``envs/footstep/`` (the split must not change a single bit).

A change that *means* to alter the env's behaviour (or the controller's, the MPC's or the
simulator's: a controller weight changes them too) changes these numbers: re-pin them with
``python -m tests.test_env_pinned``, which prints the current fingerprints, and say so in
the commit. A refactoring must leave them as they are.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

_PUSHES = {"push_impulse_range": (0.3, 1.0), "push_interval_range": (0.15, 0.35),
           "friction_range": (0.6, 1.0), "added_mass_range": (0.0, 0.4), "command_change_prob": 1.0}
#: (name, seed, env kwargs, action kind, steps); the pushes cases cross t = 1 s (a command
#: change), "falls" ends terminated (an 8-10 N·s push topples the robot at the 2nd step).
CASES = (
    ("zero-seed3", 3, {}, "zero", 5),
    ("random-seed3", 3, {}, "random", 5),
    ("zero-seed11-pushes", 11, _PUSHES, "zero", 8),
    ("random-seed11-pushes", 11, _PUSHES, "random", 8),
    ("random-seed3-cycle", 3, {"decision": "cycle"}, "random", 5),
    ("zero-seed11-falls", 11, {"push_impulse_range": (8.0, 10.0), "push_interval_range": (0.1, 0.2)}, "zero", 8),
)

#: name -> (sum of observations, sum of rewards, sha256 of everything) with the controller
#: of commit 84fb00e (footstep MPC height weight 40). The split env gives the same bits as
#: the pre-split env module (1aea2f0) run beside it in one process, with this controller
#: and with that of 1aea2f0 (where both gave the fingerprints pinned in commit 48d6223,
#: "falls" aside: its pushes were 1-2.5 N·s then).
PINNED = {
    "zero-seed3": (-20.46942741148814, 6.675746168923549,
                   "88ef860a55f101e4c521c0d14e41f967bad4f20ed1f33741f64d73c461160e2d"),
    "random-seed3": (-18.90000270694145, 6.069315840156991,
                     "498bf08b8f32ac0dd38799f49e85e84c30f460206c93bef1472bca30fbef7906"),
    "zero-seed11-pushes": (-130.18887957918923, 9.577284008677687,
                           "b69c831f0072cee209367cd0678a2ff636a50b7f1e569d426ff8d2ed13d93f7b"),
    "random-seed11-pushes": (-23.150585061055608, 7.87033103488836,
                             "7bf1d0d1f995fc5d4f2469abcaa865933bd664b46754e273a8be50f24bfaad82"),
    "random-seed3-cycle": (63.25250190220186, 7.585143916493641,
                           "d5ba1b67ac9a4844535f021fac8609cf2a1d8aaf25b5af8b4c5ce3dd8a723d67"),
    "zero-seed11-falls": (-63.123198976158164, 0.16170219049613332,
                          "0b8dc9c252ca1baf76f2aed26c05d632f5ad10372ee1e4980594d201349187a3"),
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


def fingerprint(seed: int, kwargs: dict, kind: str, steps: int, env_cls=None) -> tuple[float, float, str]:
    """``(Σ observations, Σ rewards, sha256)`` of one short episode (``env_cls`` default
    :class:`envs.footstep_env.Solo12FootstepEnv`)."""
    if env_cls is None:
        from envs.footstep_env import Solo12FootstepEnv as env_cls

    actions = (np.zeros((steps, 8), dtype=np.float32) if kind == "zero"
               else np.random.default_rng(1234).uniform(-1.2, 1.2, (steps, 8)).astype(np.float32))
    env = env_cls(**kwargs)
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

"""Pinned fingerprints of short Solo12Footstep-v0 episodes: observations, rewards,
termination flags and every ``info`` entry, bit for bit, recorded from the env before it
was split into ``envs/footstep/`` (the split must not change a single bit).

A change that *means* to alter the env's behaviour (or the controller's, the MPC's or the
simulator's: a controller weight changes them too) changes these numbers: re-pin them with
``python -m tests.test_env_pinned``, which prints the current fingerprints, and say so in
the commit. A refactoring must leave them as they are (bit for bit on the pinning host, to
``HOST_REL`` on another CPU type: see there).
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

#: Across CPU types numpy's BLAS and the compiled kernels pick other instruction sets and
#: round differently in the last bits (these episodes differed by ≤ 1e-6 relative between
#: two VMs of the same code). There the sums must agree to HOST_REL; on a host whose sums come
#: out bit-identical, the digest of every entry must too.
HOST_REL = 1e-5

#: name -> (sum of observations, sum of rewards, sha256 of everything). Re-pinned for the
#: compiled kernels of mpc/_native.c (kinematics, leg torques, references, heuristic
#: footholds, swing: equal to the numpy code to the last bits) and OSQP's rho 0.5 (the QPs'
#: solutions move within the solver tolerance); the observation sums moved by < 1e-5
#: relative with the kernels alone. Before: the per-core speed work of an earlier session
#: (foot kinematics read off the frame Jacobians, OSQP eps_rel 1e-4 with termination checks
#: every 5 iterations); before that, the split env had given the same bits as the pre-split
#: env module (1aea2f0) run beside it in one process.
PINNED = {
    'zero-seed3': (-31.368493725294684, 6.55385756058264, 'c5a697662b434b415b5e07c9a44a7d1b12bfbfea66908e9899e4f1c97fc754cd'),
    'random-seed3': (-18.33093449077569, 6.165645210782119, '5dc2394164366fac45f64132dedf6eeb7ed9a47cac34097664d9056f2c34b56b'),
    'zero-seed11-pushes': (-115.78155882447027, 9.461392024913689, '03fe624607ec067b81b1b3a941aeef8ee827b85dd4285b79579c23a615a10266'),
    'random-seed11-pushes': (-94.51016826579871, 7.803423730553024, '98ad4efa186a596e91123a3e6e52e5f113f4bc8d54e12641d2f17ebb4fa6ea85'),
    'random-seed3-cycle': (63.26225171722763, 7.570455032465288, '618213486e5639e7f0555862991f5587d4a9eae33e29225b24c9abfa04dd4bc3'),
    'zero-seed11-falls': (-70.50885857170215, 0.1581286188764306, '6c7fa81c175d66ebc9014af06c2ef55403087143083f7333e8daaa2b10ec3eda'),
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
    assert obs_sum == pytest.approx(want_obs, rel=HOST_REL) and rew_sum == pytest.approx(want_rew, rel=HOST_REL), \
        f"{name}: got {got!r}"
    if (obs_sum, rew_sum) == (want_obs, want_rew):   # a host that rounds as the pinning one did
        assert digest == want_digest, f"{name}: got {got!r}"


if __name__ == "__main__":
    for case in CASES:
        print(f"    {case[0]!r}: {fingerprint(*case[1:])!r},")

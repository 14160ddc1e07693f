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
#: per-core speed work (foot kinematics read off the frame Jacobians, OSQP eps_rel 1e-4 with
#: termination checks every 5 iterations for the unified-cost MPCs); before, the split env
#: had given the same bits as the pre-split env module (1aea2f0) run beside it in one process.
PINNED = {
    'zero-seed3': (-18.625178582897206, 6.750900960447084, '7427807f6d6ac36e8701f3d820fb1c2bec4147d836aaba0f86e5167c111af09f'),
    'random-seed3': (-21.097834749205504, 5.885398078956693, '501303235002e748c06c84cc0464b6aaf397cf37dd2d0fc05745427f545bbedf'),
    'zero-seed11-pushes': (-132.12572341941996, 9.362725096427376, '1bcc8efa8095ec1f3f2332d28e99931b91a43756eff37043386f192e31e1ad18'),
    'random-seed11-pushes': (-81.07744306351742, 8.335016459451687, 'f0a17d37be2c080a6d1eea73020481afad3a3ed75c1a71d4cb9e0156c0d6e32a'),
    'random-seed3-cycle': (63.377794753478156, 7.590646367860636, '032fde835d690711aaa8590368e539f2f041d6d4807daa284b8ac4ed447ce8e1'),
    'zero-seed11-falls': (-65.70148755889386, 0.16574972508078023, '8cea3e4ffc429302764cff7074ef938ad9b0f41565fd82cd3ae9d58bd2117bf2'),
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

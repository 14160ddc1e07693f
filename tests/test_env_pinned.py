"""Pinned recordings of short Solo12Footstep-v0 episodes: every observation, reward,
termination flag and ``info`` entry of six short episodes, kept in
``tests/data/env_pinned.npz`` (plain arrays, loaded without pickle).

What it guards: the env's behaviour, end to end (scenario draws, simulator, controller,
MPC, reward). A refactoring must leave every entry where it was; a change that *means* to
alter behaviour (a controller weight, a solver setting) moves them, and is re-pinned with
``python -m tests.test_env_pinned`` with the evidence for the change in its commit.

Two checks, because CPU types round differently:

* on every host, each entry agrees with the pin to ``RTOL`` / ``ATOL`` (flags, counts and
  strings exactly); a failure names every entry that moved and by how much. numpy's SIMD
  dispatch (AVX2 against AVX-512), OpenBLAS's kernels and libm change the last bits of a
  few quantities, and contact dynamics carry such bits forward (the sums of these episodes
  differed by up to 1e-6 relative between an AVX-512 and an AVX2 host, with a few ``info``
  entries off in their last bits); a behaviour change moves entries by 1e-3 and more.
* on a host of the pinning host's type (:func:`host_type`, recorded with the pin), every
  entry bit for bit: there a refactoring that reorders one floating-point sum shows.
"""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np
import pytest
from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

from envs.footstep_env import Solo12FootstepEnv

PIN_FILE = Path(__file__).parent / "data" / "env_pinned.npz"

_PUSHES = {"push_impulse_range": (0.3, 1.0), "push_interval_range": (0.15, 0.35),
           "friction_range": (0.6, 1.0), "added_mass_range": (0.0, 0.4), "command_change_prob": 1.0}
#: (name, seed, env kwargs, action kind, steps); the pushes cases cross t = 1 s (a command
#: change), "falls" ends terminated (an 8-10 N·s push topples the robot within three steps).
CASES = (
    ("zero-seed3", 3, {}, "zero", 5),
    ("random-seed3", 3, {}, "random", 5),
    ("zero-seed11-pushes", 11, _PUSHES, "zero", 8),
    ("random-seed11-pushes", 11, _PUSHES, "random", 8),
    ("random-seed3-cycle", 3, {"decision": "cycle"}, "random", 5),
    ("zero-seed11-falls", 11, {"push_impulse_range": (8.0, 10.0), "push_interval_range": (0.1, 0.2)}, "zero", 8),
)

#: Tolerance of a float entry on any host: |got − pinned| ≤ ATOL + RTOL·|pinned|.
RTOL = 1e-5
ATOL = 1e-8


def host_type() -> str:
    """The facts that decide how this host rounds: the CPU model (libm and OpenBLAS pick
    their kernels by it) and the SIMD targets numpy dispatches to
    (``NPY_DISABLE_CPU_FEATURES`` switches those off: a forced-AVX2 run on an AVX-512 host is
    a host type of its own)."""
    simd = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]
    return f"{cpu_model()} ({platform.machine()}) numpy:{'+'.join(simd) or 'baseline'}"


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what :mod:`platform` says)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _flatten(prefix: str, value, out: dict) -> None:
    """``value`` as named arrays: floats as float64, flags and counts as int64, strings as
    ``<U`` arrays; dict keys and sequence positions extend the name."""
    if isinstance(value, dict):
        for key in sorted(value):
            _flatten(f"{prefix}/{key}", value[key], out)
    elif isinstance(value, (tuple, list)) and any(isinstance(v, (dict, str, tuple, list)) for v in value):
        out[f"{prefix}/len"] = np.array(len(value), dtype=np.int64)
        for i, v in enumerate(value):
            _flatten(f"{prefix}/{i}", v, out)
    elif value is None or isinstance(value, str):
        out[prefix] = np.array(repr(value) if value is None else value)
    else:
        arr = np.asarray(value)
        if arr.dtype.kind in "biu":
            out[prefix] = arr.astype(np.int64)
        elif arr.dtype.kind == "f":
            out[prefix] = arr.astype(np.float64)
        else:  # pragma: no cover - a new info type: extend the canonical form
            raise TypeError(f"cannot pin {prefix} of type {type(value).__name__}")


def record(seed: int, kwargs: dict, kind: str, steps: int) -> dict[str, np.ndarray]:
    """Every entry of one short episode, named ``reset/...`` and ``stepNN/...``."""
    actions = (np.zeros((steps, 8), dtype=np.float32) if kind == "zero"
               else np.random.default_rng(1234).uniform(-1.2, 1.2, (steps, 8)).astype(np.float32))
    out: dict[str, np.ndarray] = {}
    env = Solo12FootstepEnv(**kwargs)
    try:
        obs, info = env.reset(seed=seed)
        _flatten("reset", {"obs": obs, "info": info}, out)
        for i, a in enumerate(actions):
            obs, reward, term, trunc, info = env.step(a)
            _flatten(f"step{i:02d}", {"obs": obs, "reward": reward, "terminated": term,
                                       "truncated": trunc, "info": info}, out)
            if term or trunc:
                break
    finally:
        env.close()
    return out


def load_pins() -> tuple[str, dict[str, dict[str, np.ndarray]]]:
    """``(host type of the pin, {case: {entry: array}})`` from :data:`PIN_FILE`."""
    with np.load(PIN_FILE, allow_pickle=False) as data:
        host = str(data["__host__"])
        pins: dict[str, dict[str, np.ndarray]] = {}
        for key in data.files:
            if key != "__host__":
                case, entry = key.split(":", 1)
                pins.setdefault(case, {})[entry] = data[key]
    return host, pins


def compare(got: dict[str, np.ndarray], want: dict[str, np.ndarray], exact: bool) -> list[str]:
    """The entries of ``got`` that differ from ``want``, one line each (missing and extra
    entries too); floats to :data:`RTOL` / :data:`ATOL` unless ``exact``."""
    problems = [f"{k}: missing" for k in sorted(want.keys() - got.keys())]
    problems += [f"{k}: not in the pin" for k in sorted(got.keys() - want.keys())]
    for key in sorted(want.keys() & got.keys()):
        g, w = got[key], want[key]
        if g.shape != w.shape or g.dtype.kind != w.dtype.kind:
            problems.append(f"{key}: {g.dtype}{g.shape} against pinned {w.dtype}{w.shape}")
        elif w.dtype.kind != "f" or exact:
            if not np.array_equal(g, w):
                diff = f", max |Δ| {np.max(np.abs(g - w)):.3g}" if w.dtype.kind == "f" else ""
                problems.append(f"{key}: {g.tolist()} against pinned {w.tolist()}{diff}")
        elif not np.allclose(g, w, rtol=RTOL, atol=ATOL):
            excess = np.max(np.abs(g - w) - RTOL * np.abs(w))
            problems.append(f"{key}: max |Δ| {np.max(np.abs(g - w)):.3g} ({excess:.3g} over the tolerance)")
    return problems


_IDS = [c[0] for c in CASES]


@pytest.fixture(scope="module")
def pins() -> tuple[str, dict[str, dict[str, np.ndarray]]]:
    return load_pins()


@pytest.fixture(scope="module")
def recordings() -> dict[str, dict[str, np.ndarray]]:
    return {name: record(*args) for name, *args in CASES}


@pytest.mark.parametrize("name", _IDS)
def test_every_entry_matches_the_pin_within_tolerance(name, recordings, pins):
    problems = compare(recordings[name], pins[1][name], exact=False)
    assert not problems, f"{name}: {len(problems)} entries moved:\n" + "\n".join(problems)


@pytest.mark.parametrize("name", _IDS)
def test_every_entry_is_bit_identical_on_the_pinning_host_type(name, recordings, pins):
    if host_type() != pins[0]:
        pytest.skip(f"pinned on {pins[0]!r}, this host is {host_type()!r}: bits may differ")
    problems = compare(recordings[name], pins[1][name], exact=True)
    assert not problems, f"{name}: {len(problems)} entries not bit-identical:\n" + "\n".join(problems)


def test_compare_names_each_moved_entry():
    """The comparison itself: a float moved past the tolerance, a flipped flag and a
    missing entry are each reported by name; a move inside the tolerance is not."""
    want = {"step00/obs": np.array([1.0, 2.0]), "step00/terminated": np.array(0), "step00/reward": np.array(0.5)}
    got = {"step00/obs": np.array([1.0, 2.0 * (1 + 0.5 * RTOL)]), "step00/terminated": np.array(1)}
    problems = compare(got, want, exact=False)
    assert [p.split(":")[0] for p in problems] == ["step00/reward", "step00/terminated"]
    got["step00/obs"] = np.array([1.0, 2.0 * (1 + 3 * RTOL)])
    got["step00/reward"] = want["step00/reward"]
    assert [p.split(":")[0] for p in compare(got, want, exact=False)] == ["step00/obs", "step00/terminated"]
    got["step00/obs"] = np.array([1.0, 2.0 * (1 + 0.5 * RTOL)])
    assert "step00/obs" in {p.split(":")[0] for p in compare(got, want, exact=True)}


if __name__ == "__main__":
    arrays = {f"{name}:{key}": value for name, *args in CASES for key, value in record(*args).items()}
    np.savez_compressed(PIN_FILE, __host__=np.array(host_type()), **arrays)
    print(f"pinned {len(CASES)} episodes ({len(arrays)} entries) on {host_type()!r} to {PIN_FILE}")

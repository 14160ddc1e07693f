"""Where an env step's time goes: exclusive time per component, per 1 kHz tick.

``python -m benchmarks.profile_env [--decisions 60] [--repeats 3] [--seed 101] [--suite flat] [--json PATH]``
steps ``Solo12Footstep-v0`` (``decision="step"``, the env kwargs of ``--suite``: default
``flat``, the defaults; ``stones`` adds the terrain, its height scan and contacts; zero action) and times the components below with wrappers that attribute each
interval to the innermost component running (exclusive time, so the rows add up to the
whole ``env.step``). Printed: microseconds per physics tick and the share of each, medians
over ``--repeats`` rounds (this machine's speed drifts; shares drift less than times).

| component | what it is |
|---|---|
| ``physics`` | ``pybullet.stepSimulation`` |
| ``torque command`` | :meth:`envs.sim.Solo12Sim.step` around it: the torque checks and ``setJointMotorControlArray`` |
| ``state read`` | :meth:`envs.sim.Solo12Sim.state`: base and joint states from PyBullet |
| ``kinematics`` | :meth:`envs.kinematics.Kinematics.update_vector` (compiled; via ``update`` too), every tick and every preview |
| ``osqp`` | OSQP's compiled solve and update (the KKT refactorisation after the matrix values change), called from ``_Pattern.solve`` / ``update`` |
| ``mpc (python)`` | :meth:`mpc.FootstepMPC.solve` around OSQP: checks, matrix values, extraction |
| ``mpc cycle (python)`` | the controller's MPC cycle around the solve: schedule, references, footholds, swing |
| ``control law`` | the controller's 1 kHz tick around them: swing PD, Jᵀf, torque limits |
| ``env loop`` | the env's tick loop around them: events, the per-tick log |
| ``env decision`` | the rest of ``env.step``: action, observation, reward, the next decision's preview |

Everything but ``physics`` is what the throughput issue asks to cut; ``1 / share(physics)``
is the most any such cut could give.
"""

from __future__ import annotations

import contextlib
import importlib
import statistics
import time

import numpy as np

from benchmarks.common import bench_parser, write_json
from envs.footstep_env import Solo12FootstepEnv
from train.suites import suite_kwargs

__all__ = ["COMPONENTS", "profile_env", "run"]

#: (row name, owner, attribute): the timed callables, innermost first where they nest.
COMPONENTS = (
    ("physics", "pybullet", "stepSimulation"),
    ("torque command", "envs.sim:Solo12Sim", "step"),
    ("state read", "envs.sim:Solo12Sim", "state"),
    ("kinematics", "envs.kinematics:Kinematics", "update"),
    ("kinematics", "envs.kinematics:Kinematics", "update_vector"),
    ("osqp", "mpc.footstep_mpc:_Pattern", "solve"),
    ("osqp", "mpc.footstep_mpc:_Pattern", "update"),
    ("mpc (python)", "mpc.footstep_mpc:FootstepMPC", "solve"),
    ("mpc cycle (python)", "envs.controller:LocomotionController", "_mpc_cycle"),
    ("control law", "envs.controller:LocomotionController", "step"),
    ("env loop", "envs.footstep.env:Solo12FootstepEnv", "_run_ticks"),
    ("env decision", "envs.footstep.env:Solo12FootstepEnv", "step"),
)


def _owner(spec: str):
    module, _, cls = spec.partition(":")
    obj = importlib.import_module(module)
    return getattr(obj, cls) if cls else obj


class _ExclusiveTimer:
    """Accumulates, per row, the time spent in wrapped callables minus their wrapped callees."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._stack: list[list] = []          # [row, start, time of wrapped callees]

    def wrap(self, row: str, fn):
        def timed(*args, **kwargs):
            self.calls[row] = self.calls.get(row, 0) + 1
            frame = [row, time.perf_counter(), 0.0]
            self._stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                self._stack.pop()
                elapsed = time.perf_counter() - frame[1]
                self.totals[row] = self.totals.get(row, 0.0) + elapsed - frame[2]
                if self._stack:
                    self._stack[-1][2] += elapsed
        return timed

    @contextlib.contextmanager
    def installed(self):
        """The :data:`COMPONENTS` wrapped while inside; the originals put back after."""
        saved = []
        try:
            for row, spec, name in COMPONENTS:
                owner = _owner(spec)
                original = getattr(owner, name)
                saved.append((owner, name, original))
                setattr(owner, name, self.wrap(row, original))
            yield self
        finally:
            for owner, name, original in reversed(saved):
                setattr(owner, name, original)


def profile_env(decisions: int = 60, seed: int = 101, env_kwargs: dict | None = None) -> dict:
    """One round: ``decisions`` zero-action steps (a new episode, next seed, after an end).

    :param decisions: env steps timed (after 5 untimed ones).
    :param seed: seed of the first episode.
    :param env_kwargs: the env's kwargs (default: its defaults).
    :returns: ``{"ticks", "wall_s", "us_per_tick": {row: µs}, "share": {row: fraction},
        "calls": {row: count}}``.
    """
    env = Solo12FootstepEnv(**(env_kwargs or {}))
    action = np.zeros(8, dtype=np.float32)
    timer = _ExclusiveTimer()
    try:
        env.reset(seed=seed)
        for _ in range(5):                      # warm-up: MPC patterns, allocator pools
            env.step(action)
        env.reset(seed=seed)
        ticks = 0
        with timer.installed():
            wall = 0.0
            for _ in range(decisions):
                t0 = time.perf_counter()
                _, _, term, trunc, info = env.step(action)
                wall += time.perf_counter() - t0
                ticks += info["decision_ticks"]
                if term or trunc:               # resets are not in the figure: untimed
                    seed += 1
                    kept = dict(timer.totals), dict(timer.calls)
                    env.reset(seed=seed)
                    timer.totals, timer.calls = kept
    finally:
        env.close()
    rows = dict.fromkeys(row for row, _, _ in COMPONENTS)
    total = sum(timer.totals.values())
    return {"ticks": ticks, "wall_s": wall,
            "us_per_tick": {r: timer.totals.get(r, 0.0) / ticks * 1e6 for r in rows},
            "share": {r: timer.totals.get(r, 0.0) / total for r in rows},
            "calls": {r: timer.calls.get(r, 0) for r in rows}}


def run(decisions: int = 60, repeats: int = 3, seed: int = 101, env_kwargs: dict | None = None) -> dict:
    """``repeats`` rounds of :func:`profile_env`, medians per row."""
    rounds = [profile_env(decisions, seed, env_kwargs) for _ in range(repeats)]
    rows = list(rounds[0]["share"])
    med = {key: {r: statistics.median(rd[key][r] for rd in rounds) for r in rows}
           for key in ("us_per_tick", "share")}
    return {"decisions": decisions, "repeats": repeats, "seed": seed, "rounds": rounds, **med,
            "physics_ceiling": 1.0 / med["share"]["physics"]}


def main(argv=None) -> None:
    parser = bench_parser(__doc__)
    parser.add_argument("--decisions", type=int, default=60, help="env steps per round (default 60)")
    parser.add_argument("--repeats", type=int, default=3, help="rounds, medians reported (default 3)")
    parser.add_argument("--seed", type=int, default=101, help="first episode seed (default 101)")
    parser.add_argument("--suite", default="flat", help="env kwargs of this suite of train.suites (default flat)")
    args = parser.parse_args(argv)
    if args.decisions < 1 or args.repeats < 1:
        parser.error("--decisions and --repeats must be >= 1")
    try:
        env_kwargs = suite_kwargs(args.suite)
    except ValueError as exc:
        parser.error(f"--suite: {exc}")
    res = run(args.decisions, args.repeats, args.seed, env_kwargs)
    print(f"env.step on {args.suite}, zero action, decision='step': {args.decisions} decisions x {args.repeats} "
          f"rounds (medians)\n")
    print("| component | µs per tick | share |\n|---|---|---|")
    for row, us in sorted(res["us_per_tick"].items(), key=lambda kv: -kv[1]):
        print(f"| {row} | {us:.1f} | {100 * res['share'][row]:.1f} % |")
    print(f"| total | {sum(res['us_per_tick'].values()):.1f} | 100 % |")
    print(f"\nphysics is {100 * res['share']['physics']:.1f} % of the tick: cutting everything else "
          f"would make the env at most {res['physics_ceiling']:.1f}x faster")
    write_json(res, args.json)


if __name__ == "__main__":
    main()

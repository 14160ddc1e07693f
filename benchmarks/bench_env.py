"""Speed, reset hygiene and zero-action survival of ``Solo12Footstep-v0``.

``python -m benchmarks.bench_env [--seconds S] [--resets N] [--json PATH]`` measures, in one run:

* env steps per second and simulated seconds per wall second (real-time factor) for
  ``decision="step"`` and ``decision="cycle"`` (zero actions, default arguments), and their
  ratio to bare ``stepSimulation`` of the standing stock (mesh) URDF held by POSITION_CONTROL
  motors at 1 kHz on pybullet_data's ``plane.urdf`` (and, a harsher bar, on this package's
  infinite plane; :func:`benchmarks.bench_sim.bare_stepping_rtf`), and to the env's own
  physics alone: ``stepSimulation`` of the lean model on the infinite plane under torque
  control (:func:`benchmarks.bench_sim.pd_physics_rtf`, only the physics step timed), so
  that ratio is the share of an env step spent in physics; all measured alternately in the
  same run (medians of ``--repeats``);
* ``N`` (default 200; 0 skips it) resets, each followed by one step, of one env with default arguments
  and of one with ``added_mass_range=(0, 0.5)`` (the simulator is rebuilt at every reset):
  connected PyBullet clients before/after (``pybullet.getConnectionInfo``) and the growth of
  the process's resident memory (``VmRSS`` of ``/proc/self/status``), target < 50 MB.

``python -m benchmarks.bench_env --survival 50`` instead runs 50 seeded (seeds 0..49)
10 s episodes with zero actions and default arguments and reports the fraction that end
without a fall (:func:`zero_action_survival`); ``--policy heuristic`` runs the Raibert
expert of :func:`heuristic_policy` instead (a planner policy using the documented state).
"""

from __future__ import annotations

import logging
import time

import numpy as np
import pybullet as p

from benchmarks.bench_sim import BASELINES, bare_baselines, pd_physics_rtf
from benchmarks.common import bench_parser, write_json
from envs.footstep_env import Solo12FootstepEnv
from mpc.heuristic import heuristic_footholds

__all__ = ["connected_clients", "env_speed", "heuristic_policy", "reset_leak", "rss_mb", "run",
           "zero_action_survival"]

logger = logging.getLogger(__name__)


def rss_mb() -> float:
    """Resident set size of this process (MB) from ``/proc/self/status`` (Linux)."""
    with open("/proc/self/status", encoding="ascii") as handle:
        for line in handle:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("VmRSS not found in /proc/self/status")


def connected_clients(max_id: int = 1024) -> int:
    """Number of connected PyBullet physics clients of this process."""
    return sum(1 for cid in range(max_id) if p.getConnectionInfo(physicsClientId=cid)["isConnected"])


def env_speed(decision: str, sim_seconds: float = 10.0, seed: int = 0) -> dict:
    """Env steps/s and simulated s per wall s with zero actions (resets excluded).

    :param decision: ``"step"`` or ``"cycle"``.
    :param sim_seconds: simulated seconds timed (over as many episodes as needed).
    :param seed: seed of the first episode (then seed + 1, ...).
    """
    env = Solo12FootstepEnv(decision=decision)
    action = np.zeros(8, dtype=np.float32)
    steps, sim_t, wall, falls = 0, 0.0, 0.0, 0
    try:
        while sim_t < sim_seconds:
            env.reset(seed=seed)
            seed += 1
            done = False
            while not done and sim_t < sim_seconds:
                t0 = time.perf_counter()
                _, _, term, trunc, info = env.step(action)
                wall += time.perf_counter() - t0
                steps += 1
                sim_t += info["decision_ticks"] * env.controller_config.dt
                done = term or trunc
                falls += int(term)
    finally:
        env.close()
    return {"steps_per_s": steps / wall, "rtf": sim_t / wall, "steps": steps, "sim_s": sim_t,
            "wall_s": wall, "falls": falls}


def reset_leak(resets: int = 200, **env_kwargs) -> dict:
    """Clients and RSS growth over ``resets`` resets (each followed by one zero step).

    :param resets: number of timed resets (after 5 warm-up resets).
    :param env_kwargs: arguments of :class:`Solo12FootstepEnv`.
    """
    clients0 = connected_clients()
    env = Solo12FootstepEnv(**env_kwargs)
    action = np.zeros(8, dtype=np.float32)
    for seed in range(5):  # warm-up: allocator pools, lazily built MPC patterns
        env.reset(seed=seed)
        env.step(action)
    clients_open = connected_clients()
    rss0 = rss_mb()
    t0 = time.perf_counter()
    for seed in range(resets):
        env.reset(seed=1000 + seed)
        env.step(action)
    wall = time.perf_counter() - t0
    rss1 = rss_mb()
    clients_during = connected_clients()
    env.close()
    return {
        "resets": resets,
        "clients_before": clients0,
        "clients_with_env_warm": clients_open,
        "clients_after_resets": clients_during,
        "clients_after_close": connected_clients(),
        "rss_start_mb": rss0,
        "rss_end_mb": rss1,
        "rss_growth_mb": rss1 - rss0,
        "ms_per_reset_and_step": wall / resets * 1e3,
    }


def heuristic_policy(env: Solo12FootstepEnv, info: dict) -> np.ndarray:
    """A planner policy through the documented state: the controller's own Raibert +
    capture-point footholds (:func:`mpc.heuristic.heuristic_footholds`, measured velocity
    feedback) for the next decision, converted with ``footholds_to_action``.

    :param env: the unwrapped env.
    :param info: the ``info`` of the last ``reset``/``step``.
    """
    ctrl, st = env.controller, env.sim.state()
    cfg = ctrl.config
    world = heuristic_footholds(st.base_pos[:2], info["base_yaw"], st.base_lin_vel, st.base_ang_vel[2],
                                info["command_in_effect"], ctrl.shoulders_base, info["stance_duration"],
                                info["time_to_touchdown"], height=cfg.height, k=cfg.k_heuristic,
                                max_offset=cfg.max_offset)
    return env.footholds_to_action(world)


def zero_action_survival(episodes: int = 50, first_seed: int = 0, progress: bool = True,
                         policy: str = "zero", **env_kwargs) -> dict:
    """Fraction of seeded episodes (zero actions) that end without a fall.

    :param episodes: number of episodes, seeds ``first_seed .. first_seed + episodes - 1``.
    :param first_seed: first seed.
    :param progress: log one line per episode (``logging.INFO``).
    :param policy: ``"zero"`` (zero actions) or ``"heuristic"`` (:func:`heuristic_policy`).
    :param env_kwargs: arguments of :class:`Solo12FootstepEnv` (default: defaults).
    :returns: ``{"episodes", "survived", "survival_rate", "falls": [(seed, t, command)]}``.
    """
    if policy not in ("zero", "heuristic"):
        raise ValueError(f"policy must be 'zero' or 'heuristic', got {policy!r}")
    env = Solo12FootstepEnv(**env_kwargs)
    action = np.zeros(8, dtype=np.float32)
    falls = []
    wall0 = time.perf_counter()
    try:
        for seed in range(first_seed, first_seed + episodes):
            _, info = env.reset(seed=seed)
            while True:
                if policy == "heuristic":
                    action = heuristic_policy(env, info)
                _, _, term, trunc, info = env.step(action)
                if term or trunc:
                    break
            if term:
                falls.append((seed, round(info["t"], 3), [round(v, 3) for v in info["scenario"]["command"]]))
            if progress:
                state = f"fell at {info['t']:.2f} s" if term else "ok"
                logger.info("seed %3d command %s: %s", seed, np.round(info["scenario"]["command"], 2), state)
    finally:
        env.close()
    survived = episodes - len(falls)
    return {"policy": policy, "episodes": episodes, "survived": survived, "survival_rate": survived / episodes,
            "falls": falls, "wall_s": time.perf_counter() - wall0}


def run(sim_seconds: float = 10.0, resets: int = 200, repeats: int = 3) -> dict:
    """All figures except survival (see the module docstring); the speeds and both bare
    baselines are measured alternately, ``repeats`` times, and reported as medians."""
    bare = {g: [] for g in BASELINES}
    physics = []
    speeds = {"step": [], "cycle": []}
    for _ in range(repeats):
        for ground, rtf in bare_baselines().items():
            bare[ground].append(rtf)
        physics.append(pd_physics_rtf("lean", 2.0, 1))
        for decision, vals in speeds.items():
            vals.append(env_speed(decision, sim_seconds))
    out = {f"bare_rtf_{g}": float(np.median(v)) for g, v in bare.items()}
    out["physics_rtf_lean"] = float(np.median(physics))
    for decision, runs in speeds.items():
        speed = {k: float(np.median([r[k] for r in runs])) for k in ("steps_per_s", "rtf")}
        speed.update({k: runs[0][k] for k in ("steps", "sim_s", "falls")})
        for g in bare:
            speed[f"rtf_over_bare_{g}"] = speed["rtf"] / out[f"bare_rtf_{g}"]
        speed["rtf_over_physics_lean"] = speed["rtf"] / out["physics_rtf_lean"]
        out[f"speed_{decision}"] = speed
    if resets > 0:
        out["reset_leak_default"] = reset_leak(resets)
        out["reset_leak_added_mass"] = reset_leak(resets, added_mass_range=(0.0, 0.5))
    return out


def _print(res: dict) -> None:
    print(f"bare stepSimulation, stock mesh URDF standing (motors), 1 kHz: {res['bare_rtf_stock']:.2f}x "
          f"real time on plane.urdf, {res['bare_rtf_plane']:.2f}x on the infinite plane (medians)")
    print(f"the env's physics alone (lean model, infinite plane, torque control): {res['physics_rtf_lean']:.2f}x real time")
    for decision in ("step", "cycle"):
        s = res[f"speed_{decision}"]
        print(f"decision={decision:5s}: {s['steps_per_s']:8.1f} env steps/s, {s['rtf']:.2f} sim-s per wall-s "
              f"= {s['rtf_over_bare_stock']:.2f} x bare stock stepping ({s['rtf_over_bare_plane']:.2f} x on "
              f"the infinite plane; {s['steps']} steps, {s['sim_s']:.1f} sim-s, {s['falls']} falls per repeat) "
              f"= {s['rtf_over_physics_lean']:.2f} x its physics alone")
    for key, label in (("reset_leak_default", "default"), ("reset_leak_added_mass", "added_mass (0, 0.5): new simulator every reset")):
        if key not in res:
            continue
        r = res[key]
        print(f"{r['resets']} resets [{label}]: clients before {r['clients_before']}, with env "
              f"{r['clients_with_env_warm']} -> {r['clients_after_resets']} after resets, "
              f"{r['clients_after_close']} after close; RSS {r['rss_start_mb']:.1f} -> {r['rss_end_mb']:.1f} MB "
              f"(growth {r['rss_growth_mb']:+.1f} MB, target < 50); {r['ms_per_reset_and_step']:.1f} ms per reset+step")


def main(argv: list[str] | None = None) -> dict:
    """Command-line entry point.

    :param argv: arguments (default ``sys.argv[1:]``).
    """
    parser = bench_parser(__doc__)
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated s timed per decision mode")
    parser.add_argument("--resets", type=int, default=200, help="resets of the leak check (0: none)")
    parser.add_argument("--repeats", type=int, default=3, help="alternated speed/baseline repeats (medians)")
    parser.add_argument("--survival", type=int, default=0, metavar="N",
                        help="instead: zero-action survival over N seeded 10 s episodes")
    parser.add_argument("--policy", choices=("zero", "heuristic"), default="zero",
                        help="policy of the survival run (heuristic: Raibert expert via the env API)")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed of the survival run")
    args = parser.parse_args(argv)
    if args.survival:
        logging.basicConfig(level=logging.INFO, format="%(message)s")   # the per-episode progress
        res = zero_action_survival(args.survival, first_seed=args.first_seed, policy=args.policy)
        print(f"{args.policy}-policy survival: {res['survived']}/{res['episodes']} = {res['survival_rate']:.0%} "
              f"of 10 s episodes without a fall ({res['wall_s']:.0f} s wall)")
    else:
        res = run(args.seconds, args.resets, args.repeats)
        _print(res)
    return write_json(res, args.json)


if __name__ == "__main__":
    main()

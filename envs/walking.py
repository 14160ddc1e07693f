"""Closed-loop walking runs: simulator + controller, pushes, fall detection and metrics.

:func:`run_walk` is what ``solostep walk`` and the acceptance measurements call; the
Gymnasium env uses :func:`period_velocity_rmse` too. The ticks run in the env's own loop
(:mod:`envs.tick_loop`: the same push, command-change and fall-check rules); the fall
criteria are in :mod:`envs.termination`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from tqdm import tqdm

from mpc.references import rotate_xy

from .controller import ControllerConfig, LocomotionController, check_command
from .kinematics import Kinematics, rpy_from_quats
from .robot_model import STANDING_Q
from .sim import MAX_PUSH_IMPULSE, STATE_SLICES, Solo12Sim
from .terrain import make_terrain
from .tick_loop import TickLoop, event_tick
from .validation import check_scalar

#: Ticks per :meth:`TickLoop.run` call of a walk: the progress bar's unit of update.
_CHUNK_TICKS = 1000


def check_push(push) -> tuple[float, float, float]:
    """Validate a push ``(t, ix, iy)``: time >= 0 s, |impulse| <= ``MAX_PUSH_IMPULSE`` (20 N·s)."""
    values = np.asarray(push, dtype=float).reshape(-1)
    if values.size != 3 or not np.all(np.isfinite(values)):
        raise ValueError(f"push must be three finite numbers T,IX,IY, got {push!r}")
    t, ix, iy = values
    if t < 0:
        raise ValueError(f"push time must be >= 0 s, got {t}")
    if math.hypot(ix, iy) > MAX_PUSH_IMPULSE:
        raise ValueError(f"push impulse must be at most {MAX_PUSH_IMPULSE:g} N·s in magnitude, "
                         f"got {math.hypot(ix, iy):.3g}")
    return float(t), float(ix), float(iy)


def period_velocity_rmse(t, vel_h, wz, command, period, t_from):
    """RMSE of period-averaged velocities vs the command, from ``t_from`` on.

    :param t: (T,) sample times (s); :param vel_h: (T, 2) base velocity in the yaw frame;
    :param wz: (T,) yaw rate; :param command: (T, 3) command in effect;
    :param period: gait period (s) over which velocities are averaged.
    :returns: ``(vx_rmse, vy_rmse, wz_rmse, mean_velocity[3])``.
    """
    sel = t >= t_from
    if not np.any(sel):
        return float("nan"), float("nan"), float("nan"), [float("nan")] * 3
    tt = t[sel] - t_from
    bins = np.floor(tt / period + 1e-9).astype(int)
    full = bins < bins.max() if tt[-1] - bins.max() * period < period - 1e-6 else np.ones_like(bins, bool)
    if not np.any(full):
        full = np.ones_like(bins, bool)
    signals = np.column_stack([vel_h[sel], wz[sel], command[sel]])[full]
    b = bins[full]
    counts = np.bincount(b)
    ok = counts > 0
    means = np.stack([np.bincount(b, weights=signals[:, j])[ok] / counts[ok] for j in range(6)], 1)
    err = means[:, :3] - means[:, 3:]
    rmse = np.sqrt(np.mean(err ** 2, axis=0))
    mean_velocity = means[:, :3].mean(axis=0)
    return float(rmse[0]), float(rmse[1]), float(rmse[2]), mean_velocity.tolist()


@dataclass
class WalkResult:
    """Everything a walking run measured (``summary`` is the JSON of ``solostep walk``)."""

    summary: dict
    t: np.ndarray
    base_pos: np.ndarray
    vel_h: np.ndarray
    wz: np.ndarray
    command: np.ndarray
    landed: list = field(default_factory=list)
    planned: list = field(default_factory=list)
    #: the :class:`~envs.terrain.Terrain` walked on (``None``: flat ground), for the plot
    terrain: object = None


def scenario_walk_kwargs(scenario: dict) -> dict:
    """:func:`run_walk` keyword arguments that replay an env scenario
    (``info["scenario"]`` of ``Solo12Footstep-v0``): command, command changes, friction,
    added mass, pushes, joint noise and, off flat ground, the terrain."""
    kwargs = {"command": tuple(scenario["command"]), "command_changes": tuple(scenario["command_changes"]),
              "friction": float(scenario["friction"]), "added_mass": float(scenario["added_mass"]),
              "pushes": tuple(tuple(p) for p in scenario["pushes"]),
              "joint_noise": tuple(scenario["joint_noise"])}
    if scenario.get("terrain") is not None:
        kwargs["terrain"] = make_terrain(scenario["terrain"], scenario["terrain_difficulty"],
                                         scenario["terrain_seed"])
    return kwargs


def run_walk(planner: str = "heuristic", command=(0.0, 0.0, 0.0), duration: float = 10.0,
             seed: int = 0, friction: float = 0.8, pushes=(), gui: bool = False,
             collision: str = "lean", gait: str = "trot", config: ControllerConfig | None = None,
             log_every: int = 1, progress: bool = False, command_changes=(), added_mass: float = 0.0,
             joint_noise=None, terrain=None) -> WalkResult:
    """Simulate the controller for ``duration`` s and measure it.

    :param planner: ``"heuristic"`` or ``"mpc"``.
    :param command: ``(vx, vy, wz)`` in the yaw frame, ramped in over the first second.
    :param duration: simulated seconds, in (0, 600].
    :param seed: seeds the initial joint perturbation (±0.01 rad) so runs are reproducible.
    :param friction: ground friction coefficient, in (0, 5].
    :param pushes: ``(t, ix, iy)`` impulses (N·s) applied to the base on the tick
        ``round(t / dt)`` (:mod:`envs.tick_loop`, the env's rule), which must be before the end.
    :param collision: ``"lean"`` (primitive shapes, default) or ``"mesh"`` (stock URDF).
    :param config: controller configuration (``planner`` and ``gait`` override its fields).
    :param command_changes: ``(t, vx, vy, wz)`` new commands (ramped in) from the tick
        ``round(t / dt)``.
    :param log_every: keep every this many ticks' states (an integer >= 1).
    :param added_mass: mass added at the base origin (kg, in [0, 5]); the controller is not told.
    :param joint_noise: 12 initial joint offsets (rad) from the standing pose; ``None``:
        ``U(±0.01)`` drawn from ``seed``.
    :param terrain: an :class:`~envs.terrain.Terrain` to walk on (``None``: flat ground); the
        robot starts on its platform, a foot in a pit is a fall (``"pit"``). Both planners
        plan blind for now (see the hook below); ``WalkResult.terrain`` keeps it for the plot.
    """
    cmd = check_command(command)
    check_scalar("duration", duration, 0.0, 600.0, lo_open=True)
    check_scalar("friction", friction, 0.0, 5.0, lo_open=True)
    push_list = sorted(check_push(p) for p in pushes)
    cfg = replace(config or ControllerConfig(), planner=planner, gait=gait)
    n_ticks = int(round(duration / cfg.dt))
    # A push acts on tick round(t / dt) (envs.tick_loop): it must be one of the run's ticks.
    late = [p for p in push_list if event_tick(p[0], cfg.dt) > n_ticks - 1]
    if late:
        raise ValueError(f"push time must be before the end of the run (duration {duration:g} s), got {late[0][0]:g}")
    changes = sorted((float(c[0]), *check_command(c[1:])) for c in command_changes)
    check_scalar("added_mass", added_mass, 0.0, 5.0)
    if joint_noise is not None:
        noise = np.asarray(joint_noise, dtype=float)
        if noise.shape != (12,) or not np.all(np.isfinite(noise)):
            raise ValueError(f"joint_noise must be 12 finite numbers, got shape {noise.shape}")
    rng = np.random.default_rng(seed)
    sim = Solo12Sim(gui=gui, collision=collision, friction=friction, dt=cfg.dt, torque_limit=cfg.torque_limit,
                    added_mass=added_mass, terrain=terrain, visuals=gui)
    try:
        kin = Kinematics()
        # The mpc planner lands on the terrain's walkable regions; the heuristic stays blind.
        ctrl = LocomotionController(cfg, kin, terrain=terrain)
        if joint_noise is None:
            q0 = sim.reset().q + rng.uniform(-0.01, 0.01, 12)
        else:
            q0 = np.asarray(STANDING_Q) + noise
        state = sim.reset(q=q0)
        ctrl.reset(state)
        ctrl.set_command(cmd, ramp=True)
        # The state after each logged tick; the yaw-frame velocities and the commands in
        # effect are computed after the loop, vectorised (the loop itself only copies).
        loop = TickLoop(sim, ctrl, pushes=push_list, command_changes=changes, record=("next_state",),
                        log_every=log_every)
        bar = tqdm(total=n_ticks, desc=f"walk {planner}", unit="ms", mininterval=1.0) if progress else None
        logs = []
        fell, fall_time, cause = False, None, None
        wall0 = time.perf_counter()
        while loop.tick < n_ticks and not fell:
            run = loop.run(state, min(_CHUNK_TICKS, n_ticks - loop.tick))
            state = run.state
            logs.append(run.log["next_state"])
            if bar is not None:
                bar.update(run.ticks)
            if run.fallen:
                fell, fall_time, cause = True, loop.tick * cfg.dt, run.fall_cause
        wall = time.perf_counter() - wall0
        if bar is not None:
            bar.close()
        sim_time = loop.tick * cfg.dt
    finally:
        sim.close()
    states = np.concatenate(logs)
    j = len(states)
    logged = np.arange(j) * log_every                       # tick index of each sample
    t_log = logged * cfg.dt + cfg.dt                        # time after the logged step
    cmd_log = ctrl.command_at((logged + 1) * cfg.dt)        # = ctrl.current_command() then
    pos_log = states[:, STATE_SLICES["base_pos"]]
    lin_log = states[:, STATE_SLICES["base_lin_vel"]]
    wz_log = states[:, STATE_SLICES["base_ang_vel"].start + 2]
    vel_log = rotate_xy(-rpy_from_quats(states[:, STATE_SLICES["base_quat"]])[2], lin_log[:, :2])   # yaw frame
    period = cfg.n_nodes * cfg.mpc_dt
    vx_rmse, vy_rmse, wz_rmse, mean_vel = period_velocity_rmse(
        t_log, vel_log, wz_log, cmd_log, period, t_from=duration / 2)
    st = ctrl.stats
    summary = {
        "planner": planner,
        "gait": gait,
        "collision": collision,
        "command": cmd.tolist(),
        "duration": duration,
        "seed": seed,
        "friction": friction,
        "pushes": [list(p) for p in push_list],
        "fell": fell,
        "fall_time": fall_time,
        "fall_cause": cause,
        "terrain": None if terrain is None or terrain.is_flat else
        {"kind": terrain.kind, "difficulty": terrain.difficulty, "seed": terrain.seed},
        "command_changes": [list(c) for c in changes],
        "added_mass": float(added_mass),
        "vx_rmse": vx_rmse if not fell else None,
        "vy_rmse": vy_rmse if not fell else None,
        "wz_rmse": wz_rmse if not fell else None,
        "mean_velocity": mean_vel if not fell else None,
        "base_drift": float(np.linalg.norm(pos_log[-1, :2] - pos_log[0, :2])) if j else None,
        "mpc_solve_ms_median": float(np.median(st.mpc_wall_times) * 1e3) if st.mpc_wall_times else None,
        "mpc_osqp_ms_median": float(np.median(st.mpc_osqp_times) * 1e3) if st.mpc_osqp_times else None,
        "mpc_solves": st.mpc_solves,
        "mpc_failures": st.mpc_failures,
        "sqp_not_converged": st.sqp_not_converged,
        "faults": st.faults,
        "realtime_factor": sim_time / wall,
        "wall_s": wall,
    }
    return WalkResult(summary=summary, t=t_log, base_pos=pos_log, vel_h=vel_log, wz=wz_log,
                      command=cmd_log, landed=list(ctrl.landed), planned=list(ctrl.planned_log),
                      terrain=terrain)

"""Hand-written policies of the footstep env, all with SB3's ``predict`` interface.

``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``:
a single observation ``(67,)`` (``(167,)`` off flat ground) gives one action ``(8,)``; a
batch ``(n, 67)`` gives ``(n, 8)``. Planner policies (:class:`MPCExpert`,
:class:`HeuristicPolicy`, :class:`HeuristicSnapPolicy`) read the full
state, so they are built with the env they act in: a single gym env (any wrappers) or an
in-process ``DummyVecEnv`` (possibly wrapped, e.g. ``VecNormalize``), one planner per
sub-env; the observation only fixes the batch size. For a ``SubprocVecEnv`` run them per
env inside the workers (``solostep evaluate --num-workers`` does that).

Entries of feet that the next decision ignores (not in ``info["settable"]``) are set to 0
by the planner policies, so their actions are a deterministic function of the state.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import torch

from envs.controller import robot_mpc_params
from envs.footstep.observation import SCAN_OFFSETS, SCAN_SPACING, TERRAIN_OBS_SIZE
from envs.kinematics import Kinematics
from envs.validation import check_scalar
from mpc.footstep_mpc import FootstepMPC, freeze_active

from .planning import decision_context, unwrap_envs
from .scan import keep_inside, walkable_points

__all__ = ["BasePolicy", "HeuristicPolicy", "HeuristicSnapPolicy", "MPCExpert", "NominalPolicy", "PlannerPolicy",
           "RandomPolicy", "ScanSnapPolicy", "ZeroPolicy", "snap_to_regions"]


class BasePolicy:
    """SB3-style ``predict`` on single or batched observations."""

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim == 1:
            return self._act(obs[None], single=True)[0].astype(np.float32), state
        return self._act(obs, single=False).astype(np.float32), state

    def _act(self, obs: np.ndarray, single: bool) -> np.ndarray:  # (n, 67) -> (n, 8)
        raise NotImplementedError


class ZeroPolicy(BasePolicy):
    """Always the nominal footholds (action 0)."""

    def _act(self, obs, single):
        return np.zeros((obs.shape[0], 8), dtype=np.float32)


class RandomPolicy(BasePolicy):
    """Uniform actions from the action space's own seeded sampler.

    :param action_space: the env's ``Box(-1, 1, (8,))``.
    :param seed: seeds ``action_space`` (``None``: leave it as it is).
    """

    def __init__(self, action_space, seed: int | None = None):
        self.action_space = action_space
        if seed is not None:
            self.action_space.seed(seed)

    def seed_episode(self, seed: int) -> None:
        """Re-seed the sampler with an episode's seed, so that the episode's actions depend on
        its seed alone, not on the episodes drawn before it in this process (``solostep
        evaluate`` calls it at every episode, so its local workers and Ray tasks agree)."""
        self.action_space.seed(int(seed))

    def _act(self, obs, single):
        return np.stack([self.action_space.sample() for _ in range(obs.shape[0])])


class PlannerPolicy(BasePolicy):
    """A policy that computes world footholds from the full state of each env.

    :param env: a gym env or an in-process VecEnv (see the module docstring).
    """

    def __init__(self, env):
        self.env = env
        self._envs = unwrap_envs(env)
        self._kins = [Kinematics() for _ in self._envs]
        self.records: list = [None] * len(self._envs)   #: last decision record per env

    @property
    def last_record(self):
        """The record of the last decision of env 0 (single-env use)."""
        return self.records[0]

    def _act(self, obs, single):
        if obs.shape[0] != len(self._envs):
            raise ValueError(f"obs batch of {obs.shape[0]} for {len(self._envs)} env(s)")
        out = np.empty((obs.shape[0], 8), dtype=np.float32)
        for j, env in enumerate(self._envs):
            out[j] = self._plan_env(j, env)
        return out

    def _plan_env(self, j: int, env) -> np.ndarray:
        world, settable, record = self._footholds(j, env)
        action = np.clip(env.footholds_to_action(world, reference=record.get("reference")), -1.0, 1.0)
        action[~np.repeat(settable, 2)] = 0.0
        record["settable"] = settable
        self.records[j] = record
        return action

    def _footholds(self, j, env):  # -> world (4, 2), settable (4,), record dict
        # record["reference"] (optional): the (nominal, yaw) the action is expressed against
        # (Solo12FootstepEnv.footholds_to_action); default the decision's nominal.
        raise NotImplementedError

    def _heuristic(self, env, ctx) -> np.ndarray:
        """Raibert + capture-point footholds of the swinging feet at their touchdown (the
        ``planner="heuristic"`` first step), nominal for the others."""
        t_rem = np.where(ctx.swinging & (ctx.ttd > 0) & np.isfinite(ctx.ttd), ctx.ttd, 0.0)
        holds = env.controller.heuristic_footholds(ctx.x0, ctx.command, ctx.stance_duration, t_rem)
        return np.where(ctx.swinging[:, None], holds, env.nominal_footholds())


class NominalPolicy(PlannerPolicy):
    """The open-loop footholds of the commanded velocity (:meth:`Solo12FootstepEnv.command_footholds`:
    each shoulder's projection at mid-stance under the command, no velocity feedback), the
    zero action of earlier env versions; during the swing the chosen offset rides on the
    env's feedback reference like any action."""

    def _footholds(self, j, env):
        world = env.command_footholds()
        return world, env.settable_feet(), {"footholds": world.copy()}


class HeuristicPolicy(PlannerPolicy):
    """The Raibert + capture-point planner (:func:`mpc.heuristic.heuristic_footholds`) in
    the env's action space: the footholds the built-in heuristic planner would choose."""

    def _footholds(self, j, env):
        ctx = decision_context(env, self._kins[j], shift=False)
        world = self._heuristic(env, ctx)
        return world, env.settable_feet(), {"footholds": world.copy()}


def snap_to_regions(terrain, xy, margin: float = 0.02) -> np.ndarray:
    """Each point moved to the nearest point of the nearest walkable region of ``terrain``
    shrunk by ``margin`` (a point already inside one stays where it is).

    :param terrain: an :class:`envs.terrain.Terrain`; flat: ``xy`` unchanged.
    :param xy: (n, 2) world points.
    :param margin: inward shrink (m), in [0, 1]; regions it leaves empty are skipped.
    :returns: (n, 2) world points.
    """
    xy = np.asarray(xy, dtype=float)
    if terrain.is_flat:
        return xy.copy()
    # The regions are axis-aligned rectangles (Terrain.rectangles): the nearest point of a
    # shrunk one is a clip, for every point and region at once (a few hundred regions).
    rects = terrain.rectangles
    lo, hi = rects[:, :2] + margin, rects[:, 2:] - margin
    keep = np.all(lo <= hi, axis=1)
    lo, hi = lo[keep], hi[keep]
    near = np.clip(xy[:, None, :], lo, hi)                                   # (n, R, 2)
    best = np.einsum("nrj,nrj->nr", near - xy[:, None, :], near - xy[:, None, :]).argmin(axis=1)
    return near[np.arange(len(xy)), best]


class HeuristicSnapPolicy(PlannerPolicy):
    """The heuristic footholds of :class:`HeuristicPolicy`, each moved onto the nearest
    walkable region of the env's terrain (``env.terrain``) shrunk by ``margin`` so the foot
    sphere (radius 1.7 cm) stands on it (:func:`snap_to_regions`); on flat ground exactly
    :class:`HeuristicPolicy`. The snapped foothold is reached when it lies within
    ``action_scale`` of the nominal (actions are clipped to ``[-1, 1]``), and with
    ``track_nominal`` the controller adds the offset to its re-computed nominal: a
    correction at the decision, not a target the swing holds.

    :param env: a gym env or an in-process VecEnv.
    :param margin: inward shrink of the regions (m), in [0, 0.05]; ``None``: the margin the
        MPC expert lands with (the env controller's ``mpc_params.m_region``), so both
        baselines aim at the same safe area.
    """

    def __init__(self, env, margin: float | None = None):
        super().__init__(env)
        if margin is None:
            margin = self._envs[0].controller_config.mpc_params.m_region
        self.margin = check_scalar("margin", margin, 0.0, 0.05)

    def _footholds(self, j, env):
        ctx = decision_context(env, self._kins[j], shift=False)
        heuristic = self._heuristic(env, ctx)
        world = snap_to_regions(env.terrain, heuristic, self.margin)
        return world, env.settable_feet(), {"footholds": world.copy(), "heuristic": heuristic}


class ScanSnapPolicy(BasePolicy):
    """The zero action (the blind heuristic foothold) moved by the height scan alone: onto
    the walkable scan point nearest the nominal foothold, then ``margin`` inside the
    walkable points of its stone, the decode of the heatmap students
    (:attr:`agents.BCConfig.edge_margin`, :func:`agents.scan.keep_inside`). It sees what the
    students see and decodes as they do, without a network: the ablation of what their
    training adds. A foot whose scan has no walkable point keeps the nominal.

    :param action_scale: metres per action unit of the env (its ``action_scale``, default 0.1).
    :param margin: inward distance (m) in [0, ``SCAN_SPACING``]; default 0.02, the students'.
    """

    def __init__(self, action_scale: float = 0.1, margin: float = 0.02):
        self.action_scale = check_scalar("action_scale", action_scale, 0.0, 0.5, lo_open=True)
        self.margin = check_scalar("margin", margin, 0.0, SCAN_SPACING)

    def _act(self, obs, single):
        if obs.shape[1] != TERRAIN_OBS_SIZE:
            raise ValueError(f"scan-snap needs the terrain observation ({TERRAIN_OBS_SIZE},), got ({obs.shape[1]},)")
        walk = walkable_points(obs)                                              # (B, 4, G, G)
        flat = walk.reshape(*walk.shape[:2], -1)                                  # (B, 4, G²), x-major
        k = np.where(flat, (SCAN_OFFSETS ** 2).sum(axis=1), np.inf).argmin(axis=-1)
        grid = SCAN_OFFSETS / self.action_scale
        p = np.where(flat.any(axis=-1)[..., None], grid[k], 0.0)
        p = keep_inside(torch.as_tensor(p), torch.as_tensor(walk), torch.as_tensor(k),
                         self.margin / self.action_scale, SCAN_SPACING / self.action_scale)
        return p.numpy().reshape(-1, 8)


class MPCExpert(PlannerPolicy):
    """The footstep-optimising MPC (its own :class:`FootstepMPC` with the env controller's
    ``config.mpc_params``, the cost its force MPC plans with) choosing the footholds from the
    full state.

    At each decision it solves the problem the ``planner="mpc"`` controller would solve at
    the next cycle (:func:`agents.planning.decision_context`: x0, gait horizon, feet,
    anchor-corrected references, heuristic-shifted shoulders, ``feet_last`` = held targets
    when a swinging foot lands within ``t_freeze``) and takes, per foot, its first planned
    landing. A failed solve (``plan.fallback``) falls back to the heuristic footholds (moved
    onto the nearest walkable region on terrain, :func:`snap_to_regions`).

    :param env: gym env or in-process VecEnv.
    :param max_iterations: SQP iterations per decision; ``None``: 3 with
        ``decision="step"`` (the decisions are 8 cycles apart: the previous solution is
        stale, so each decision starts cold), 1 (RTI, warm-started) with ``"cycle"``.
    :param params: MPC parameters (default the env controller's ``config.mpc_params``; its
        ``sqp_fallback`` is turned off: the SQP budget per decision is fixed).
    :param refinements: with ``decision="step"``, re-plans after the first solve, each one
        RTI iteration with the feet input moved to the previous plan's landings (what the
        ``planner="mpc"`` controller does at each cycle of a swing until the target locks);
        ``None``: that controller's count, the cycles from lift-off to the lock (5 for the
        trot: 0.16 s swing, ``t_freeze`` 0.08 s, 20 ms cycles).

    The action expresses the planned landings against the nominal footholds the env's
    controller will add them to when it last updates each target
    (:meth:`Solo12FootstepEnv.nominal_along` of the plan's states), so that the targets it
    fixes are the planned ones when the base moves as planned, and the heuristic's velocity
    feedback only corrects what the plan did not predict.

    ``records[j]`` / ``last_record`` after each ``predict``: ``footholds`` (4, 2) world
    first landings planned by the MPC (NaN for a foot that does not land in the horizon),
    ``reference`` (nominal (4, 2), yaw (4,)) the actions are relative to (``None``: the
    decision's nominal, after a fallback),
    ``forces`` (4, 3) first-node forces, ``wall_time`` (s), ``osqp_iterations``,
    ``iterations``, ``fallback``, ``converged``, ``cost``, ``status``, ``settable``.
    """

    def __init__(self, env, max_iterations: int | None = None, params=None, refinements: int | None = None):
        super().__init__(env)
        # A fixed SQP budget per decision (3 cold iterations in step mode), not a convergence
        # test: keep the last iterate rather than the loop's fallback to the shifted plan.
        self._params = None if params is None else replace(params, sqp_fallback=False)
        self._mpcs: list = [None] * len(self._envs)
        self._ctrls: list = [None] * len(self._envs)
        self.max_iterations = max_iterations
        self.refinements = refinements
        self.failures = 0
        self.solves = 0

    @property
    def params(self):
        """The MPC parameters the expert plans with: ``params`` if given, else those of the
        (first) env's controller, ``sqp_fallback`` off (``dt`` and ``mass`` are set per
        episode from the controller and the robot model)."""
        return self._params_for(self._envs[0].controller_config)

    def _params_for(self, cfg):
        return self._params or replace(cfg.mpc_params, sqp_fallback=False)

    def _refinements(self, ctx, t_freeze: float) -> int:
        """Re-plans the controller makes after lift-off until the swing target locks."""
        if self.refinements is not None:
            return int(self.refinements)
        ttd = np.where(ctx.swinging & ~ctx.locked, ctx.ttd, 0.0).max()
        dt = ctx.schedule.dt
        return max(0, int(math.floor((ttd - t_freeze) / dt + 1e-9)))

    @staticmethod
    def _first_landings(plan) -> np.ndarray:
        """(4, 2) world xy of each foot's first planned landing (NaN: none in the horizon)."""
        first = np.full((4, 2), np.nan)
        landing = np.asarray(plan.landing, dtype=bool).reshape(-1, 4)
        hit = landing.any(axis=0)
        if hit.any():
            idx = landing.argmax(axis=0)
            first[hit] = plan.footholds[idx[hit], np.flatnonzero(hit)]
        return first

    def _mpc_for(self, j, env):
        ctrl = env.controller
        cfg = ctrl.config
        if self._ctrls[j] is not ctrl:
            # A new episode (the env rebuilds its controller at reset): a fresh MPC, since its
            # OSQP workspaces keep their state (iterates, rho) across solves, and reusing them
            # would make an episode depend on the episodes before it.
            self._mpcs[j] = FootstepMPC(robot_mpc_params(self._params_for(cfg), cfg.mpc_dt, self._kins[j]))
            self._ctrls[j] = ctrl
        return self._mpcs[j]

    def _footholds(self, j, env):
        mpc = self._mpc_for(j, env)
        step_mode = env.decision == "step"
        iters = self.max_iterations or (3 if step_mode else 1)
        if step_mode:
            mpc.reset()
        ctx = decision_context(env, self._kins[j], shift=True)
        t_freeze = mpc.params.t_freeze
        freeze = freeze_active(ctx.swinging, ctx.ttd, t_freeze)
        feet_last = ctx.targets if freeze else None
        # The env's walkable regions (privileged terrain, as a teacher has it; None when flat).
        regions = env.controller.regions_near(ctx.x0)
        plan = mpc.solve(ctx.x0, ctx.feet, ctx.gait, ctx.x_ref, ctx.shoulders, feet_last=feet_last,
                         max_iterations=iters, regions=regions)
        first = self._first_landings(plan)
        # The planner="mpc" controller re-plans at every cycle of a swing with the feet input
        # set to its previous target, so the step cost ‖ΔP‖² only damps changes between cycles
        # and the target converges to the optimum of the landing itself. One solve from the
        # lift-off position instead pulls every step back toward it (short steps that
        # destabilise turning walks): repeat those re-plans here, at the decision's state.
        free = ctx.swinging & ~ctx.locked
        for _ in range(self._refinements(ctx, t_freeze) if step_mode and free.any() else 0):
            if plan.fallback:
                break
            feet = np.where((free & np.isfinite(first[:, 0]))[:, None], first, ctx.feet)
            plan = mpc.solve(ctx.x0, feet, ctx.gait, ctx.x_ref, ctx.shoulders, feet_last=feet_last,
                             max_iterations=1, regions=regions)
            first = self._first_landings(plan)
        self.solves += 1
        fallback = bool(plan.fallback)
        if fallback:
            self.failures += 1
            # The heuristic footholds, on a walkable region where there is terrain.
            world = snap_to_regions(env.terrain, self._heuristic(env, ctx), mpc.params.m_region)
        else:
            world = np.where(np.isfinite(first), first, env.nominal_footholds())
        record = {
            "footholds": first,
            # Offsets against the nominal of the cycle that fixes each target, predicted along
            # the plan: against the decision's nominal, the heuristic's velocity feedback would
            # add the velocity change the plan already accounts for a second time.
            "reference": None if fallback else env.nominal_along(plan.states),
            "forces": np.asarray(plan.forces[0], dtype=float).copy() if len(plan.forces) else np.zeros((4, 3)),
            "wall_time": float(plan.wall_time),
            "osqp_iterations": int(plan.osqp_iterations),
            "iterations": int(plan.iterations),
            "fallback": fallback,
            "converged": bool(plan.converged),
            "cost": float(plan.cost) if math.isfinite(float(plan.cost)) else float("nan"),
            "status": str(plan.status),
        }
        return world, env.settable_feet(), record

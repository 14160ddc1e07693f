"""Why policies fall in ``Solo12Footstep-v0``: run a policy over seeded episodes and record
every fall, then print a table by cause.

``python -m benchmarks.fall_analysis --policy mpc --suite flat --episodes 100 --seed 0``

For every fall it records:

| field | meaning |
|-------|---------|
| ``t`` | simulated time of the fall (s) |
| ``cause`` | :func:`envs.termination.fall_cause`: ``height``, ``roll``, ``pitch`` or ``contact:<link>`` |
| ``phase`` | gait phase of the last decision, in [0, 1) of the period (from the observation) |
| ``since_push`` | seconds since the last push before the fall (``None``: no push yet) |
| ``push`` | magnitude (N·s) of that push |
| ``vs_nominal`` | largest distance (m) of a chosen foothold of the last two decisions from the nominal (the heuristic foothold, what ``solostep walk --planner heuristic`` chooses) |
| ``vs_command`` | the same against the open-loop command footholds (``env.command_footholds()``) |
| ``clipped`` | action entries clipped in the episode |
| ``expert`` | for planner policies: failed expert solves in the episode and the last status |
| ``force_mpc_failures`` | fallbacks of the env controller's force MPC in the episode |
| ``saturation`` | fraction of joint-ticks at the torque limit over the last two decisions |
| ``command`` | the command in effect at the fall |
| ``min_clearance`` | on a terrain: the smallest distance (m) of a chosen landing of the last two decisions from its stone's edge (NaN: one in a pit) |
| ``gap_width`` | on a terrain: the width (m) of the pit beside that landing (or under it), :meth:`envs.terrain.Terrain.gap_width` |
| ``scan_saw_pit`` | on a terrain: whether the foot's height scan in the observation had a pit point within ``SCAN_NEAR`` (3 cm) of that landing |
| ``pit`` | for a ``pit`` fall, how the first foot whose sole went below the tops got there (:func:`pit_entry`): ``foot``, ``t``; ``entry`` ``"stance"`` (it had landed: a slip off its stone) or ``"swing"`` (on its way: a swing through a pit, or short or long of its target); for a stance entry ``since_touchdown`` (s), ``slid`` (m, from where it landed), ``landing_error`` (m, the landing against the target the controller had locked), ``touchdown_clearance`` (m, the landing's distance from its stone's edge), ``knee_at_touchdown`` (rad, the absolute knee angle: near 0 the leg landed straight, unable to carry load) and ``knee_flipped`` (the knee bent the other way than it stands during that stance); for a swing entry ``target_clearance`` and ``vs_target`` (m, the foot against its last target) |

On a terrain every episode also counts its landings (the chosen footholds of the settable
feet): how many lie in a pit and how many within ``NEAR_EDGE`` (2 cm) of an edge (the MPC
expert keeps 4 cm, its region margin); the summary prints these shares over all episodes.

Every episode also records each push (``pushes``), from the state the decisions after it
see and the 1 kHz ticks that follow it:

| field | meaning |
|-------|---------|
| ``t``, ``impulse``, ``fatal`` | push time (s), magnitude (N·s); whether it is the last push before the episode's fall |
| ``cp_jump`` | shift (m) of the capture point ``x_cp = p_com + v·√(h/g)`` along the push, from the last decision before it to the first after it (``impulse / mass · √(h/g)`` for an instant push) |
| ``decisions`` | the first ``PUSH_DECISIONS`` (3) decisions after the push, each with, per landing foot: ``cp_excess``, how far (m) the *capture foothold* (the capture point plus the foot's standing offset, what would stop the CoM over the support) lies outside the footstep MPC's reach box about the CoM (``MPCParams.reach``); ``nominal_excess`` and ``chosen_excess``, the same for the heuristic's and the policy's foothold; ``cp_vs_nominal`` (m), the capture foothold's distance from the nominal; ``offset`` (m, yaw frame), the chosen foothold against the nominal (0 for the heuristic); ``along_push`` (m), that offset along the push; ``clipped``, whether the action box (``action_scale``) clipped it; and for the MPC expert ``fallback``, ``converged`` and ``status`` of its plan |
| ``liftoff``, ``touchdown`` | per foot, seconds from the push to its next lift-off and touchdown |
| ``landing_error`` | per touchdown within ``PUSH_WINDOW`` (0.5 s) of the push: distance (m) of the landed foot from the target the controller locked (``error``); ``vs_chosen``, from the foothold chosen at the decision; ``vs_plan``, for the MPC expert, from the landing its plan predicted |
| ``saturation`` | per leg, share of the ``PUSH_WINDOW`` ticks at the torque limit (``torque_limit``) |
| ``min_lateral_gap`` | over those ticks, the smallest lateral distance (m, yaw frame) of a left foot from the right foot at the same end (front, hind); below 0: the legs crossed |
| ``force_mpc_failures`` | fallbacks of the env controller's force MPC over those ticks |

The capture point uses the whole body's CoM velocity (its change over the last tick), not the
base velocity the controller feeds back, which a push on the base raises more at first.
:func:`summarize_pushes` aggregates the records by outcome (fatal, survived): means over the
landing feet of the decisions after each push, and the share of feet whose nominal lies more
than ``REACH_OUT`` (2 cm) outside the reach box (``nominal_beyond_reach``) with the offset
along the push on those feet and on the others (``along_push_beyond``, ``along_push_within``:
how much shorter a planner steps where the heuristic leaves the box); ``--compare OTHER.json``
(the ``--json`` of another policy on the same seeds) prints, for the seeds on which the other
walks and this one falls, the fatal push of both side by side.

``--json PATH`` writes every fall and the summary. Episodes run in ``--num-workers``
processes (:func:`train.evaluate.run_episodes`), so the figures are those of
``solostep evaluate`` on the same seeds.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict

import numpy as np

from agents.residual import ResidualWrapper
from envs.controller import robot_mpc_params
from envs.footstep.observation import scan_points
from envs.footstep_env import OBS_LAYOUT
from envs.kinematics import Kinematics, yaw_from_quat
from envs.robot_model import LEG_NAMES, STANDING_Q
from envs.termination import feet_below_ground
from mpc.references import rotate_xy
from train import evaluate       # the module, so that its run_episodes can be replaced in tests
from train.checkpoints import resolve_checkpoint
from train.checks import check_number
from train.suites import parse_env_kwargs, suite_kwargs

from .common import bench_parser, write_json

__all__ = ["NEAR_EDGE", "PUSH_DECISIONS", "PUSH_WINDOW", "REACH_OUT", "capture_point", "compare_fatal", "fall_episode",
           "main", "pit_entry", "push_records", "reach_excess", "summarize", "summarize_pushes"]

#: A landing this close (m) to its stone's edge counts as near the edge.
NEAR_EDGE = 0.02
#: Scan points this close (m) to a landing count as showing its surroundings (the nearest
#: points of the 4 cm scan grid lie within 2.8 cm of any point inside it).
SCAN_NEAR = 0.03
#: Decisions after a push whose footholds are recorded (the steps that must catch it).
PUSH_DECISIONS = 3
#: Seconds after a push over which ticks (saturation, landings, legs crossing) are recorded.
PUSH_WINDOW = 0.5
#: A heuristic foothold this far (m) outside the footstep MPC's reach box counts as beyond it.
REACH_OUT = 0.02
#: Left-right foot pairs at the same end (FL-FR, HL-HR) for the legs-crossing check.
_LATERAL_PAIRS = np.array([[0, 1], [2, 3]])


def capture_point(com_xy, v_xy, height: float, g: float = 9.81) -> np.ndarray:
    """Instantaneous capture point ``p + v·√(h/g)`` of the linear inverted pendulum (world xy).

    :param com_xy: ``(..., 2)`` CoM position (m); :param v_xy: ``(..., 2)`` CoM velocity (m/s).
    :param height: pendulum height ``h`` (m, the controller's CoM reference); :param g: gravity.
    """
    return np.asarray(com_xy, dtype=float) + np.asarray(v_xy, dtype=float) * math.sqrt(height / g)


def reach_excess(rel_xy, centre, reach) -> np.ndarray:
    """How far (m, 0 inside) each foot lies outside its reach box of the footstep MPC.

    The box is the one of :class:`mpc.FootstepMPC` (``MPCParams.reach`` = ``(rx, r_out,
    r_in)`` about ``reach_center``): ±rx along x, ``r_out`` outward, ``r_in`` toward the
    centre line, in the yaw frame about the CoM.

    :param rel_xy: ``(..., 4, 2)`` feet relative to the CoM in the yaw frame (m).
    :param centre: ``(4, 2)`` standing feet (``MPCParams.reach_center``).
    :param reach: ``(rx, r_out, r_in)`` (m).
    :returns: ``(..., 4)`` largest excess over the two axes.
    """
    rx, r_out, r_in = reach
    centre = np.asarray(centre, dtype=float)
    out = np.sign(centre[:, 1])
    box_c = centre + np.stack([np.zeros(4), out * 0.5 * (r_out - r_in)], axis=1)
    box_h = np.array([rx, 0.5 * (r_out + r_in)])
    return np.max(np.maximum(np.abs(np.asarray(rel_xy, dtype=float) - box_c) - box_h, 0.0), axis=-1)


class _TickRecorder:
    """Wraps one controller's ``step`` to keep, per 1 kHz tick, its time, torques, stance
    legs, feet (world xy and z), knee angles, CoM, base yaw and force-MPC failure count (the
    env's tick log is internal to a step and reduced to one saturation figure)."""

    def __init__(self, ctrl) -> None:
        self.ctrl, self._step = ctrl, ctrl.step
        self.t, self.tau, self.stance, self.feet, self.com, self.yaw, self.failures = [], [], [], [], [], [], []
        self.foot_z, self.knee = [], []
        ctrl.step = self

    def __call__(self, state):
        ctrl = self.ctrl
        t = ctrl.time
        tau = self._step(state)
        self.t.append(t)
        self.tau.append(tau)
        self.stance.append(ctrl.stance.copy())
        self.feet.append(ctrl.kin.foot_pos[:, :2].copy())
        self.foot_z.append(ctrl.kin.foot_pos[:, 2].copy())
        self.knee.append(state.q[2::3].copy())
        self.com.append(ctrl.kin.com[:2].copy())
        self.yaw.append(ctrl.x0[5])
        self.failures.append(ctrl.stats.mpc_failures)
        return tau

    def detach(self) -> dict:
        """Restore the controller's ``step``; returns the log as arrays."""
        self.ctrl.step = self._step
        n = len(self.t)
        return {"t": np.asarray(self.t, dtype=float), "tau": np.asarray(self.tau, dtype=float).reshape(n, 12),
                "stance": np.asarray(self.stance, dtype=bool).reshape(n, 4),
                "feet": np.asarray(self.feet, dtype=float).reshape(n, 4, 2),
                "foot_z": np.asarray(self.foot_z, dtype=float).reshape(n, 4),
                "knee": np.asarray(self.knee, dtype=float).reshape(n, 4),
                "com": np.asarray(self.com, dtype=float).reshape(n, 2),
                "yaw": np.asarray(self.yaw, dtype=float), "failures": np.asarray(self.failures, dtype=int)}


def _decision_state(u, kin: Kinematics, ticks: _TickRecorder, policy, raw_action, nominal, chosen, ttd) -> dict:
    """What a decision saw and chose: CoM, its velocity, yaw, the landing feet and their time
    to touchdown ``ttd`` (s), the nominal and chosen footholds, the action entries the box
    clipped, the expert's plan status.

    The CoM velocity is the difference of the CoM over the last tick, not the base velocity
    the controller feeds back: a push on the base moves the base faster than the legs at
    first, and the capture point is the whole body's."""
    ctrl = u.controller
    x0 = ctrl.preview(u.sim.state(), kin).x0
    v = (x0[:2] - ticks.com[-1]) / ctrl.config.dt if ticks.com else x0[6:8]
    raw = np.asarray(raw_action, dtype=float).reshape(4, 2)
    record = getattr(policy, "last_record", None) or {}
    return {"t": float(ctrl.time), "com": x0[:2].copy(), "v": v, "yaw": float(x0[5]),
            "settable": u.settable_feet().copy(), "ttd": np.asarray(ttd, dtype=float).copy(),
            "nominal": nominal, "chosen": chosen,
            "clipped": np.any(np.abs(raw) > 1.0, axis=1),
            "expert": {k: record.get(k) for k in ("fallback", "converged", "status")} if record else None,
            "planned": np.asarray(record["footholds"], dtype=float).copy() if record.get("footholds") is not None
            else None}


def push_records(pushes, decisions: list[dict], log: dict, landed: list, planned: list, *, height: float,
                 reach, reach_center, torque_limit: float, fall_t: float | None) -> list[dict]:
    """The per-push record of the module docstring.

    :param pushes: ``((t, ix, iy), ...)`` of the scenario; those after the episode's end are skipped.
    :param decisions: :func:`_decision_state` of every decision, in order.
    :param log: :meth:`_TickRecorder.detach`.
    :param landed: the controller's ``landed`` ``(t, foot, xy)``; :param planned: its
        ``planned_log`` ``(t, foot, target)`` (every cycle's target of a swinging foot).
    :param height: capture-point height (m); :param reach: ``MPCParams.reach``;
        :param reach_center: its ``reach_center`` (4, 2); :param torque_limit: N·m.
    :param fall_t: time of the fall (``None``: none); the last push before it is ``fatal``.
    """
    t_dec = np.array([d["t"] for d in decisions])
    t_end = log["t"][-1] if len(log["t"]) else 0.0
    fatal_t = max((p[0] for p in pushes if p[0] <= fall_t + 1e-9), default=None) if fall_t is not None else None
    lt = np.array([x[0] for x in landed]) if landed else np.zeros(0)
    lfoot = np.array([x[1] for x in landed], dtype=int) if landed else np.zeros(0, dtype=int)
    pt = np.array([x[0] for x in planned]) if planned else np.zeros(0)
    pfoot = np.array([x[1] for x in planned], dtype=int) if planned else np.zeros(0, dtype=int)
    out = []
    for tp, ix, iy in pushes:
        if tp > t_end:
            break
        imp = math.hypot(ix, iy)
        u_push = np.array([ix, iy]) / max(imp, 1e-12)
        # A decision at the push's tick is taken before the push acts on that tick.
        after = np.flatnonzero(t_dec > tp + 1e-9)
        before = np.flatnonzero(t_dec <= tp + 1e-9)
        rec = {"t": float(tp), "impulse": float(imp), "fatal": fatal_t is not None and abs(tp - fatal_t) < 1e-9}
        cps = [capture_point(d["com"], d["v"], height) for d in decisions]
        rec["cp_jump"] = (float(u_push @ (cps[after[0]] - cps[before[-1]]))
                          if len(after) and len(before) else None)
        rec["decisions"] = [_push_decision(decisions[k], cps[k], u_push, reach, reach_center)
                            for k in after[:PUSH_DECISIONS]]
        # Ticks of the window after the push (the recorded tick times are those of their start).
        win = (log["t"] >= tp - 1e-9) & (log["t"] < tp + PUSH_WINDOW - 1e-9)
        rec.update(_timing(log, tp))
        rec.update(_window(log, win, torque_limit))
        rec["landing_error"] = _landings(tp, decisions, t_dec, landed, lt, lfoot, planned, pt, pfoot)
        out.append(rec)
    return out


def _push_decision(d: dict, cp: np.ndarray, u_push: np.ndarray, reach, reach_center) -> dict:
    """One decision after a push: per landing foot, the capture foothold, nominal and chosen
    foothold against the reach box, the chosen offset and whether it was clipped.

    The capture foothold's excess is taken about the CoM now (its offset ``v·√(h/g)`` is what
    a foot placed there must reach); the footholds' about the CoM at their touchdown,
    predicted at constant velocity as the heuristic predicts it, since the MPC bounds a foot
    against the CoM of its stance nodes."""
    feet = np.flatnonzero(d["settable"])
    yaw, com, v = d["yaw"], d["com"], d["v"]
    centre = np.asarray(reach_center, dtype=float)
    cp_rel = rotate_xy(-yaw, cp - com) + centre                  # (4, 2) capture footholds, yaw frame
    com_td = com + d["ttd"][:, None] * v                         # (4, 2) CoM at each touchdown
    nom_rel = rotate_xy(-yaw, d["nominal"] - com_td)
    cho_rel = rotate_xy(-yaw, d["chosen"] - com_td)
    offset = d["chosen"] - d["nominal"]                          # world
    out = {"t": d["t"], "feet": feet.tolist(),
           "cp_excess": reach_excess(cp_rel, centre, reach)[feet].tolist(),
           "nominal_excess": reach_excess(nom_rel, centre, reach)[feet].tolist(),
           "chosen_excess": reach_excess(cho_rel, centre, reach)[feet].tolist(),
           # the capture foothold at touchdown (the capture point carried to it) vs the nominal
           "cp_vs_nominal": np.linalg.norm(cp_rel - nom_rel, axis=1)[feet].tolist(),
           "offset": rotate_xy(-yaw, offset)[feet].tolist(),
           "along_push": (offset @ u_push)[feet].tolist(),
           "clipped": d["clipped"][feet].tolist()}
    if d["expert"] is not None:
        out.update(d["expert"])
    return out


def _timing(log: dict, tp: float) -> dict:
    """Seconds from the push to each foot's next lift-off and touchdown (``None``: none logged)."""
    st = log["stance"]
    t = log["t"][1:]
    lift = st[:-1] & ~st[1:]                                     # (n-1, 4) transitions at the later tick
    down = ~st[:-1] & st[1:]
    res = {}
    for name, ev in (("liftoff", lift), ("touchdown", down)):
        ev = ev & (t >= tp - 1e-9)[:, None]
        first = ev.argmax(axis=0)
        res[name] = [float(t[first[i]] - tp) if ev[:, i].any() else None for i in range(4)]
    return res


def _window(log: dict, win: np.ndarray, torque_limit: float) -> dict:
    """Per-leg torque saturation, the smallest left-right foot gap and the force-MPC failures
    over the ticks ``win``."""
    if not win.any():
        return {"saturation": [0.0] * 4, "min_lateral_gap": None, "force_mpc_failures": 0}
    tau = np.abs(log["tau"][win]).reshape(-1, 4, 3)
    # scale_to_limit scales a leg as a whole: a saturated leg has its largest joint at the limit
    sat = (tau.max(axis=2) >= torque_limit - 1e-6).mean(axis=0)
    lat = rotate_xy(-log["yaw"][win][:, None], log["feet"][win])[:, :, 1]   # (n, 4) lateral, yaw frame
    gap = lat[:, _LATERAL_PAIRS[:, 0]] - lat[:, _LATERAL_PAIRS[:, 1]]
    fails = log["failures"][win]
    return {"saturation": sat.tolist(), "min_lateral_gap": float(gap.min()),
            "force_mpc_failures": int(fails[-1] - fails[0])}


def _landings(tp, decisions, t_dec, landed, lt, lfoot, planned, pt, pfoot) -> list[dict]:
    """Touchdowns within the window after a push: the landed foot against the controller's
    locked target (the last one before the touchdown) and the decision's chosen foothold."""
    out = []
    for j in np.flatnonzero((lt >= tp - 1e-9) & (lt < tp + PUSH_WINDOW)):
        foot, xy = int(lfoot[j]), landed[j][2]
        k = np.flatnonzero((pfoot == foot) & (pt < lt[j]))
        target = planned[k[-1]][2] if len(k) else None
        d = [i for i in np.flatnonzero(t_dec < lt[j]) if decisions[i]["settable"][foot]]
        chosen = decisions[d[-1]]["chosen"][foot] if d else None
        plan = decisions[d[-1]]["planned"] if d else None
        vs_plan = float(np.linalg.norm(xy - plan[foot])) if plan is not None and np.isfinite(plan[foot]).all() else None
        out.append({"t": float(lt[j] - tp), "foot": foot,
                    "error": None if target is None else float(np.linalg.norm(xy - target)),
                    "vs_chosen": None if chosen is None else float(np.linalg.norm(xy - chosen)),
                    "vs_plan": vs_plan})
    return out


def pit_entry(log: dict, landed: list, planned: list, terrain, final_feet=None) -> dict | None:
    """How the first foot that went into a pit got there (the ``pit`` record of the module
    docstring), from the 1 kHz log; ``None`` when no foot's sole went below the tops.

    :param log: :meth:`_TickRecorder.detach`; :param landed: the controller's ``landed``
        ``(t, foot, xy)``; :param planned: its ``planned_log`` ``(t, foot, target)``;
        :param terrain: the episode's :class:`envs.terrain.Terrain`; :param final_feet: (4, 3)
        the feet after the last tick (the log holds each tick's state before its physics
        step, so a foot that went in on the last tick is only there).
    """
    if final_feet is not None:   # one more row: the state after the last tick, the rest carried over
        final_feet = np.asarray(final_feet, dtype=float)
        t = log["t"]
        t_after = t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.0)
        log = dict(log, t=np.append(t, t_after),
                   foot_z=np.vstack([log["foot_z"], final_feet[None, :, 2]]),
                   feet=np.concatenate([log["feet"], final_feet[None, :, :2]]),
                   stance=np.vstack([log["stance"], log["stance"][-1:]]),
                   knee=np.vstack([log["knee"], log["knee"][-1:]]))
    below = feet_below_ground(log["foot_z"])
    rows = np.flatnonzero(below.any(axis=1))
    if not rows.size:
        return None
    k = int(rows[0])
    foot = int(np.argmax(below[k]))
    t_in = float(log["t"][k])
    xy_in = log["feet"][k, foot]
    touchdowns = [x for x in landed if x[1] == foot and x[0] <= t_in + 1e-9]
    targets = [x for x in planned if x[1] == foot and x[0] <= t_in + 1e-9]
    out = {"foot": LEG_NAMES[foot], "t": t_in,
           "entry": "stance" if log["stance"][k, foot] else "swing",
           "since_touchdown": None, "slid": None, "landing_error": None, "touchdown_clearance": None,
           "knee_at_touchdown": None, "knee_flipped": None, "target_clearance": None, "vs_target": None}
    if out["entry"] == "stance" and touchdowns:
        t_td, _, xy_td = touchdowns[-1]
        k_td = int(np.searchsorted(log["t"], t_td - 1e-9))
        locked = [x for x in targets if x[0] < t_td - 1e-9]
        knee = log["knee"][k_td:k + 1, foot]
        out.update(since_touchdown=t_in - t_td, slid=float(np.linalg.norm(xy_in - xy_td)),
                   landing_error=float(np.linalg.norm(xy_td - locked[-1][2])) if locked else None,
                   touchdown_clearance=float(terrain.edge_clearance(np.asarray(xy_td)[None])[0]),
                   knee_at_touchdown=float(abs(knee[0])),
                   # a knee that bent the other way than it stands (through the straight leg)
                   knee_flipped=bool(np.any(np.sign(knee) != np.sign(STANDING_Q[3 * foot + 2]))))
    elif targets:
        target = np.asarray(targets[-1][2])
        out.update(target_clearance=float(terrain.edge_clearance(target[None])[0]),
                   vs_target=float(np.linalg.norm(xy_in - target)))
    return out


def _push_before(pushes, t: float):
    before = [p for p in pushes if p[0] <= t + 1e-9]
    if not before:
        return None, None
    tp, ix, iy = before[-1]
    return float(t - tp), float(math.hypot(ix, iy))


def fall_episode(env, policy, seed: int) -> dict:
    """One episode of ``policy``; returns ``{"seed", "success", "mpc_failures", "fall",
    "landings", "pushes"}`` where ``fall`` is ``None`` or the fall record of the module
    docstring, ``landings`` the terrain counts (``None`` on flat ground) and ``pushes`` one push
    record (module docstring) per push before the episode's end."""
    u = env.unwrapped
    obs, info = env.reset(seed=int(seed))
    scenario = info["scenario"]
    before_fail = getattr(policy, "failures", 0)
    recent = []          # (phase, vs_nominal, vs_command, saturation, worst landing) of the last decisions
    total_clipped = 0
    terrain = None if u.terrain.is_flat else u.terrain
    landings = {"n": 0, "pit": 0, "near_edge": 0}
    # The env builds a new controller at every reset, so the wrapper never outlives the episode.
    ticks = _TickRecorder(u.controller)
    kin = Kinematics()          # the decisions' own, so that reading the state changes nothing
    decisions = []
    while True:
        nominal, command_holds = u.nominal_footholds(), u.command_footholds()
        settable = u.settable_feet()
        sin, cos = obs[OBS_LAYOUT["phase"]]
        phase = (math.atan2(sin, cos) / (2 * math.pi)) % 1.0
        action, _ = policy.predict(obs, deterministic=True)
        # a residual policy's action is the residual: the footholds are those of the env action
        env_action = env.combined_action(action) if isinstance(env, ResidualWrapper) else action
        chosen = u.action_to_footholds(env_action)
        vs_nom = float(np.max(np.linalg.norm((chosen - nominal)[settable], axis=1), initial=0.0))
        vs_cmd = float(np.max(np.linalg.norm((chosen - command_holds)[settable], axis=1), initial=0.0))
        clearance = terrain.edge_clearance(chosen[settable]) if terrain is not None else np.zeros(0)
        landings["n"] += len(clearance)
        landings["pit"] += int(np.isnan(clearance).sum())
        landings["near_edge"] += int((clearance < NEAR_EDGE).sum())   # NaN compares False
        worst = _worst_landing(obs, u, chosen, settable, clearance) if terrain is not None else None
        decisions.append(_decision_state(u, kin, ticks, policy, env_action, nominal, chosen, info["time_to_touchdown"]))
        obs, _, term, trunc, info = env.step(action)
        total_clipped = int(info["action_clipped_total"])
        recent = (recent + [(phase, vs_nom, vs_cmd, info["torque_saturation"], worst)])[-2:]
        if term or trunc:
            break
    failures = getattr(policy, "failures", 0) - before_fail
    ctrl = u.controller
    params = robot_mpc_params(ctrl.config.mpc_params, ctrl.config.mpc_dt, ctrl.kin)
    log = ticks.detach()
    pushes = push_records(scenario["pushes"], decisions, log, ctrl.landed, ctrl.planned_log,
                          height=ctrl.config.height, reach=params.reach, reach_center=params.reach_center,
                          torque_limit=ctrl.config.torque_limit, fall_t=float(info["t"]) if term else None)
    out = {"seed": int(seed), "success": not term, "mpc_failures": 0, "fall": None,
           "landings": landings if terrain is not None else None, "pushes": pushes}
    if term:
        record = getattr(policy, "last_record", None) or {}
        since, mag = _push_before(scenario["pushes"], info["t"])
        out["fall"] = {
            "seed": int(seed), "t": float(info["t"]), "cause": info["fall_cause"] or "unknown",
            "phase": round(recent[-1][0], 3), "since_push": since, "push": mag,
            "vs_nominal": max(r[1] for r in recent), "vs_command": max(r[2] for r in recent),
            "clipped": total_clipped,
            "expert": {"failures": int(failures), "status": record.get("status"),
                       "fallback": record.get("fallback")} if record else None,
            "force_mpc_failures": int(u.controller.stats.mpc_failures),
            "saturation": float(np.mean([r[3] for r in recent])),
            "command": [round(float(c), 3) for c in info["command_in_effect"]],
        }
        if terrain is not None:
            landed = [r[4] for r in recent if r[4] is not None]
            # the landing in a pit (clearance NaN) first, else the one closest to an edge
            worst = min(landed, key=lambda w: -1.0 if math.isnan(w["clearance"]) else w["clearance"], default=None)
            out["fall"]["min_clearance"] = None if worst is None else worst["clearance"]
            out["fall"]["gap_width"] = None if worst is None else float(terrain.gap_width(worst["xy"][None])[0])
            out["fall"]["scan_saw_pit"] = None if worst is None else worst["scan_saw_pit"]
            if info["fall_cause"] == "pit":
                out["fall"]["pit"] = pit_entry(log, ctrl.landed, ctrl.planned_log, terrain, u.sim.foot_positions())
    return out


def _worst_landing(obs, env, chosen, settable, clearance) -> dict | None:
    """The settable foot's landing in a pit, else the one closest to an edge (``xy``, its
    clearance), and whether the foot's scan (in ``obs``) showed a pit point near it."""
    if not settable.any():
        return None
    feet = np.flatnonzero(settable)
    k = int(np.argmin(np.where(np.isnan(clearance), -1.0, clearance)))
    foot, xy = int(feet[k]), chosen[feet[k]]
    points = scan_points(env.nominal_footholds(), yaw_from_quat(env.sim.state().base_quat))[foot]
    pit = obs[OBS_LAYOUT["height_scan"]].reshape(4, -1)[foot] < -0.5
    near = np.linalg.norm(points - xy, axis=1) < SCAN_NEAR
    return {"clearance": float(clearance[k]), "xy": xy, "scan_saw_pit": bool(np.any(pit & near))}


def summarize(falls: list[dict]) -> list[dict]:
    """One row per cause: count, mean time, share after a push, mean saturation and offsets."""
    groups = defaultdict(list)
    for f in falls:
        groups[f["cause"]].append(f)
    rows = []
    for cause, fs in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        pushed = [f for f in fs if f["since_push"] is not None and f["since_push"] < 1.0]
        rows.append({"cause": cause, "falls": len(fs), "mean_t": float(np.mean([f["t"] for f in fs])),
                     "within_1s_of_push": len(pushed), "saturation": float(np.mean([f["saturation"] for f in fs])),
                     "vs_nominal": float(np.mean([f["vs_nominal"] for f in fs])),
                     "vs_command": float(np.mean([f["vs_command"] for f in fs])),
                     "clipped": float(np.mean([f["clipped"] for f in fs]))})
    return rows


def _push_row(pushes: list[dict]) -> dict:
    """Means over pushes (and over the landing feet of their first decisions) of the figures
    of the push record."""
    dec = [d for p in pushes for d in p["decisions"]]

    def flat(key):
        return np.array([x for d in dec for x in d.get(key) or []], dtype=float)

    def mean(xs):
        xs = np.asarray([x for x in xs if x is not None], dtype=float)
        return float(xs.mean()) if xs.size else None

    cp, chosen, nominal, along = flat("cp_excess"), flat("chosen_excess"), flat("nominal_excess"), flat("along_push")
    beyond = nominal > REACH_OUT
    errors = [e["error"] for p in pushes for e in p["landing_error"]]
    gaps = [p["min_lateral_gap"] for p in pushes]
    expert = [d for d in dec if "fallback" in d]
    return {
        "pushes": len(pushes), "impulse": mean(p["impulse"] for p in pushes),
        "cp_jump": mean(p["cp_jump"] for p in pushes),
        "cp_out_of_reach": mean(cp > 0.0) if cp.size else None, "cp_excess": mean(cp),
        "nominal_excess": mean(flat("nominal_excess")), "chosen_excess": mean(chosen),
        "offset": mean(np.linalg.norm(flat("offset").reshape(-1, 2), axis=1)),
        "along_push": mean(along), "clipped": mean(flat("clipped")),
        "nominal_beyond_reach": mean(beyond) if beyond.size else None,
        "along_push_beyond": mean(along[beyond]), "along_push_within": mean(along[~beyond]),
        "landing_error": mean(errors), "landing_error_max": max((e for e in errors if e is not None), default=None),
        "landing_vs_chosen": mean(e["vs_chosen"] for p in pushes for e in p["landing_error"]),
        "landing_vs_plan": mean(e.get("vs_plan") for p in pushes for e in p["landing_error"]),
        "first_touchdown": mean(min((x for x in p["touchdown"] if x is not None), default=None) for p in pushes),
        "saturation_max_leg": mean(max(p["saturation"]) for p in pushes),
        "min_lateral_gap": mean(gaps), "crossed": mean(g < 0.0 for g in gaps if g is not None),
        "force_mpc_failures": int(sum(p["force_mpc_failures"] for p in pushes)),
        "expert_fallbacks": int(sum(bool(d["fallback"]) for d in expert)) if expert else None,
        "expert_not_converged": int(sum(not d["converged"] for d in expert)) if expert else None,
    }


def summarize_pushes(episodes: list[dict]) -> list[dict]:
    """One row per push outcome (``fatal``: the last push before a fall; ``survived``: any
    other), with :func:`_push_row`'s means."""
    pushes = [p for e in episodes for p in e.get("pushes") or []]
    rows = []
    for outcome, keep in (("fatal", True), ("survived", False)):
        group = [p for p in pushes if p["fatal"] == keep]
        if group:
            rows.append({"outcome": outcome, **_push_row(group)})
    return rows


def compare_fatal(episodes: list[dict], other: list[dict]) -> list[dict]:
    """On the seeds where ``other`` walks and ``episodes`` falls, the fatal push in both:
    one row per policy and seed (``who``: ``this`` or ``other``), :func:`_push_row` of that
    single push, the same push of the scenario in both runs.

    :param episodes: this run's episode records (``fall_episode``); :param other: another
        policy's on the same seeds.
    """
    by_seed = {e["seed"]: e for e in other}
    rows = []
    for e in episodes:
        o = by_seed.get(e["seed"])
        if o is None or e["success"] or not o["success"]:
            continue
        k = next(i for i, p in enumerate(e["pushes"]) if p["fatal"])
        for who, ep in (("this", e), ("other", o)):
            if k < len(ep["pushes"]):
                rows.append({"seed": e["seed"], "who": who, "t": ep["pushes"][k]["t"], **_push_row([ep["pushes"][k]])})
    return rows


def _table(rows: list[dict], columns: list[str]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3f}"
        return "-" if v is None else str(v)
    head = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n"
    return head + "\n".join("| " + " | ".join(fmt(r.get(c)) for c in columns) + " |" for r in rows)


def main(argv: list[str] | None = None) -> dict:
    """Command-line entry point (see the module docstring)."""
    parser = bench_parser(__doc__)
    parser.add_argument("--policy", default="mpc", choices=evaluate.POLICIES)
    parser.add_argument("--checkpoint", default=None, help="for learned policies")
    parser.add_argument("--suite", default="flat")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0, help="first seed (episode j uses seed + j)")
    parser.add_argument("--env-kwargs", default=None, help="JSON object of env kwargs over the suite's")
    parser.add_argument("--num-workers", type=int, default=2)
    parser.add_argument("--compare", default=None, metavar="OTHER.json",
                        help="the --json of another policy on the same seeds: compare the fatal pushes "
                             "of the seeds it walks and this policy falls on")
    args = parser.parse_args(argv)
    try:
        check_number("--episodes", args.episodes, 1)
        env_kwargs = suite_kwargs(args.suite, parse_env_kwargs(args.env_kwargs))
        if args.checkpoint:   # a run or baseline folder stands for its model file, as in evaluate
            args.checkpoint = str(resolve_checkpoint(args.checkpoint))
        evaluate.check_policy(args.policy, args.checkpoint)
    except (ValueError, FileNotFoundError) as exc:
        parser.exit(2, f"fall_analysis: error: {exc}\n")
    spec = {"name": args.policy, "env_kwargs": env_kwargs, "checkpoint": args.checkpoint, "seed": args.seed}
    seeds = list(range(args.seed, args.seed + args.episodes))
    eps = evaluate.run_episodes(spec, seeds, num_workers=args.num_workers, desc=f"falls {args.policy}/{args.suite}",
                       episode=fall_episode)
    falls = [e["fall"] for e in eps if e["fall"] is not None]
    rows = summarize(falls)
    n = len(eps)
    print(f"{args.policy} on {args.suite}: {n - len(falls)}/{n} episodes without a fall "
          f"(seeds {seeds[0]}–{seeds[-1]})")
    landings = None
    if eps and eps[0].get("landings") is not None:
        landings = {k: int(sum(e["landings"][k] for e in eps)) for k in ("n", "pit", "near_edge")}
        total = max(landings["n"], 1)
        print(f"landings: {landings['n']}, in a pit {landings['pit'] / total:.3f}, within {NEAR_EDGE * 100:g} cm "
              f"of an edge {landings['near_edge'] / total:.3f}")
    if falls:
        print(_table(rows, ["cause", "falls", "mean_t", "within_1s_of_push", "saturation", "vs_nominal",
                            "vs_command", "clipped"]))
        print()
        print(_table(falls, ["seed", "t", "cause", "phase", "since_push", "push", "vs_nominal", "vs_command",
                             "clipped", "force_mpc_failures", "saturation", "command"]
                     + (["min_clearance", "gap_width", "scan_saw_pit"] if landings is not None else [])))
    pits = [dict(seed=f["seed"], **f["pit"]) for f in falls if f.get("pit")]
    if pits:
        print()
        print("pit falls, the first foot below the tops:")
        print(_table(pits, ["seed", "foot", "t", "entry", "since_touchdown", "slid", "landing_error",
                            "touchdown_clearance", "knee_at_touchdown", "knee_flipped", "target_clearance",
                            "vs_target"]))
    push_rows = summarize_pushes(eps)
    cols = ["pushes", "impulse", "cp_jump", "cp_out_of_reach", "cp_excess", "nominal_excess", "chosen_excess",
            "offset", "along_push", "nominal_beyond_reach", "along_push_beyond", "along_push_within", "clipped",
            "landing_error", "landing_error_max", "landing_vs_chosen",
            "landing_vs_plan", "first_touchdown",
            "saturation_max_leg", "min_lateral_gap", "crossed", "force_mpc_failures", "expert_fallbacks",
            "expert_not_converged"]
    if push_rows:
        print()
        print(f"pushes, the first {PUSH_DECISIONS} decisions and {PUSH_WINDOW:g} s after each:")
        print(_table(push_rows, ["outcome"] + cols))
    compared = None
    if args.compare:
        with open(args.compare) as fh:
            other = json.load(fh)
        compared = compare_fatal(eps, other["per_episode"])
        print()
        print(f"fatal pushes on the seeds where {other['policy']} walks and {args.policy} falls "
              f"({len({r['seed'] for r in compared})}):")
        print(_table(compared, ["seed", "who", "t"] + cols))
    result = {"policy": args.policy, "suite": args.suite, "seeds": seeds, "episodes": n,
              "falls": falls, "by_cause": rows, "landings": landings, "pushes": push_rows, "compared": compared,
              "per_episode": [{k: e[k] for k in ("seed", "success", "pushes")} for e in eps]}
    return write_json(result, args.json)


if __name__ == "__main__":
    main()

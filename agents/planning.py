"""The state a planner needs at a decision point of :class:`envs.footstep_env.Solo12FootstepEnv`.

A decision point lies between two MPC cycles: the env's controller has not run the next
cycle yet, so its ``schedule`` still describes the node that just ended. :func:`decision_context`
rebuilds, **without touching the env's controller**, what that next cycle will see: the
advanced gait schedule, the MPC state ``x0`` (CoM, rpy, linear and angular velocity) from
the simulator state, the feet (measured for stance feet, the held targets for feet in the
air, the locked targets kept), the anchor-corrected command and the references
(``build_reference``, shoulders shifted by the velocity heuristic as the ``planner="mpc"``
controller does, see ``LocomotionController.shifted_shoulders``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from envs.controller import quat_to_rpy
from envs.kinematics import Kinematics
from mpc.references import build_reference

__all__ = ["DecisionContext", "decision_context", "unwrap_envs"]


@dataclass
class DecisionContext:
    """Inputs of the next MPC cycle (see the module docstring)."""

    x0: np.ndarray            #: (12,) com, rpy, v (world), ω (world)
    schedule: object          #: GaitSchedule at the next cycle (a copy)
    gait: np.ndarray          #: gait matrix of the horizon at the next cycle
    contacts: np.ndarray      #: (4,) contacts of the next node
    swinging: np.ndarray      #: (4,) ~contacts
    lifting: np.ndarray       #: (4,) feet lifting off at the next cycle
    locked: np.ndarray        #: (4,) targets already locked
    feet: np.ndarray          #: (4, 2) MPC feet input (locked targets kept)
    targets: np.ndarray       #: (4, 2) landing targets held by the controller now
    ttd: np.ndarray           #: (4,) time to touchdown of the swinging feet (s)
    stance_duration: np.ndarray
    command: np.ndarray       #: (3,) anchor-corrected command of the reference
    raw_command: np.ndarray   #: (3,) ramped command in effect
    x_ref: np.ndarray         #: (N+1, 12)
    shoulders: np.ndarray     #: (N+1, 4, 2), shifted (when ``shift=True``)


def unwrap_envs(env) -> list:
    """The unwrapped :class:`Solo12FootstepEnv` instances behind ``env``: a single gym env
    (any wrappers) → ``[env.unwrapped]``; an SB3 ``DummyVecEnv`` (possibly inside
    ``VecEnvWrapper``\\ s such as ``VecNormalize``) → one per sub-env. Planner policies need
    the simulator state, so a ``SubprocVecEnv`` (state in other processes) is refused: run
    planner policies per env inside the workers instead (``solostep evaluate`` does)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

    if isinstance(env, VecEnv):
        venv = env
        while isinstance(venv, VecEnvWrapper):
            venv = venv.venv
        if not isinstance(venv, DummyVecEnv):
            raise ValueError(f"planner policies need in-process envs (DummyVecEnv), got "
                             f"{type(venv).__name__}: run them per env inside the workers")
        return [e.unwrapped for e in venv.envs]
    return [env.unwrapped]


def decision_context(env, kin: Kinematics, anchor_gain: float | None = None, shift: bool = True,
                     g: float = 9.81) -> DecisionContext:
    """What the next MPC cycle of ``env`` (unwrapped) will see; ``kin`` is the caller's own
    :class:`Kinematics` (updated here). ``anchor_gain``: ``None`` = the env controller's."""
    ctrl = env.controller
    if ctrl is None:
        raise RuntimeError("call reset() first")
    cfg = ctrl.config
    state = env.sim.state()
    kin.update(state.base_pos, state.base_quat, state.q, state.base_lin_vel, state.base_ang_vel, state.dq)
    sched = copy.deepcopy(ctrl.schedule)
    if ctrl.tick > 0:
        sched.advance()
    rpy = quat_to_rpy(state.base_quat)
    x0 = np.concatenate([kin.com, rpy, state.base_lin_vel, state.base_ang_vel])
    contacts = sched.contacts_now()
    lifting = sched.liftoff_now() & ~contacts
    targets = np.array(ctrl.targets, dtype=float)
    feet = np.where(contacts[:, None], kin.foot_pos[:, :2], targets)
    locked = np.array(ctrl.locked, dtype=bool) & ~contacts & ~lifting
    feet_in = np.where(locked[:, None], targets, feet)
    raw = ctrl.current_command()
    gain = cfg.anchor_feedback if anchor_gain is None else float(anchor_gain)
    cmd = ctrl.anchor_correction(x0, raw, gain)[0]
    x_ref, shoulders = build_reference(x0[:3], x0[5], cmd, n_nodes=cfg.n_nodes, dt=cfg.mpc_dt,
                                       height=cfg.height, shoulders_base=ctrl.shoulders_base)
    if shift:
        shoulders = ctrl.shifted_shoulders(x0, cmd, x_ref, shoulders, sched.stance_duration())
    return DecisionContext(x0=x0, schedule=sched, gait=sched.matrix, contacts=contacts,
                           swinging=~contacts, lifting=lifting, locked=locked, feet=feet_in,
                           targets=targets, ttd=sched.time_to_touchdown(),
                           stance_duration=sched.stance_duration(), command=cmd, raw_command=raw,
                           x_ref=x_ref, shoulders=shoulders)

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

from dataclasses import replace

from envs.controller import CyclePreview
from envs.kinematics import Kinematics

__all__ = ["DecisionContext", "decision_context", "unwrap_envs"]

#: The inputs of the next MPC cycle (the controller's own preview).
DecisionContext = CyclePreview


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


def decision_context(env, kin: Kinematics, shift: bool = True) -> DecisionContext:
    """What the next MPC cycle of ``env`` (unwrapped) will see
    (:meth:`envs.controller.LocomotionController.preview`); ``kin`` is the caller's own
    :class:`Kinematics`. ``shift``: shoulders shifted by the velocity heuristic, as the
    ``planner="mpc"`` controller does (``LocomotionController.shifted_shoulders``)."""
    ctrl = env.controller
    if ctrl is None:
        raise RuntimeError("call reset() first")
    ctx = ctrl.preview(env.sim.state(), kin)
    if not shift:
        return ctx
    shoulders = ctrl.shifted_shoulders(ctx.x0, ctx.command, ctx.x_ref, ctx.shoulders, ctx.stance_duration)
    return replace(ctx, shoulders=shoulders)

"""The reward of ``Solo12Footstep-v0``: default weights, their check, and the raw terms
of one decision from the per-tick log of the simulation (the class docstring's table)."""

from __future__ import annotations

import numpy as np

from mpc.references import rotate_xy

from ..kinematics import rpy_from_quats
from ..validation import check_scalar

__all__ = ["DEFAULT_REWARD_WEIGHTS", "check_reward_weights", "raw_terms", "weighted_reward"]

#: Default weights of the reward terms (``reward = Σ weight · raw term``).
DEFAULT_REWARD_WEIGHTS = {
    "lin_vel": 1.0,
    "yaw_rate": 0.5,
    "alive": 0.2,
    "orientation": -2.0,
    "height": -20.0,
    "foot_slip": -0.2,
    "energy": -0.02,
    "action_rate": -0.01,
}


def check_reward_weights(reward_weights) -> dict:
    """:data:`DEFAULT_REWARD_WEIGHTS` with the overrides of ``reward_weights`` (a dict of
    known keys and finite numbers in ``[-1e6, 1e6]``, or None)."""
    weights = dict(DEFAULT_REWARD_WEIGHTS)
    if reward_weights is None:
        return weights
    if not isinstance(reward_weights, dict):
        raise ValueError(f"reward_weights must be a dict or None, got {type(reward_weights).__name__}")
    unknown = set(reward_weights) - set(weights)
    if unknown:
        raise ValueError(f"reward_weights has unknown keys {sorted(unknown, key=repr)}; known: {sorted(weights)}")
    for key, value in reward_weights.items():
        weights[key] = check_scalar(f"reward_weights[{key!r}]", value, -1e6, 1e6)
    return weights


def raw_terms(rec: dict, action: np.ndarray, prev_action: np.ndarray, fallen: bool, *,
              tracking_sigma: tuple[float, float], height_ref: float, dt: float) -> dict:
    """The raw reward terms of one decision.

    :param rec: per-tick log of the decision (``quat`` (T, 4), ``lin`` (T, 3) world base
        velocity, ``wz`` (T,), ``com_z`` (T,), ``foot_v`` (T, 4, 2), ``stance`` (T, 4) bool,
        ``power`` (T,) ``Σ|τ·q̇|`` (W), ``cmd`` (T, 3) command in effect).
    :param action: (8,) clipped action; :param prev_action: (8,) the previous one.
    :param fallen: whether the decision ended in a fall.
    :param tracking_sigma: ``(σ_lin, σ_yaw)``; :param height_ref: CoM height reference (m);
    :param dt: tick (s).
    """
    roll, pitch, yaw = rpy_from_quats(rec["quat"])
    vx, vy = rotate_xy(-yaw, rec["lin"][:, :2]).T         # yaw frame
    cmd = rec["cmd"]
    sig_lin, sig_yaw = tracking_sigma
    lin_err = (vx - cmd[:, 0]) ** 2 + (vy - cmd[:, 1]) ** 2
    yaw_err = (rec["wz"] - cmd[:, 2]) ** 2
    speed = np.sqrt((rec["foot_v"] ** 2).sum(axis=2))
    slip = (speed * rec["stance"]).sum(axis=1)
    return {
        "lin_vel": float(np.mean(np.exp(-lin_err / sig_lin))),
        "yaw_rate": float(np.mean(np.exp(-yaw_err / sig_yaw))),
        "alive": 0.0 if fallen else 1.0,
        "orientation": float(np.mean(roll ** 2 + pitch ** 2)),
        "height": float(np.mean((rec["com_z"] - height_ref) ** 2)),
        "foot_slip": float(np.mean(slip)),
        "energy": float(np.sum(rec["power"]) * dt),
        "action_rate": float(np.sum((action - prev_action.astype(np.float64)) ** 2)),
    }


def weighted_reward(raw: dict, weights: dict) -> tuple[float, dict]:
    """``(Σ weight·term, {key: weight·term})``."""
    terms = {k: weights[k] * v for k, v in raw.items()}
    return float(sum(terms.values())), terms

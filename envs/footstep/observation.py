"""The observation vector of ``Solo12Footstep-v0``: its parts as a table of named sizes
(the slices of :data:`OBS_LAYOUT` are computed from it, as Gymnasium's ``ant_v5`` does),
the bounds of the bounded parts, and the builder."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

__all__ = ["OBS_BOUNDS", "OBS_FIELDS", "OBS_LAYOUT", "OBS_SIZE", "build_observation", "observation_space"]

#: ``(name, size)`` of the observation's parts, in order (the class docstring's table).
OBS_FIELDS = (
    ("base_height", 1),   # z of base_link (world, m)
    ("gravity", 3),       # gravity direction, base frame (unit)
    ("lin_vel", 3),       # base linear velocity, base frame (m/s)
    ("ang_vel", 3),       # base angular velocity, base frame (rad/s)
    ("command", 3),       # target command (vx, vy, wz), horizontal frame
    ("q", 12),            # joint positions (rad)
    ("dq", 12),           # joint velocities (rad/s)
    ("feet", 12),         # foot positions relative to the base, base frame (m)
    ("contacts", 4),      # foot contact flags of the last physics step
    ("phase", 2),         # (sin, cos)(2π·node/N) of the next MPC cycle
    ("next_liftoff", 4),  # feet of the next lift-off event
    ("prev_action", 8),   # previous (clipped) action
)


def _layout(fields) -> dict[str, slice]:
    layout, start = {}, 0
    for name, size in fields:
        layout[name] = slice(start, start + size)
        start += size
    return layout


#: ``name -> slice`` of the observation vector.
OBS_LAYOUT = _layout(OBS_FIELDS)
#: Length of the observation vector (67).
OBS_SIZE = sum(size for _, size in OBS_FIELDS)
#: ``name -> (low, high)`` of the bounded parts (the others are unbounded).
OBS_BOUNDS = {"gravity": (-1, 1), "contacts": (0, 1), "phase": (-1, 1), "next_liftoff": (0, 1),
              "prev_action": (-1, 1)}


def observation_space() -> spaces.Box:
    """``Box(low, high, (OBS_SIZE,), float32)``: :data:`OBS_BOUNDS` where bounded, ±inf elsewhere."""
    low = np.full(OBS_SIZE, -np.inf, dtype=np.float32)
    high = np.full(OBS_SIZE, np.inf, dtype=np.float32)
    for name, (lo, hi) in OBS_BOUNDS.items():
        low[OBS_LAYOUT[name]], high[OBS_LAYOUT[name]] = lo, hi
    return spaces.Box(low, high, dtype=np.float32)


def build_observation(state, kin, command, contacts, node: int, n_nodes: int, next_liftoff,
                      prev_action) -> np.ndarray:
    """The observation of a decision point.

    :param state: :class:`envs.sim.SimState` of the decision.
    :param kin: :class:`envs.kinematics.Kinematics` updated on ``state``.
    :param command: (3,) target command.
    :param contacts: (4,) foot contact flags (``Solo12Sim.contacts().foot_contact``).
    :param node: gait node of the next MPC cycle; :param n_nodes: gait period (nodes).
    :param next_liftoff: (4,) bool, feet of the next lift-off event.
    :param prev_action: (8,) previous clipped action.
    :returns: ``(OBS_SIZE,)`` float32.
    """
    L = OBS_LAYOUT
    R = kin.rotation
    obs = np.empty(OBS_SIZE, dtype=np.float32)
    obs[L["base_height"]] = state.base_pos[2]
    obs[L["gravity"]] = np.clip(-R[2, :], -1.0, 1.0)          # Rᵀ·(0, 0, −1)
    obs[L["lin_vel"]] = state.base_lin_vel @ R
    obs[L["ang_vel"]] = state.base_ang_vel @ R
    obs[L["command"]] = command
    obs[L["q"]] = state.q
    obs[L["dq"]] = state.dq
    obs[L["feet"]] = kin.foot_pos_base().reshape(12)
    obs[L["contacts"]] = contacts
    phase = 2.0 * math.pi * node / n_nodes
    obs[L["phase"]] = (math.sin(phase), math.cos(phase))
    obs[L["next_liftoff"]] = next_liftoff
    obs[L["prev_action"]] = prev_action
    return obs

"""The observation vector of ``Solo12Footstep-v0``: its parts as a table of named sizes
(the slices of :data:`OBS_LAYOUT` are computed from it, as Gymnasium's ``ant_v5`` does),
the bounds of the bounded parts, and the builder. Off flat ground the vector gains the
height scan (:data:`TERRAIN_OBS_FIELDS`) after the 67 entries every terrain has."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from mpc.references import rotate_xy

__all__ = ["OBS_BOUNDS", "OBS_FIELDS", "OBS_LAYOUT", "OBS_SIZE", "SCAN_GRID", "SCAN_OFFSETS", "SCAN_SPACING",
           "TERRAIN_OBS_FIELDS", "TERRAIN_OBS_SIZE", "build_observation", "height_scan", "observation_space",
           "scan_points"]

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

#: Points per side of each foot's square height-scan grid, and their spacing (m): 5 × 5
#: points 4 cm apart span ±8 cm around the nominal foothold (the action reaches ±10 cm).
SCAN_GRID = 5
SCAN_SPACING = 0.04
#: (SCAN_GRID², 2) offsets of the scan points in the yaw-aligned frame (x forward, y left),
#: x-major: point ``k`` is at ``(x_i, y_j)`` with ``k = i·SCAN_GRID + j``, both increasing.
SCAN_OFFSETS = np.stack(np.meshgrid(*[SCAN_SPACING * (np.arange(SCAN_GRID) - (SCAN_GRID - 1) / 2)] * 2,
                                    indexing="ij"), axis=-1).reshape(-1, 2)

#: The parts appended off flat ground (``terrain != "flat"``).
TERRAIN_OBS_FIELDS = (
    ("height_scan", 4 * SCAN_GRID ** 2),  # ground height / pit depth around each nominal foothold
)


def _layout(fields) -> dict[str, slice]:
    layout, start = {}, 0
    for name, size in fields:
        layout[name] = slice(start, start + size)
        start += size
    return layout


#: ``name -> slice`` of the observation vector (``"height_scan"`` exists off flat ground only).
OBS_LAYOUT = _layout(OBS_FIELDS + TERRAIN_OBS_FIELDS)
#: Length of the observation vector on flat ground (67).
OBS_SIZE = sum(size for _, size in OBS_FIELDS)
#: Length of the observation vector off flat ground (167).
TERRAIN_OBS_SIZE = OBS_SIZE + sum(size for _, size in TERRAIN_OBS_FIELDS)
#: ``name -> (low, high)`` of the bounded parts (the others are unbounded).
OBS_BOUNDS = {"gravity": (-1, 1), "contacts": (0, 1), "phase": (-1, 1), "next_liftoff": (0, 1),
              "prev_action": (-1, 1), "height_scan": (-1, 0)}


def observation_space(terrain: bool = False) -> spaces.Box:
    """``Box(low, high, (n,), float32)``: :data:`OBS_BOUNDS` where bounded, ±inf elsewhere;
    ``n`` = :data:`OBS_SIZE`, or :data:`TERRAIN_OBS_SIZE` with ``terrain``."""
    n = TERRAIN_OBS_SIZE if terrain else OBS_SIZE
    low = np.full(n, -np.inf, dtype=np.float32)
    high = np.full(n, np.inf, dtype=np.float32)
    for name, (lo, hi) in OBS_BOUNDS.items():
        if OBS_LAYOUT[name].stop <= n:
            low[OBS_LAYOUT[name]], high[OBS_LAYOUT[name]] = lo, hi
    return spaces.Box(low, high, dtype=np.float32)


def scan_points(nominal, yaw: float) -> np.ndarray:
    """(4, SCAN_GRID², 2) world xy of the height-scan points: :data:`SCAN_OFFSETS` turned by
    ``yaw`` around each foot's nominal foothold (``nominal``: (4, 2))."""
    return np.asarray(nominal, dtype=float)[:, None, :] + rotate_xy(yaw, SCAN_OFFSETS)


def height_scan(terrain, nominal, yaw: float) -> np.ndarray:
    """The height scan: ``terrain.height_at`` on a :data:`SCAN_GRID` × :data:`SCAN_GRID`
    grid (:data:`SCAN_OFFSETS`, yaw-aligned) around each foot's nominal foothold, divided
    by the pit depth: 0 on a walkable top, −1 in a pit.

    :param terrain: the episode's :class:`envs.terrain.Terrain`.
    :param nominal: (4, 2) world xy nominal footholds, FL FR HL HR.
    :param yaw: base yaw (rad) of the decision.
    :returns: ``(4·SCAN_GRID²,)`` float64, foot-major, each foot's points in
        :data:`SCAN_OFFSETS` order.
    """
    return (terrain.height_at(scan_points(nominal, yaw)) / terrain.pit_depth).reshape(-1)


def build_observation(state, kin, command, contacts, node: int, n_nodes: int, next_liftoff,
                      prev_action, scan=None) -> np.ndarray:
    """The observation of a decision point.

    :param state: :class:`envs.sim.SimState` of the decision.
    :param kin: :class:`envs.kinematics.Kinematics` updated on ``state``.
    :param command: (3,) target command.
    :param contacts: (4,) foot contact flags (``Solo12Sim.contacts().foot_contact``).
    :param node: gait node of the next MPC cycle; :param n_nodes: gait period (nodes).
    :param next_liftoff: (4,) bool, feet of the next lift-off event.
    :param prev_action: (8,) previous clipped action.
    :param scan: the :func:`height_scan` off flat ground; ``None`` on flat ground.
    :returns: ``(OBS_SIZE,)`` float32, ``(TERRAIN_OBS_SIZE,)`` with a ``scan``.
    """
    L = OBS_LAYOUT
    R = kin.rotation
    obs = np.empty(OBS_SIZE if scan is None else TERRAIN_OBS_SIZE, dtype=np.float32)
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
    if scan is not None:
        obs[L["height_scan"]] = scan
    return obs

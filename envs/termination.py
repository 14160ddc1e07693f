"""When an episode ends in a fall: the project's fall criteria, one definition for the
closed-loop runs (:func:`envs.walking.run_walk`) and the Gymnasium env."""

from __future__ import annotations

import numpy as np

from .kinematics import rpy_from_quat
from .robot_model import FOOT_RADIUS
from .sim import Solo12Sim

__all__ = ["BELOW_GROUND", "FALL_HEIGHT", "FALL_TILT", "fall_cause", "feet_below_ground", "is_fallen"]

#: Base height (m) and |roll|, |pitch| (rad) below / beyond which the robot has fallen.
FALL_HEIGHT = 0.12
FALL_TILT = 0.6
#: A foot whose sole (the bottom of its sphere) is more than this (m) below the walkable tops
#: (z = 0) has left them for a pit: more than the sphere's 1.7 cm radius, so no top's edge
#: can still carry it. Off flat ground that is a fall (cause ``"pit"``).
BELOW_GROUND = 0.02


def feet_below_ground(foot_z) -> np.ndarray:
    """Whether each foot's sole is more than :data:`BELOW_GROUND` below the walkable tops.

    :param foot_z: (..., 4) world z of the foot frames (sphere centres).
    :returns: (..., 4) bool.
    """
    return np.asarray(foot_z) - FOOT_RADIUS < -BELOW_GROUND


def _in_pit(sim: Solo12Sim) -> bool:
    """A foot in a pit of the simulator's terrain (never on flat ground: nothing is read)."""
    terrain = sim.terrain
    return terrain is not None and not terrain.is_flat and bool(feet_below_ground(sim.foot_positions()[:, 2]).any())


def fall_cause(sim: Solo12Sim, base_pos: np.ndarray, base_quat: np.ndarray) -> str | None:
    """Why the robot counts as fallen, or ``None``: ``"pit"`` (off flat ground only: a foot's
    sole more than :data:`BELOW_GROUND` below the walkable tops; first, since the height,
    tilt and leg contacts that follow a foot in a pit are its consequences), ``"height"``
    (base z < 0.12 m), ``"roll"`` / ``"pitch"`` (beyond 0.6 rad), else ``"contact:<link>"``
    (a non-foot link on the ground), checked in that order."""
    if _in_pit(sim):
        return "pit"
    if base_pos[2] < FALL_HEIGHT:
        return "height"
    roll, pitch, _ = rpy_from_quat(base_quat)
    if abs(roll) > FALL_TILT:
        return "roll"
    if abs(pitch) > FALL_TILT:
        return "pitch"
    if sim.body_contact():
        links = sim.touching_links()
        return "contact:" + (links[0] if links else "body")
    return None


def is_fallen(sim: Solo12Sim, base_pos: np.ndarray, base_quat: np.ndarray) -> bool:
    """Base z < 0.12 m, |roll| or |pitch| > 0.6 rad, a non-foot link on the ground, or (off
    flat ground) a foot in a pit (see :func:`fall_cause`)."""
    if base_pos[2] < FALL_HEIGHT:
        return True
    roll, pitch, _ = rpy_from_quat(base_quat)
    if abs(roll) > FALL_TILT or abs(pitch) > FALL_TILT:
        return True
    return sim.body_contact() or _in_pit(sim)

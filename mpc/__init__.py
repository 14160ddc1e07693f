"""solostep.mpc: the footstep-optimising MPC and force MPC, gait schedule, references,
heuristic footholds, swing trajectories, foothold regions."""

try:
    # the MPC's compiled kernels (mpc/_native.c: references, footholds, swing), built by the
    # install; the robot's (kinematics, leg torques, PyBullet's state read) are envs._native
    from . import _native
except ImportError as exc:  # pragma: no cover - a source tree nobody built
    raise ImportError("mpc._native, the compiled kernels of mpc/_native.c, is not built: run "
                      "`make install` or `pip install -e .` (needs a C compiler and Python headers)") from exc
from .footstep_mpc import FootstepMPC, Plan
from .gait import (
    GAIT_NAMES,
    GaitSchedule,
    contacts_to_gait,
    gait_contacts,
    landing_feet,
    make_gait,
    roll_gait,
    validate_gait,
)
from .heuristic import FootholdHeuristic, heuristic_footholds
from .params import MPCParams
from .references import (
    SOLO12_HEIGHT,
    SOLO12_SHOULDERS,
    ReferenceHorizon,
    arc_displacement,
    build_reference,
    rotate_xy,
    yaw_rotation,
)
from .regions import point_polygon_distance, polygon_halfspaces
from .swing import SwingTrajectory

__all__ = [
    "FootholdHeuristic",
    "FootstepMPC",
    "MPCParams",
    "Plan",
    "ReferenceHorizon",
    "GAIT_NAMES",
    "GaitSchedule",
    "SOLO12_HEIGHT",
    "SOLO12_SHOULDERS",
    "SwingTrajectory",
    "arc_displacement",
    "build_reference",
    "contacts_to_gait",
    "gait_contacts",
    "heuristic_footholds",
    "landing_feet",
    "make_gait",
    "point_polygon_distance",
    "polygon_halfspaces",
    "roll_gait",
    "rotate_xy",
    "validate_gait",
    "yaw_rotation",
]

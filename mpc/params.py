"""Parameters of the footstep-optimising MPC (``docs/formulation.md`` §8, weight convention of §4)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

#: Solo-12 body-frame inertia of the QRW controller (kg·m²).
SOLO12_INERTIA = (
    (3.09249e-2, -8.00101e-7, 1.865287e-5),
    (-8.00101e-7, 5.106100e-2, 1.245813e-4),
    (1.865287e-5, 1.245813e-4, 6.939757e-2),
)
#: State weights of the QRW footstep planner, ½·w·r² convention.
QRW_W_STATE = (0.09, 0.09, 4.0, 0.81, 1.0, 0.16, 0.675, 1.2, 2.0, 0.00225, 0.0049, 0.001)
#: State weights of the force MPC that trotted in PyBullet here (``docs/robot.md``).
FORCE_MPC_W_STATE = (4.0, 4.0, 400.0, 0.0625, 0.0625, 100.0, 0.04, 0.04, 0.04, 0.0, 0.0, 0.09)


def _as_tuple(value, length: int, name: str) -> tuple:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != length:
        raise ValueError(f"MPCParams.{name} must have {length} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"MPCParams.{name} must be finite, got {arr.tolist()}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class MPCParams:
    """All parameters of :class:`mpc.FootstepMPC`.

    Defaults are the QRW values of ``docs/formulation.md`` §8. Every weight multiplies a squared residual
    as ``½·w·r²``.

    :param dt: node duration (s), > 0.
    :param mass: robot mass (kg), > 0.
    :param inertia: body-frame inertia (3×3, kg·m²), symmetric positive definite.
    :param mu: friction coefficient of the pyramid, > 0.
    :param fz_min: minimum normal force of a stance foot (N), >= 0.
    :param fz_max: maximum normal force of a stance foot (N), > fz_min.
    :param w_state: 12 state weights for ``[p, θ, v, ω]``, >= 0.
    :param w_force: weight of ``‖f_i‖²`` per stance foot, >= 0.
    :param w_friction: weight of the friction-cone penalty (``penalty`` mode), >= 0.
    :param w_shoulder: (x, y) weights of the foothold-to-shoulder residual, >= 0.
    :param w_step: weight of ``‖ΔP‖²`` on step nodes, >= 0.
    :param w_last: weight of the last-position (freeze) term, >= 0.
    :param t_freeze: freeze the first landing feet when their touchdown is closer (s), >= 0.
    :param g: gravity magnitude (m/s²), > 0.
    :param foot_z: constant height of the feet on the ground (m), used in the lever arm.
    :param friction: ``"penalty"`` (quadratic cost) or ``"constraint"`` (hard pyramid rows).
    :param optimize_footsteps: ``True``: augmented model with step nodes; ``False``: plain
        force MPC with the footholds as inputs.
    :param eps_abs: OSQP absolute tolerance, > 0.
    :param eps_rel: OSQP relative tolerance, >= 0. 1e-4: the force QP's flat directions
        (internal forces between stance feet, weighed only by ``w_force``) make ADMM slow to
        reach 1e-5 (median 150 iterations per cycle in the env's trot, 40 at 1e-4 with
        ``check_termination=5``), and a tighter solve only moves forces along them.
        :meth:`force_mpc` (``w_force`` 1e-10) keeps 1e-5. An SQP run to convergence
        (``max_iterations > 1``, ``sqp_tol`` 1e-4) needs 1e-5 too: at 1e-4 the QP noise keeps
        the step above the tolerance (5 % of the walk's problems converge in 50 iterations,
        ``python -m benchmarks.bench_mpc``); RTI and fixed budgets are unaffected.
    :param check_termination: ADMM iterations between OSQP's termination checks, >= 1
        (OSQP's default 25 lets a QP that converged at 30 run to 50).
    :param rho: OSQP's initial ADMM step size ``rho``, > 0 (adapted every 25 iterations from
        there). 0.5 rather than OSQP's 0.1: in the env's trot (ADMM iterations, which do not
        depend on the machine) the force QP took 67 → 51 on average with the zero action
        (seeds 101–104; 90th percentile 150 → 95, worst 405 → 230) and 75 → 62 under the
        expert (seeds 101–102), whose footstep solves took 50 → 44 (worst 985 → 280); the env
        steps 5 % faster. 0.3 gave the same means but made the slowest SQP of the crocoddyl
        cross-check (bounding, seed 0, no freeze term: 390 SQP iterations at 0.1) need 714.
    :param polishing: OSQP solution polishing.
    :param max_osqp_iter: OSQP iteration cap per QP.
    :param sqp_tol: SQP stops when the largest change of the primal iterate is below this.
    :param osqp_warm_start: where ADMM starts: ``"workspace"`` (OSQP's own last iterate of
        this gait pattern's workspace, one gait period ago in a periodic gait; zero on first
        use: median 25 ADMM iterations in steady trotting here) or ``"shifted"`` (the
        time-shifted previous plan, primal and dual: median 150, because the force QP is
        ill-conditioned and a shift does not carry its flat directions over). The SQP
        linearisation point is the shifted previous plan in both cases.
    :param reach: ``(rx, r_out, r_in)`` (m, each > 0): the box in which a landed foot must
        stay at every node of its planned stance, about its standing position relative to the
        CoM in the reference's yaw frame: ±rx along x, up to r_out outward and r_in inward
        (toward the centre line, where the leg would cross under the trunk) along y
        (``docs/formulation.md``, "Leg reach"); ``None``: no bound (the problem
        of §1–§10). Hard rows (linear in the states and ``dp``). Only the footstep-optimising
        MPC has it (with fixed footholds there is nothing to bound).
    :param reach_center: ``((x, y),) * 4`` centre of each foot's box (FL FR HL HR), the
        standing foot relative to the CoM in the yaw frame; :class:`mpc.FootstepMPC` requires
        it with ``reach`` (the controller sets it from the robot's kinematics, as it sets
        ``mass``).
    :param sqp_fallback: ``True``: an SQP with ``max_iterations > 1`` that does not
        converge returns the shifted previous plan (``fallback=True``) like a failed QP, as
        the controller loop uses it; ``False`` (default, for direct use): its last QP
        solution, flagged ``converged=False``.
    :param w_region: weight of the L1 slack of the foothold-region rows
        (``docs/formulation.md`` §11: cost ``w_region·s`` per row), >= 0.
    :param m_region: margin (m) by which every foothold region is shrunk so that the whole
        foot (sphere of radius 0.0171 m) stands on it, >= 0.
    :param qp_rescue: ``"clarabel"`` (default): a QP with foothold regions that OSQP leaves
        unsolved (its iteration cap) is solved again by Clarabel's interior-point method, and
        ADMM restarts from that solution; ``None``: such a QP fails like any other
        (``fallback``). Where a region and the leg's reach box overlap only in a strip a few
        cm wide, both rows are active with large multipliers and ADMM crawls (10⁴–10⁵
        iterations) where Clarabel needs about 20 (``docs/formulation.md`` §11). QPs without
        regions never take this path.
    """

    dt: float = 0.02
    mass: float = 2.50000279
    inertia: tuple = SOLO12_INERTIA
    mu: float = 0.7
    fz_min: float = 0.0
    fz_max: float = 25.0
    w_state: tuple = QRW_W_STATE
    w_force: float = 1e-4
    w_friction: float = 0.5
    w_shoulder: tuple = (0.09, 0.16)
    w_step: float = 0.64
    w_last: float = 4.0
    t_freeze: float = 0.06
    g: float = 9.81
    foot_z: float = 0.0
    friction: Literal["penalty", "constraint"] = "penalty"
    optimize_footsteps: bool = True
    eps_abs: float = 1e-5
    eps_rel: float = 1e-4
    check_termination: int = 5
    rho: float = 0.5
    polishing: bool = False
    max_osqp_iter: int = 4000
    sqp_tol: float = 1e-6
    osqp_warm_start: Literal["workspace", "shifted"] = "workspace"
    sqp_fallback: bool = False
    reach: tuple | None = None
    reach_center: tuple | None = None
    w_region: float = 1e3
    m_region: float = 0.02
    qp_rescue: Literal["clarabel"] | None = "clarabel"

    def __post_init__(self) -> None:
        inertia = np.asarray(self.inertia, dtype=float)
        if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
            raise ValueError(f"MPCParams.inertia must be a finite 3x3 matrix, got shape {inertia.shape}")
        if not np.allclose(inertia, inertia.T, atol=1e-9) or np.any(np.linalg.eigvalsh(inertia) <= 0):
            raise ValueError("MPCParams.inertia must be symmetric positive definite")
        object.__setattr__(self, "inertia", tuple(map(tuple, inertia.tolist())))
        object.__setattr__(self, "w_state", _as_tuple(self.w_state, 12, "w_state"))
        object.__setattr__(self, "w_shoulder", _as_tuple(self.w_shoulder, 2, "w_shoulder"))
        positive = {"dt": self.dt, "mass": self.mass, "mu": self.mu, "g": self.g, "eps_abs": self.eps_abs}
        for name, value in positive.items():
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"MPCParams.{name} must be > 0, got {value}")
        non_negative = {
            "fz_min": self.fz_min, "w_force": self.w_force, "w_friction": self.w_friction,
            "w_step": self.w_step, "w_last": self.w_last, "t_freeze": self.t_freeze,
            "eps_rel": self.eps_rel, "sqp_tol": self.sqp_tol, "w_region": self.w_region,
            "m_region": self.m_region,
        }
        for name, value in non_negative.items():
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"MPCParams.{name} must be >= 0, got {value}")
        if not (np.isfinite(self.fz_max) and self.fz_max > self.fz_min):
            raise ValueError(f"MPCParams.fz_max must be > fz_min ({self.fz_min}), got {self.fz_max}")
        if min(self.w_state) < 0 or min(self.w_shoulder) < 0:
            raise ValueError("MPCParams.w_state and w_shoulder must be >= 0")
        if self.friction not in ("penalty", "constraint"):
            raise ValueError(f"MPCParams.friction must be 'penalty' or 'constraint', got {self.friction!r}")
        if self.qp_rescue not in (None, "clarabel"):
            raise ValueError(f"MPCParams.qp_rescue must be 'clarabel' or None, got {self.qp_rescue!r}")
        if self.osqp_warm_start not in ("workspace", "shifted"):
            raise ValueError(f"MPCParams.osqp_warm_start must be 'workspace' or 'shifted', got {self.osqp_warm_start!r}")
        if not (np.isfinite(self.rho) and self.rho > 0):
            raise ValueError(f"MPCParams.rho must be a finite value > 0, got {self.rho}")
        if int(self.check_termination) < 1:
            raise ValueError(f"MPCParams.check_termination must be >= 1, got {self.check_termination}")
        if self.reach is not None:
            reach = _as_tuple(self.reach, 3, "reach")
            if min(reach) <= 0:
                raise ValueError(f"MPCParams.reach must be three distances > 0 (m), got {list(reach)}")
            object.__setattr__(self, "reach", reach)
        if self.reach_center is not None:
            centre = _as_tuple(self.reach_center, 8, "reach_center")
            object.__setattr__(self, "reach_center", tuple(zip(centre[0::2], centre[1::2])))
        if int(self.max_osqp_iter) < 1:
            raise ValueError(f"MPCParams.max_osqp_iter must be >= 1, got {self.max_osqp_iter}")

    # Derived arrays (cheap; computed on demand so the dataclass stays hashable and frozen).
    @property
    def inertia_matrix(self) -> np.ndarray:
        return np.asarray(self.inertia, dtype=float)

    @property
    def w_state_array(self) -> np.ndarray:
        return np.asarray(self.w_state, dtype=float)

    def friction_matrix(self) -> tuple[np.ndarray, np.ndarray]:
        """Pyramid rows ``C f <= b`` of ``docs/formulation.md`` §4 (6×3, 6)."""
        mu = self.mu
        C = np.array([
            [1.0, 0.0, -mu],
            [-1.0, 0.0, -mu],
            [0.0, 1.0, -mu],
            [0.0, -1.0, -mu],
            [0.0, 0.0, -1.0],
            [0.0, 0.0, 1.0],
        ])
        b = np.array([0.0, 0.0, 0.0, 0.0, -self.fz_min, self.fz_max])
        return C, b

    @classmethod
    def force_mpc(cls, **changes) -> "MPCParams":
        """The plain force MPC that trotted in PyBullet here (``docs/robot.md``): hard friction
        pyramid, footholds as inputs, tiny force weight."""
        # w_force 1e-10 leaves the internal forces almost free: ADMM needs eps_rel 1e-5 here
        # (at 1e-4 the heuristic planner's turning walk drifts to 0.07 m/s RMSE).
        base = dict(w_state=FORCE_MPC_W_STATE, w_force=1e-10, friction="constraint",
                    optimize_footsteps=False, eps_rel=1e-5)
        base.update(changes)
        return cls(**base)

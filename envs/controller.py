"""The locomotion controller: gait clock, references, footstep planner, force/footstep MPC,
swing trajectories and the 1 kHz low-level leg control, composed behind one facade.

:class:`LocomotionController` reads a simulator state (:class:`envs.sim.SimState`) and
returns joint torques; it does its own kinematics (pinocchio), so it could drive another
simulator. Every ``mpc_dt`` (20 ms) it runs one *MPC cycle*:

1. advance the gait clock by one node and start the swings of the feet that lift off,
2. build ``x_ref`` and the shoulder tracks from the (ramped) velocity command,
3. choose footholds: ``planner="heuristic"`` (Raibert + capture point, then the plain force
   MPC with those footholds fixed) or ``planner="mpc"`` (the footstep-optimising MPC of
   ``docs/formulation.md``, whose first step node gives the swing targets),
4. re-fit the swing polynomials of the feet in the air, unless their target is locked
   (``t_lock`` before touchdown), and keep the MPC's first forces for the stance legs.

Every 1 ms (``step``): stance legs ``τ = Jᵀ(−f − Kd_stance·v) + g(q)`` (``kd_stance``, default 8 N·s/m:
a stance foot the MPC barely loads has no friction to hold it, and the damping of its velocity
``v`` keeps it where it landed), swing legs a world-frame PD on the
swing trajectory ``τ = Jᵀ(Kp(p* − p) + Kd(v* − v)) + g(q)``, torques saturated. A fault (a
non-finite joint state or joints faster than ``fault_joint_speed``, checked every tick,
or a tilt beyond ``fault_tilt``, checked every MPC cycle)
latches a pure damping mode ``τ = −Kd_damp·q̇``, as QRW does.

The task-space PD for swing legs (rather than IK + joint PD) was chosen because it needs no
IK and its stiffness is the same in every leg configuration; QRW's ``Kp = 300 N/m``,
``Kd = 8 N·s/m`` tracked the swing to a few millimetres at walking speeds, but let the hind
feet lag at 1.0 m/s, hence 600 / 12 (``docs/robot.md``). Torques beyond the limit are
scaled per leg, not clipped per joint: each leg's ``Jᵀf`` is shrunk by the largest factor
in [0, 1] that brings its three joints within the limit, gravity compensation kept, so the
foot force keeps its direction (friction cone, moment balance), where a per-joint clip
bends it (a 2 N·s push then topples the trot). A leg whose gravity torque alone exceeds
the limit is clipped. This arithmetic, like the kinematics, is one compiled call a tick
(``envs._native.leg_torques``; numpy spent ≈ 20 µs a tick on it in call overheads).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from dataclasses import fields as dataclass_fields

import numpy as np

from mpc.footstep_mpc import FootstepMPC, Plan, freeze_active, gait_structure
from mpc.gait import GAIT_NAMES, GaitSchedule, make_gait
from mpc.heuristic import FootholdHeuristic
from mpc.params import MPCParams
from mpc.references import ReferenceHorizon, rotate_xy
from mpc.swing import SwingTrajectory

from ._native import leg_torques
from .kinematics import Kinematics, rpy_from_quat
from .sim import SimState

PLANNERS = ("heuristic", "mpc")


def quat_to_rpy(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (ZYX) of a quaternion x, y, z, w, as a (3,) array (the MPC state's;
    :func:`envs.kinematics.rpy_from_quat` on Python floats: a fifth of numpy's cost on one
    quaternion)."""
    return np.array(rpy_from_quat(q))


def check_command(command) -> np.ndarray:
    """Validate a velocity command ``(vx, vy, wz)`` (horizontal frame)."""
    cmd = np.asarray(command, dtype=float).reshape(-1)
    if cmd.size != 3 or not np.all(np.isfinite(cmd)):
        raise ValueError(f"command must be three finite numbers (vx, vy, wz), got {command!r}")
    limits = np.array(COMMAND_LIMITS)
    if np.any(np.abs(cmd) > limits):
        raise ValueError(f"command (vx, vy, wz) must lie within ±{tuple(COMMAND_LIMITS)} "
                         f"(m/s, m/s, rad/s), got {tuple(float(c) for c in cmd)}")
    return cmd


def _feet_xy(name: str, value) -> np.ndarray:
    """A finite (4, 2) float copy of ``value``, else ``ValueError`` naming ``name``."""
    xy = np.array(value, dtype=float)
    if xy.shape != (4, 2) or not np.all(np.isfinite(xy)):
        raise ValueError(f"{name} must be a finite (4, 2) array, got shape {xy.shape}")
    return xy


#: State weights of the footstep MPC (``planner="mpc"``, the env's expert, and in the env
#: also its force MPC, the same problem with the footholds fixed: ``force_params=None``):
#: the QRW weights of ``docs/formulation.md`` §8 with the xy position weight raised from 0.09 to 2, the yaw
#: weight from 0.16 to 4 and the yaw-rate weight from 0.001 to 0.1 (velocity lag and
#: turning drift otherwise exceed 0.02 m/s), and roll/pitch 0.81/1.0 → 4/5 with their rates
#: 0.0023/0.0049 → 0.05, which keep the trunk level after a push so that the next step,
#: not a tilting stance, absorbs it, and the height weight 4 → 40 (with level roll and pitch,
#: height had become the cheapest thing to give up: at 1.0 m/s the base sank to 0.17 m and
#: a knee touched the ground). The xy weight is not higher: the reference restarts
#: from the measured CoM each cycle and moves at the command, so after a push the position
#: error grows along the horizon as (v − v_cmd)·t and dominates the plan, which then asks the
#: stance legs to brake at once; at 20 the expert survived strong pushes less often than the
#: heuristic on the same cost (2.0–3.5 N·s, 60 paired episodes: mpc 0.28, zero 0.43; xy
#: weight 0: 0.47, 0.47; 2 with ``MPC_PLANNER_MU``: 0.65, 0.65). Below 2 the
#: forward walk lags beyond 0.02 m/s RMSE at 0.5–1.0 m/s. The force MPC had its own weights
#: (z 400, yaw 100, roll/pitch 0.0625); footholds chosen by the footstep MPC were then
#: executed by forces planned for another cost, and the expert fell in turning walks it
#: survives in ``walk``.
MPC_PLANNER_W_STATE = (2.0, 2.0, 40.0, 4.0, 5.0, 4.0, 0.675, 1.2, 2.0, 0.05, 0.05, 0.1)
#: Friction coefficient the footstep MPC (and the env's force MPC) plans with: below the
#: ground's (0.8 by default, 0.4–0.6 in ``low-friction``), since the torque limit (2.7 N·m)
#: bounds the horizontal force a leg can hold well before a 0.7 pyramid does, and a plan that
#: leans on friction it cannot get brakes less than it expects (2.0–3.5 N·s, 60 paired
#: episodes, xy weight 0: mpc 0.47 → 0.63, zero 0.47 → 0.62 with 0.5).
MPC_PLANNER_MU = 0.5
#: Leg reach of the footstep MPC (``MPCParams.reach``: ±x, outward, inward; m) about each
#: standing foot: ±0.15 m along x as the heuristic's clamp (``max_offset``), 0.12 m outward,
#: and only 0.04 m inward. Unbounded, a 2 N·s diagonal push made it plan a landing 0.43 m
#: from the hip, and put a hind foot under the trunk's centre line, where it slipped and the
#: trot rolled over its support diagonal.
MPC_PLANNER_REACH = (0.15, 0.12, 0.04)
#: Region margin of the footstep MPC on terrain (``MPCParams.m_region``): the foot's radius
#: (1.7 cm) plus the landing error of the swing (up to ~2–3 cm off the target). With the
#: bare 2 cm, feet landed at stone edges and slipped off (a hind shin on the edge).
MPC_PLANNER_REGION_MARGIN = 0.04

#: State weights of the heuristic planner's force MPC (``docs/robot.md``: z 400, yaw 100,
#: roll/pitch 0.0625). Weighing roll/pitch 1–4 made it recover a 2 N·s forward push at
#: touchdown but put the swing feet 2.5–3 cm off their locked targets (3 mm with these),
#: so the heuristic planner keeps them; the env's force MPC plans with the footstep MPC's
#: cost (``force_params=None``) instead.
FORCE_PLANNER_W_STATE = (4.0, 4.0, 400.0, 0.0625, 0.0625, 100.0, 0.04, 0.04, 0.04, 0.0, 0.0, 0.09)

#: How long before touchdown the heuristic planner locks a swing target (s; the env's
#: controller, whose nominal footholds zero actions and the experts' offsets build on). 0:
#: the target follows the feedback at every MPC cycle of the swing, the last one a cycle
#: (20 ms) before touchdown. Locked 0.07 s early, a push in the last third of a swing
#: landed that foot where the pre-push state had put it, and the next step came a whole
#: step later: on pushes-hard (60 paired episodes, diagnosis seeds 94000-94059) zero
#: walked 0.78 at 0.07, 0.87 at 0.03 and 0.90 at 0; the MPC expert 0.65, 0.80 and 0.93.
HEURISTIC_LOCK_TIME = 0.0

#: Largest |vx|, |vy|, |wz| accepted as a command.
COMMAND_LIMITS = (1.5, 1.0, 2.0)


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of :class:`LocomotionController` (defaults: the trot of ``docs/robot.md``).

    :param planner: ``"heuristic"`` (Raibert footholds + force MPC) or ``"mpc"`` (the
        footstep-optimising MPC chooses the footholds).
    :param gait: gait name of :func:`mpc.gait.make_gait`.
    :param n_nodes: MPC horizon and gait period in nodes.
    :param mpc_dt: node duration and MPC period (s).
    :param dt: low-level control period (s); ``mpc_dt`` must be a multiple of it.
    :param height: reference CoM height (m).
    :param kp_swing: swing-foot world PD stiffness (N/m); 600 (QRW's 300 let the hind feet
        lag and rise to 0.15 m at 1.0 m/s, landing late: a fall at 6.7 s).
    :param kd_swing: swing-foot world PD damping (N·s/m).
    :param kd_stance: damping of a stance foot's world velocity added to its MPC force
        (N·s/m, >= 0): ``f = f_mpc − kd_stance·v_foot``. A stance foot the force MPC barely
        loads has no friction to hold it and its torque law alone moves it off its stone; 8
        (default) holds it (``docs/results.md``, stance feet that slide); 0: none.
    :param apex: swing apex height (m).
    :param k_heuristic: velocity-feedback gain of the heuristic footholds (s).
    :param max_offset: clamp of the heuristic deviation from the shoulder (m).
    :param t_lock: the swing target is locked this long before touchdown (s), >= 0;
        ``None``: :data:`HEURISTIC_LOCK_TIME` (0: re-planned at every MPC cycle of the
        swing) for the heuristic, ``mpc_params.t_freeze`` for ``"mpc"``.
    :param command_ramp: time over which a new command is ramped in (s).
    :param anchor_gain: odometry feedback (1/s): an anchor integrates the command, and the
        reference velocity is the command plus ``anchor_gain`` times the anchor's offset
        from the measured CoM (and the same for yaw). It removes the slow velocity bias of
        a reference that restarts from the measured state each cycle, while a push is
        corrected gently (a stiff position reference halved the push recovery). 0 = off;
        ``None``: 1.0 for the heuristic (the env's controller: its expert and learners too),
        4.0 for ``"mpc"`` (whose turning drifts 0.03 m/s with 1.0; with the xy position
        weight of :data:`MPC_PLANNER_W_STATE` at 2, 3.0 left the combined walk 0.4, 0.2, 0.4 at
        0.0201 m/s vy RMSE, 4.0 at 0.0185).
    :param anchor_xy: bound of the anchor's offset from the measured CoM (m); beyond it the
        anchor is dragged along (e.g. after a push).
    :param anchor_yaw: the same bound for the yaw (rad).
    :param torque_limit: per-joint torque saturation (N·m).
    :param fault_tilt: |roll| or |pitch| beyond this latches damping mode (rad).
    :param fault_joint_speed: |q̇| beyond this latches damping mode (rad/s); impacts in
        PyBullet produce brief spikes above 60 rad/s, so the default only catches runaways.
    :param kd_damp: joint damping of the safety mode (N·m·s/rad).
    :param force_params: parameters of the plain force MPC (heuristic planner): the force
        MPC of ``docs/robot.md`` with :data:`FORCE_PLANNER_W_STATE`. ``None``: ``mpc_params``
        with ``optimize_footsteps=False`` (:attr:`force_mpc_params`), one cost for both
        MPCs, so that footholds chosen by the footstep MPC are executed by forces planned
        for the same cost (the Gymnasium env's default, where the MPC expert chooses them:
        with the force MPC's own cost the expert fell in turning walks it survives in
        ``walk``).
    :param mpc_params: parameters of the footstep-optimising MPC (``"mpc"`` planner): formulation
        §8 defaults with :data:`MPC_PLANNER_W_STATE`, the shoulder weights ×10 (0.9, 1.6),
        ``t_freeze`` 0.08 s, the friction pyramid as constraints and ``sqp_fallback`` (a
        non-converged SQP, with ``mpc_iterations > 1``, uses the shifted previous plan). Tried (push recovery,
        1.5/2.0 N·s lateral, 8 each): §8 weights 2/8, 0/8; shoulder ×10 8/8, 4/8 but a fall
        at 0.6 m/s; + freeze/lock 0.08 s instead of 0.06: 8/8, 2/8 and 0.6 m/s tracked;
        3 SQP iterations per cycle instead of 1: 0/8 at 1.5.
    :param mpc_iterations: SQP iterations per cycle of the footstep MPC (1 = RTI).
    :param shoulder_shift: shift the footstep MPC's shoulder references by the heuristic's
        velocity offset (as QRW does); without it the MPC recovers far fewer pushes, since
        its reference velocity is the command and it brakes with friction forces instead of
        stepping out.
    """

    planner: str = "heuristic"
    gait: str = "trot"
    n_nodes: int = 16
    mpc_dt: float = 0.02
    dt: float = 0.001
    height: float = 0.216
    kp_swing: float = 600.0
    kd_swing: float = 12.0
    kd_stance: float = 8.0
    apex: float = 0.05
    k_heuristic: float = 0.03
    max_offset: float = 0.155
    t_lock: float | None = None
    command_ramp: float = 1.0
    anchor_gain: float | None = None
    anchor_xy: float = 0.1
    anchor_yaw: float = 0.2
    torque_limit: float = 2.7
    fault_tilt: float = 1.0
    fault_joint_speed: float = 200.0
    kd_damp: float = 0.1
    force_params: MPCParams | None = field(default_factory=lambda: MPCParams.force_mpc(
        sqp_fallback=True, w_state=FORCE_PLANNER_W_STATE))
    mpc_params: MPCParams = field(default_factory=lambda: MPCParams(
        w_state=MPC_PLANNER_W_STATE, w_shoulder=(0.9, 1.6), t_freeze=0.08, friction="constraint", mu=MPC_PLANNER_MU,
        sqp_fallback=True, reach=MPC_PLANNER_REACH, m_region=MPC_PLANNER_REGION_MARGIN))
    mpc_iterations: int = 1
    shoulder_shift: bool = True

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise ValueError(f"planner must be one of {PLANNERS}, got {self.planner!r}")
        if self.gait not in GAIT_NAMES:
            raise ValueError(f"gait must be one of {GAIT_NAMES}, got {self.gait!r}")
        ratio = self.mpc_dt / self.dt
        if self.dt <= 0 or self.mpc_dt <= 0 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"mpc_dt ({self.mpc_dt}) must be a positive multiple of dt ({self.dt})")
        for name in ("height", "kp_swing", "kd_swing", "kd_stance", "torque_limit", "command_ramp"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"ControllerConfig.{name} must be finite and >= 0, got {value}")
        if self.t_lock is not None and not (np.isfinite(self.t_lock) and self.t_lock >= 0):
            raise ValueError(f"ControllerConfig.t_lock must be None or a finite number >= 0 (s), got {self.t_lock}")
        if int(self.mpc_iterations) < 1:
            raise ValueError(f"mpc_iterations must be >= 1, got {self.mpc_iterations}")

    def with_fields(self, fields) -> ControllerConfig:
        """This config with the fields of a mapping replaced (what ``--env-kwargs`` JSON can
        say): ``{"dt": 0.002, "t_lock": 0.03, "mpc_params": {"reach": [0.2, 0.16, 0.08]}}``.
        ``mpc_params`` / ``force_params`` mappings replace fields of this config's own
        parameters; where ``force_params`` is ``None``, of the default config's plain force MPC.

        :raises ValueError: naming the field, for a name the config (or :class:`MPCParams`)
            does not have, or a value its checks reject.
        """
        if not isinstance(fields, Mapping):
            raise ValueError(f"controller_config must be a mapping of ControllerConfig fields, got {fields!r}")
        names = [f.name for f in dataclass_fields(self)]
        changes = {}
        for name, value in fields.items():
            if name not in names:
                raise ValueError(f"controller_config has no field {name!r}; fields: {', '.join(names)}")
            if name in ("mpc_params", "force_params") and isinstance(value, Mapping):
                params = getattr(self, name) or getattr(type(self)(), name)   # None: the default's
                known = [f.name for f in dataclass_fields(params)]
                unknown = [k for k in value if k not in known]
                if unknown:
                    raise ValueError(f"controller_config.{name} has no field {unknown[0]!r}; fields: {', '.join(known)}")
                value = replace(params, **value)
            changes[name] = value
        return replace(self, **changes)

    @property
    def force_mpc_params(self) -> MPCParams:
        """The force MPC's parameters (``force_params``, or ``mpc_params`` with the footholds fixed)."""
        if self.force_params is not None:
            return self.force_params
        return replace(self.mpc_params, optimize_footsteps=False)

    @property
    def anchor_feedback(self) -> float:
        if self.anchor_gain is not None:
            return self.anchor_gain
        return 4.0 if self.planner == "mpc" else 1.0

    @property
    def lock_time(self) -> float:
        if self.t_lock is not None:
            return self.t_lock
        return self.mpc_params.t_freeze if self.planner == "mpc" else HEURISTIC_LOCK_TIME


def robot_mpc_params(params: MPCParams, mpc_dt: float, kin: Kinematics) -> MPCParams:
    """``params`` for this robot and loop: the node ``dt``, the model's mass and, with a reach
    bound, each foot's box centre (the standing feet, the same offsets as the shoulder
    references).

    :param params: MPC parameters; :param mpc_dt: MPC period (s); :param kin: the robot's
        :class:`Kinematics`.
    """
    changes = {"dt": mpc_dt, "mass": kin.total_mass}
    if params.reach is not None and params.reach_center is None:
        changes["reach_center"] = kin.standing_feet_base()[:, :2]
    return replace(params, **changes)


@dataclass
class CyclePreview:
    """What the next MPC cycle of a controller will see (:meth:`LocomotionController.preview`),
    computed without changing the controller: planner policies and the env read it at a
    decision point, which lies between two cycles."""

    x0: np.ndarray            #: (12,) com, rpy, v (world), ω (world)
    schedule: GaitSchedule    #: gait schedule at the next cycle (a copy)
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
    shoulders: np.ndarray     #: (N+1, 4, 2) unshifted shoulder references


@dataclass
class ControllerStats:
    """Counters and timings of a run (reset by :meth:`LocomotionController.reset`)."""

    mpc_solves: int = 0
    mpc_failures: int = 0
    sqp_not_converged: int = 0
    mpc_wall_times: list = field(default_factory=list)
    mpc_osqp_times: list = field(default_factory=list)
    faults: int = 0


class LocomotionController:
    """Gait + references + footstep planner + MPC + swing + low-level control.

    :param config: :class:`ControllerConfig`.
    :param kinematics: a :class:`envs.kinematics.Kinematics` (one is built if ``None``).
    """

    def __init__(self, config: ControllerConfig | None = None, kinematics: Kinematics | None = None,
                 terrain=None):
        self.config = config or ControllerConfig()
        self.kin = kinematics or Kinematics()
        #: :class:`envs.terrain.Terrain` whose walkable regions the ``"mpc"`` planner lands on
        #: (``None`` or flat: no foothold constraint); the heuristic planner stays blind.
        self.terrain = terrain
        cfg = self.config
        self.ticks_per_node = int(round(cfg.mpc_dt / cfg.dt))
        self.gait_period_matrix = make_gait(cfg.gait, cfg.n_nodes)
        params = cfg.mpc_params if cfg.planner == "mpc" else cfg.force_mpc_params
        self.mpc = FootstepMPC(robot_mpc_params(params, cfg.mpc_dt, self.kin))
        self.shoulders_base = self.kin.standing_feet_base()[:, :2]
        self.swing = SwingTrajectory(apex=cfg.apex)
        self.command = np.zeros(3)
        self.stats = ControllerStats()
        self._external_targets: np.ndarray | None = None
        self._external_offsets: np.ndarray | None = None
        self._steps_cache: dict = {}
        # the constant parts of the reference and of the heuristic, validated once
        self._reference_horizon = ReferenceHorizon(cfg.n_nodes, cfg.mpc_dt, cfg.height, self.shoulders_base)
        self._heuristic = FootholdHeuristic(self.shoulders_base, cfg.height, cfg.k_heuristic, cfg.max_offset,
                                            self.mpc.params.g)
        self._zeros4 = np.zeros(4)
        self._zeros4.setflags(write=False)
        self._reset_state()

    # ------------------------------------------------------------------ public API
    def reset(self, state: SimState, command=(0.0, 0.0, 0.0)) -> None:
        """Start from ``state`` (all feet on the ground) with ``command`` (applied at once)."""
        self._reset_state()
        self.command = check_command(command)
        self._cmd_from = self.command.copy()
        self._cmd_t0 = -np.inf
        self._update_kinematics(state)
        self.feet = self.kin.foot_pos[:, :2].copy()
        self.targets = self.feet.copy()
        self.foot_ground_z = self.kin.foot_pos[:, 2].copy()
        self.anchor_xy = self.kin.com[:2].copy()
        self.anchor_yaw = float(quat_to_rpy(state.base_quat)[2])

    def set_command(self, command, ramp: bool = True) -> None:
        """Change the velocity command ``(vx, vy, wz)``; ramped over ``command_ramp`` s."""
        cmd = check_command(command)
        self._cmd_from = self.current_command()
        self._cmd_t0 = self.time if ramp else -np.inf
        self.command = cmd

    def current_command(self) -> np.ndarray:
        """The ramped command in effect now."""
        ramp = self.config.command_ramp
        if ramp <= 0 or self.time - self._cmd_t0 >= ramp:
            return self.command.copy()       # the usual case, without command_at's arrays
        # one time (read every tick while a command ramps in): command_at without its arrays
        return self._ramp_blend((self.time - self._cmd_t0) / ramp)

    def command_at(self, t) -> np.ndarray:
        """The ramped command in effect at time(s) ``t`` (s) since reset, given the last
        :meth:`set_command`: ``(3,)`` for a scalar ``t``, ``(T, 3)`` for ``(T,)`` times."""
        ramp = self.config.command_ramp
        t = np.asarray(t, dtype=float)
        if ramp <= 0:
            return np.broadcast_to(self.command, t.shape + (3,)).copy()
        a = ((t - self._cmd_t0) / ramp)[..., None]
        return np.where(a >= 1.0, self.command, self._ramp_blend(a))

    def _ramp_blend(self, a):
        """The command a fraction ``a`` (< 1) into the ramp from the previous one."""
        return (1 - a) * self._cmd_from + a * self.command

    def set_footholds(self, targets: np.ndarray | None) -> None:
        """Override the world xy landing targets (4, 2) of the next swing of each foot
        (used by the Gymnasium env); ``None`` returns the choice to the planner. Locked
        targets (closer than ``t_lock`` to touchdown) are not changed."""
        if targets is None:
            self._external_targets = None
            return
        self._external_targets = _feet_xy("targets", targets)

    def set_foothold_offsets(self, offsets: np.ndarray | None) -> None:
        """Landing targets *relative to the planner's own footholds*: ``(4, 2)`` offsets in
        the horizontal frame, added at every MPC cycle (until the target locks) to the
        heuristic foothold of each swinging foot, re-computed from the measured state. The
        velocity feedback of the heuristic stays in the loop while an offset is held (the
        Gymnasium env's action reference). ``None`` returns the choice to the planner;
        :meth:`set_footholds` (absolute targets) takes precedence."""
        if offsets is None:
            self._external_offsets = None
            return
        self._external_offsets = _feet_xy("offsets", offsets)

    def preview(self, state: SimState, kin: Kinematics) -> CyclePreview:
        """What the next MPC cycle will see from ``state``, without changing the controller.

        :param state: the simulator state the next cycle will read.
        :param kin: the caller's own :class:`Kinematics` (updated on ``state``), so that the
            controller's stays as the 1 kHz loop left it.
        """
        kin.update_vector(state.vector)
        sched = self.schedule.copy()
        if self.tick > 0:
            sched.advance()
        x0 = np.concatenate([kin.com, quat_to_rpy(state.base_quat), state.base_lin_vel, state.base_ang_vel])
        contacts = sched.contacts_now()
        lifting = sched.liftoff_now() & ~contacts
        targets = np.array(self.targets, dtype=float)
        locked = np.array(self.locked, dtype=bool) & ~contacts & ~lifting
        feet = np.where(contacts[:, None], kin.foot_pos[:, :2], targets)
        feet = np.where(locked[:, None], targets, feet)
        raw = self.current_command()
        cmd = self.anchor_correction(x0, raw)[0]
        x_ref, shoulders = self._reference(x0, cmd)
        return CyclePreview(x0=x0, schedule=sched, gait=sched.matrix, contacts=contacts,
                            swinging=~contacts, lifting=lifting, locked=locked, feet=feet,
                            targets=targets, ttd=sched.time_to_touchdown(),
                            stance_duration=sched.stance_duration(), command=cmd, raw_command=raw,
                            x_ref=x_ref, shoulders=shoulders)

    def regions_near(self, x0: np.ndarray):
        """The walkable regions a footstep MPC solve from ``x0`` may land on
        (:meth:`envs.terrain.Terrain.regions_near` of the CoM; ``None`` without terrain)."""
        if self.terrain is None:
            return None
        return self.terrain.regions_near(x0[:2])

    def heuristic_footholds(self, x0: np.ndarray, cmd: np.ndarray, t_stance: np.ndarray,
                            t_remaining: np.ndarray) -> np.ndarray:
        """The heuristic planner's world footholds (4, 2) from the centroidal state ``x0``
        under the (anchor-corrected) command ``cmd``, landing after ``t_remaining`` (4,) s and
        standing ``t_stance`` (4,) s: what ``planner="heuristic"`` targets, and the reference of
        :meth:`set_foothold_offsets`."""
        return self._footholds(x0, cmd, t_stance, t_remaining)

    def step(self, state: SimState) -> np.ndarray:
        """One low-level tick: returns the 12 joint torques for the next ``dt``."""
        cfg = self.config
        j = self.tick % self.ticks_per_node
        if j == 0:
            self._mpc_cycle(state)
        else:
            self._update_kinematics(state)
        self.tick += 1
        self.time = self.tick * cfg.dt
        # On Python floats (a third of numpy's cost on 12 values); max() can skip a NaN, the
        # sum cannot, so the test catches both a NaN and a runaway joint.
        dq = state.dq.tolist()
        if self.fault or not (max(map(abs, dq)) <= cfg.fault_joint_speed and math.isfinite(sum(dq))):
            if not self.fault:
                self.fault = True
                self.stats.faults += 1
            return np.clip(-cfg.kd_damp * np.nan_to_num(state.dq), -cfg.torque_limit, cfg.torque_limit)
        kin = self.kin
        # Stance rows take the MPC force (negated once per cycle, see _mpc_cycle), swing rows
        # the PD on this tick's swing reference; then Jᵢᵀfᵢ + g per leg, scaled to the limit.
        return leg_torques(kin.foot_pos, kin.foot_vel, kin.leg_jacobians, kin.gravity,
                           self._node_swing_pos[j], self._node_swing_vel[j], self._stance_force_cmd,
                           self.stance, cfg.kp_swing, cfg.kd_swing, cfg.torque_limit, cfg.kd_stance)

    # ------------------------------------------------------------------ internals
    def _reset_state(self) -> None:
        self.tick = 0
        self.time = 0.0
        self.fault = False
        self.schedule = GaitSchedule(self.gait_period_matrix, dt=self.config.mpc_dt)
        self.mpc.reset()
        self.stats = ControllerStats()
        self.stance = np.ones(4, dtype=bool)
        self.stance_forces = np.zeros((4, 3))
        self._set_stance_cmd()
        self._node_swing_pos = np.zeros((self.ticks_per_node, 4, 3))
        self._node_swing_vel = np.zeros((self.ticks_per_node, 4, 3))
        self.locked = np.zeros(4, dtype=bool)
        self.plan: Plan | None = None
        self.x0 = np.zeros(12)
        self.x_ref = None
        self.shoulders = None
        self.landed = []        # (time, foot, xy) of every touchdown, for plots and metrics
        self.planned_log = []   # (time, foot, xy) of every cycle's target of a swinging foot

    def _set_stance_cmd(self) -> None:
        """Per-cycle operand of the 1 kHz stance rows: ``-stance_forces``."""
        self._stance_force_cmd = -self.stance_forces

    def _update_kinematics(self, s: SimState) -> None:
        self.kin.update_vector(s.vector)

    def _mpc_cycle(self, state: SimState) -> None:
        cfg, kin, sched = self.config, self.kin, self.schedule
        if self.tick > 0:
            sched.advance()
        self._update_kinematics(state)
        roll, pitch, yaw = rpy_from_quat(state.base_quat)
        x0 = np.concatenate([kin.com, (roll, pitch, yaw), state.base_lin_vel, state.base_ang_vel])
        self.x0 = x0
        if max(abs(roll), abs(pitch)) > cfg.fault_tilt and not self.fault:
            self.fault = True
            self.stats.faults += 1
        contacts = sched.contacts_now()
        lifting = sched.liftoff_now() & ~contacts
        landing = contacts & ~self.stance
        # Feet that just landed: their position becomes the measured one.
        for i in np.flatnonzero(landing):
            self.landed.append((self.time, int(i), kin.foot_pos[i, :2].copy()))
        self.feet = np.where(contacts[:, None], kin.foot_pos[:, :2], self.targets)
        self.foot_ground_z = np.where(landing, kin.foot_pos[:, 2], self.foot_ground_z)
        self.stance = contacts
        self.locked &= ~contacts
        self.locked &= ~lifting

        cmd = self._advance_anchor(x0, self.current_command())
        x_ref, shoulders = self._reference(x0, cmd)
        self.x_ref, self.shoulders = x_ref, shoulders
        G = sched.matrix
        ttd = sched.time_to_touchdown()
        swinging = ~contacts
        lock_now = swinging & (ttd <= cfg.lock_time + 1e-9)

        if cfg.planner == "heuristic":
            plan, new_targets = self._heuristic_plan(x0, cmd, G, x_ref, shoulders, ttd)
        else:
            freeze = freeze_active(swinging, ttd, cfg.lock_time)
            feet_in = np.where(self.locked[:, None], self.targets, self.feet)
            if cfg.shoulder_shift:
                shoulders = self.shifted_shoulders(x0, cmd, self.x_ref, shoulders,
                                                   self.schedule.stance_duration())
                self.shoulders = shoulders
            plan = self.mpc.solve(x0, feet_in, G, x_ref, shoulders,
                                  feet_last=self.targets if freeze else None,
                                  max_iterations=cfg.mpc_iterations, regions=self.regions_near(x0))
            new_targets = self.targets.copy()
            if plan.footholds.shape[0] and not plan.fallback:
                first = plan.landing[0] & swinging
                new_targets[first] = plan.footholds[0, first]
        if self._external_targets is not None:
            new_targets = np.where(swinging[:, None], self._external_targets, new_targets)
        self._record_plan(plan)
        # Targets of feet in the air: keep the locked ones.
        self.targets = np.where((swinging & ~self.locked)[:, None], new_targets, self.targets)
        self.locked |= lock_now
        for i in np.flatnonzero(swinging):
            self.planned_log.append((self.time, int(i), self.targets[i].copy()))
        self.stance_forces = plan.forces[0].copy()
        self._set_stance_cmd()

        # Swing trajectories: start at lift-off from the measured foot; re-fit the others from
        # their desired state so the reference stays smooth.
        elapsed = sched.swing_elapsed()
        duration = sched.swing_duration()
        if np.any(lifting):
            zeros = np.zeros((4, 2))
            self.swing.replan(elapsed, np.where(lifting, duration, 1.0), kin.foot_pos[:, :2], zeros,
                              zeros, self.targets, lifting, z0=self.foot_ground_z)
        refit = swinging & ~lifting & ~self.locked
        if np.any(refit):
            pos, vel, acc = self.swing.evaluate(elapsed)
            self.swing.replan(elapsed, np.where(refit, duration, 1.0), pos[:, :2], vel[:, :2],
                              acc[:, :2], self.targets, refit, z0=self.foot_ground_z)
        # The swing references of the whole node, evaluated once (the 1 kHz path indexes them).
        ticks = np.arange(self.ticks_per_node)[:, None] * cfg.dt
        pos, vel, _ = self.swing.evaluate(elapsed + ticks)
        self._node_swing_pos, self._node_swing_vel = pos, vel

    def _advance_anchor(self, x0: np.ndarray, cmd: np.ndarray) -> np.ndarray:
        """Integrate the command into the odometry anchor, bound its offset, and return the
        command corrected by the offset (yaw frame)."""
        corrected, self.anchor_xy, self.anchor_yaw = self.anchor_correction(x0, cmd)
        return corrected

    def anchor_correction(self, x0: np.ndarray, cmd: np.ndarray, gain: float | None = None):
        """What the next MPC cycle does to the odometry anchor, without changing the
        controller (expert policies preview the cycle with it).

        :param x0: (12,) centroidal state of the cycle.
        :param cmd: (3,) ramped command in effect.
        :param gain: odometry gain (1/s); ``None``: ``config.anchor_feedback``.
        :returns: ``(corrected command (3,), new anchor xy (2,), new anchor yaw)``.
        """
        cfg = self.config
        anchor_xy, anchor_yaw = self.anchor_xy, self.anchor_yaw
        if self.tick > 0:
            # exact constant-twist step over one node (straight line when wz = 0)
            half = 0.5 * cmd[2] * cfg.mpc_dt
            scale = cfg.mpc_dt * (math.sin(half) / half if half != 0.0 else 1.0)
            c, s = math.cos(anchor_yaw + half), math.sin(anchor_yaw + half)
            anchor_xy = anchor_xy + scale * np.array([c * cmd[0] - s * cmd[1], s * cmd[0] + c * cmd[1]])
            anchor_yaw += cmd[2] * cfg.mpc_dt
        offset = anchor_xy - x0[:2]
        dist = math.hypot(offset[0], offset[1])
        if dist > cfg.anchor_xy:
            offset = offset * (cfg.anchor_xy / dist)
            anchor_xy = x0[:2] + offset
        yaw_err = min(max(math.remainder(anchor_yaw - x0[5], 2 * math.pi), -cfg.anchor_yaw), cfg.anchor_yaw)
        anchor_yaw = x0[5] + yaw_err
        c, s = math.cos(x0[5]), math.sin(x0[5])
        k = cfg.anchor_feedback if gain is None else gain
        corrected = cmd + k * np.array([c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1], yaw_err])
        return corrected, anchor_xy, anchor_yaw

    def _reference(self, x0, cmd) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`mpc.references.ReferenceHorizon.build` from ``x0`` under ``cmd``."""
        return self._reference_horizon.build(x0[:3], x0[5], cmd)

    def _footholds(self, x0, cmd, t_stance, t_remaining) -> np.ndarray:
        """:meth:`mpc.heuristic.FootholdHeuristic.footholds` of the measured state ``x0``."""
        return self._heuristic.footholds(x0[:2], x0[5], x0[6:9], x0[11], cmd, t_stance, t_remaining)

    def shifted_shoulders(self, x0, cmd, x_ref, shoulders, stance_duration) -> np.ndarray:
        """Shoulder references shifted by the velocity heuristic (``docs/formulation.md`` §4: "optionally
        shifted by a velocity heuristic"): the heuristic's offset from the shoulder, from the
        measured velocity, carried along the reference yaw. Pure (expert policies use it).

        :param x0: (12,) centroidal state; :param cmd: (3,) command of the reference;
        :param x_ref: (N+1, 12) and :param shoulders: (N+1, 4, 2) from the reference builder;
        :param stance_duration: (4,) stance durations (s) of the gait schedule.
        """
        holds = self._footholds(x0, cmd, stance_duration, self._zeros4)
        c, s = math.cos(x0[5]), math.sin(x0[5])
        offset_world = holds - x0[:2] - self.shoulders_base @ np.array([[c, s], [-s, c]])
        dyaw = x_ref[:, 5] - x0[5]                                        # (N+1,)
        cd, sd = np.cos(dyaw), np.sin(dyaw)
        rot = np.empty((dyaw.size, 2, 2))                                   # (N+1, 2, 2)
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = cd, -sd, sd, cd
        return shoulders + np.einsum("kab,ib->kia", rot, offset_world)

    def _heuristic_plan(self, x0, cmd, G, x_ref, shoulders, ttd):
        """Heuristic footholds for every step node of the horizon, then the force MPC."""
        cfg, sched = self.config, self.schedule
        steps = self.mpc_steps(G)
        swinging = ~self.stance
        new_targets = self.targets.copy()
        feet_in = np.where(self.locked[:, None], self.targets, self.feet)
        footholds = np.zeros((len(steps), 4, 2))
        if steps:
            # Touchdown times: the feet now in the air land at their own time (first step),
            # the later landings at their step node.
            t_rem = np.repeat(np.array([k * cfg.mpc_dt for k, _ in steps])[:, None], 4, axis=1)
            t_rem[0] = np.where(swinging & (ttd > 0), ttd, t_rem[0])
            holds = self._footholds(x0, cmd, sched.stance_duration(), t_rem)
            first = steps[0][1] & swinging
            if self._external_targets is not None:      # footholds chosen outside (the env)
                holds[0] = np.where(first[:, None], self._external_targets, holds[0])
            elif self._external_offsets is not None:    # offsets on the heuristic (the env)
                moved = holds[0] + rotate_xy(x0[5], self._external_offsets)
                holds[0] = np.where(first[:, None], moved, holds[0])
            new_targets[first] = holds[0, first]
            # A locked target is where the foot lands, whatever the planner says now; the force
            # MPC plans with the footholds that will really be used.
            holds[0] = np.where((first & self.locked)[:, None], self.targets, holds[0])
            current = feet_in
            for s, (_, mask) in enumerate(steps):
                current = np.where(mask[:, None], holds[s], current)
                footholds[s] = current
            feet_in[first] = footholds[0, first]
        plan = self.mpc.solve(x0, feet_in, G, x_ref, shoulders, footholds=footholds)
        return plan, new_targets

    def mpc_steps(self, G) -> list:
        """``[(dynamic-node index, landing mask), ...]`` of the step nodes of ``G`` (cached)."""
        key = G.tobytes()
        steps = self._steps_cache.get(key)
        if steps is None:
            _, step_nodes, landing = gait_structure(G)
            steps = self._steps_cache[key] = [(int(k), mask) for k, mask in zip(step_nodes, landing)]
        return steps

    def _record_plan(self, plan: Plan) -> None:
        self.plan = plan
        st = self.stats
        st.mpc_solves += 1
        st.mpc_failures += int(plan.fallback)
        if self.config.mpc_iterations > 1 and not plan.converged:
            st.sqp_not_converged += 1
        st.mpc_wall_times.append(plan.wall_time)
        st.mpc_osqp_times.append(plan.osqp_time)

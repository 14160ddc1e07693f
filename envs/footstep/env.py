"""The Gymnasium environment ``Solo12Footstep-v0``: :class:`Solo12FootstepEnv` (arguments,
spaces, reset, step, the decision loop and the foothold helpers).

Its parts live beside it in ``envs/footstep/``: the scenario draws (``scenario.py``), the
observation layout and builder (``observation.py``), the reward terms (``reward.py``),
the gait tables (``gait_tables.py``) and rendering (``render.py``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import gymnasium as gym
import numpy as np
import pybullet as p
from gymnasium import spaces

from mpc.gait import gait_contacts, make_gait
from mpc.references import arc_displacement, rotate_xy

from .. import DEFAULT_EPISODE_SECONDS
from ..controller import COMMAND_LIMITS, ControllerConfig, LocomotionController
from ..kinematics import Kinematics, yaw_from_quat
from ..robot_model import STANDING_Q
from ..sim import MAX_PUSH_IMPULSE, STATE_SLICES, Solo12Sim
from ..termination import feet_below_ground
from ..terrain import KINDS as TERRAINS
from ..terrain import Terrain
from ..tick_loop import TickLoop
from ..validation import check_range, check_scalar, check_vector, is_real_number
from .gait_tables import GaitTables
from .observation import OBS_LAYOUT, build_observation, height_scan, observation_space
from .render import HumanView, render_rgb
from .reward import DEFAULT_REWARD_WEIGHTS, check_reward_weights, raw_terms, weighted_reward
from .scenario import Scenario, sample_scenario

__all__ = ["DECISIONS", "DEFAULT_REWARD_WEIGHTS", "OBS_LAYOUT", "TERRAINS", "Solo12FootstepEnv", "check_command_option",
           "check_terrain_difficulty"]

#: Accepted values of ``decision``.
DECISIONS = ("step", "cycle")

#: What the env keeps of each tick (:data:`envs.tick_loop.CHANNELS`): the reward terms' inputs.
_RECORDED = ("state", "tau", "command", "com_z", "foot_pos", "foot_vel", "stance")


def check_command_option(value) -> np.ndarray:
    """``reset(options={"command": value})``: three finite numbers ``(vx, vy, wz)`` within
    ``±COMMAND_LIMITS``, as a float64 ``(3,)`` array."""
    what = f"three finite numbers (vx, vy, wz) within ±{tuple(COMMAND_LIMITS)} (m/s, m/s, rad/s)"
    cmd = check_vector('options["command"]', value, (3,), what, flatten=True)
    if np.any(np.abs(cmd) > np.array(COMMAND_LIMITS)):
        raise ValueError(f'options["command"] must be {what}, got {tuple(cmd.tolist())}')
    return cmd


def check_terrain_difficulty(value) -> tuple[float, float]:
    """``terrain_difficulty``: a number in [0, 1] (→ ``(d, d)``) or a ``(min, max)`` pair
    within [0, 1], as a ``(min, max)`` tuple of floats."""
    if is_real_number(value):
        d = check_scalar("terrain_difficulty", value, 0.0, 1.0)
        return d, d
    try:
        return check_range("terrain_difficulty", value, 0.0, 1.0)
    except ValueError:
        raise ValueError(f"terrain_difficulty must be a number in [0, 1] or a (min, max) pair within [0, 1] "
                         f"(min <= max), got {value!r}") from None


def _check_reset_options(options) -> np.ndarray | None:
    """The command override of ``reset(options=...)``, or None."""
    if options is None:
        return None
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}: {options!r}")
    unknown = [key for key in options if key != "command"]
    if unknown:
        raise ValueError(f"options has unknown key(s) {', '.join(map(repr, unknown))}; "
                         f"the only option is 'command'")
    command = options.get("command")
    return None if command is None else check_command_option(command)


class Solo12FootstepEnv(gym.Env):
    r"""
    ## Description
    Footstep placement for the Solo-12 quadruped (2.5 kg, 12 torque-controlled joints) in
    PyBullet. The policy does not command joints: it chooses **where the feet land**. Between
    two decisions the foundation controller walks on these footholds: a trot (period 0.32 s,
    16 nodes of 20 ms) driven by a force MPC run every 20 ms (``planner="heuristic"`` of
    :class:`envs.controller.LocomotionController`; the policy's footholds replace the
    heuristic ones through ``controller.set_footholds``), 5th-order swing trajectories and
    the 1 kHz stance/swing leg control; the force MPC also plans with the policy's
    footholds. The robot must track a random velocity command
    ``(vx, vy, wz)`` (horizontal frame) without falling, under optional pushes, friction and
    added-mass randomisation, on flat ground or on a seeded terrain (``terrain="stones"`` or
    ``"gaps"``, :mod:`envs.terrain`: walkable tops at z = 0, pits 0.25 m deep between them)
    drawn anew each episode.

    Two decision modes (``decision``):

    | decision | one env step is | period (trot) | action entries that apply |
    |----------|-----------------|---------------|---------------------------|
    | ``"step"`` (default) | one footstep: from a lift-off of the gait to the next | 0.16 s (160 ticks) | feet lifting off at the start of the step (``info["liftoff"]``) |
    | ``"cycle"`` | one MPC cycle | 0.02 s (20 ticks) | feet in the air during the cycle whose target is not locked yet, lifting feet included (``info["settable"]``); a target locks ``t_lock`` before touchdown (default 0: it follows the feedback until the last cycle before touchdown) |

    Entries of the other feet are **ignored** (and not counted as clipped).

    ## Action Space
    The action space is a `Box(-1, 1, (8,), float32)`: the xy foothold of each foot in the
    yaw-aligned base frame (the horizontal frame at the decision: origin at the base, rotated
    by the base yaw only), relative to the *nominal foothold*, scaled by ``action_scale``
    (default 0.1 m, so the reachable square is ±0.1 m around the nominal):

    ``world_target_i = nominal_i + R_z(yaw) · action_scale · (a[2i], a[2i+1])``

    The nominal foothold of foot ``i`` is the foundation controller's own heuristic
    foothold (:func:`mpc.heuristic.heuristic_footholds`, the ``planner="heuristic"`` choice):
    Raibert + capture point from the **measured** base velocity,
    ``shoulder + (t_stance/2)·v + k·(v − v_cmd) + ½·√(h/g)·(v × ω_cmd)`` (clamped), carried
    along the base motion predicted to the foot's touchdown. The controller re-computes it at
    every MPC cycle of the swing and adds the chosen offset (rotated by the current yaw) until
    the target locks, so the heuristic's velocity feedback stays in the loop and an offset is
    a *correction* of it (``track_nominal=False`` fixes the world target at the decision
    instead). A zero action therefore walks exactly like ``solostep walk --planner
    heuristic``. ``info["nominal_footholds"]`` and :meth:`nominal_footholds` give it in world
    xy at the decision; :meth:`command_footholds` gives the open-loop footholds of the
    commanded velocity (no velocity feedback: the reference of earlier versions, which
    :class:`agents.NominalPolicy` places).

    | Num | Action | Min | Max | Unit |
    |-----|--------|-----|-----|------|
    | 0 | FL foothold x offset (forward) | -1 | 1 | ``action_scale`` m |
    | 1 | FL foothold y offset (left) | -1 | 1 | ``action_scale`` m |
    | 2 | FR foothold x offset | -1 | 1 | ``action_scale`` m |
    | 3 | FR foothold y offset | -1 | 1 | ``action_scale`` m |
    | 4 | HL foothold x offset | -1 | 1 | ``action_scale`` m |
    | 5 | HL foothold y offset | -1 | 1 | ``action_scale`` m |
    | 6 | HR foothold x offset | -1 | 1 | ``action_scale`` m |
    | 7 | HR foothold y offset | -1 | 1 | ``action_scale`` m |

    Values outside ``[-1, 1]`` are clipped and counted in ``info["action_clipped"]``; a NaN or
    infinite entry, a non-real entry (complex, bool, string) or a shape other than ``(8,)``
    raises ``ValueError`` (naming ``action``). Helpers (valid until the next ``step``/``reset``):
    :meth:`footholds_to_action` (world ``(4, 2)`` → action ``(8,)``, not clipped),
    :meth:`action_to_footholds` (action → world ``(4, 2)``, clipped),
    :meth:`nominal_footholds` and :meth:`settable_feet` (the feet the next action sets).

    ## Observation Space
    The observation space is a `Box(low, high, (67,), float32)` on flat ground and
    `Box(low, high, (167,), float32)` on a terrain (the height scan appended) (``low``/``high``
    are ±1, 0/1 or −1/0 where the entry is bounded, ±inf elsewhere); :data:`OBS_LAYOUT` maps
    names to slices (``envs.footstep.observation.OBS_FIELDS`` and ``TERRAIN_OBS_FIELDS``:
    the sizes they are derived from). Feet are ordered FL, FR, HL, HR; joints HAA, HFE, KFE per leg.

    | Num | Observation | Min | Max | Frame | Unit |
    |-----|-------------|-----|-----|-------|------|
    | 0 | base height (z of ``base_link``) | -Inf | Inf | world | m |
    | 1–3 | gravity direction (unit vector) | -1 | 1 | base | – |
    | 4–6 | base linear velocity | -Inf | Inf | base | m/s |
    | 7–9 | base angular velocity | -Inf | Inf | base | rad/s |
    | 10–12 | command ``(vx, vy, wz)`` (target, not ramped) | -Inf | Inf | horizontal | m/s, rad/s |
    | 13–24 | joint positions | -Inf | Inf | – | rad |
    | 25–36 | joint velocities | -Inf | Inf | – | rad/s |
    | 37–48 | foot positions relative to the base (x, y, z per foot) | -Inf | Inf | base | m |
    | 49–52 | foot contact flags (normal force > 0 in the last physics step; 0 right after reset) | 0 | 1 | – | – |
    | 53–54 | gait phase ``(sin, cos)(2π·node/N)`` of the next MPC cycle | -1 | 1 | – | – |
    | 55–58 | feet of the next lift-off event (at the next MPC cycle or later) | 0 | 1 | – | – |
    | 59–66 | previous action (clipped; zeros after reset) | -1 | 1 | – | – |
    | 67–166 | *terrain only* (``"height_scan"``): ground height / pit depth (0 on a top, −1 in a pit) on a 5 × 5 grid, 4 cm apart (±8 cm), centred on each foot's nominal foothold of the next decision (``info["nominal_footholds"]``); 25 per foot, feet in order, each foot's points x-major (x forward, then y left; ``observation.SCAN_OFFSETS``) | -1 | 0 | yaw-aligned base frame (grid), world (height) | pit depths |

    ## Rewards
    ``reward = Σ_k weight_k · term_k``; the weighted terms are in ``info["reward_terms"]``
    (they sum to the reward), the raw terms in ``info["reward_raw"]``. "Average" means the
    mean over the 1 kHz ticks of the decision (the state read before each tick); ``v`` is
    the base velocity in the horizontal frame, ``cmd`` the command in effect (ramped).

    | Term (key) | Raw value | Default weight |
    |------------|-----------|----------------|
    | linear-velocity tracking (``lin_vel``) | average of ``exp(−‖v_xy − cmd_xy‖² / σ_lin)`` | 1.0 |
    | yaw-rate tracking (``yaw_rate``) | average of ``exp(−(ω_z − cmd_wz)² / σ_yaw)`` | 0.5 |
    | alive bonus (``alive``) | 1 per decision, 0 on the decision that falls | 0.2 |
    | orientation (``orientation``) | average of ``roll² + pitch²`` (rad²) | −2.0 |
    | height (``height``) | average of ``(z_CoM − ControllerConfig.height)²`` (m², reference 0.216 m) | −20.0 |
    | foot slip (``foot_slip``) | average of ``Σ`` horizontal speed of the feet in scheduled stance (m/s) | −0.2 |
    | energy (``energy``) | ``Σ_ticks Σ_joints |τ·q̇|·dt`` over the decision (J, a sum) | −0.02 |
    | action rate (``action_rate``) | ``‖a − a_prev‖²`` of the clipped 8-vectors (a_prev = 0 after reset) | −0.01 |

    ``σ_lin, σ_yaw = tracking_sigma`` (default ``(0.05, 0.1)``). Per-decision averages make a
    ``"cycle"`` episode collect about 8× the alive and tracking reward of a ``"step"``
    episode of the same length (8× more decisions); the energy term is a sum, so it does not.

    ## Starting State
    The robot stands at rest in the SRDF standing pose with uniform joint noise
    ``U(−init_noise, init_noise)`` (rad), the base at the height where the feet touch the
    ground, at the world origin, yaw 0. The gait starts at node 0 (FR and HL lift off at the
    first MPC cycle); the command is ramped in from zero over ``ControllerConfig.command_ramp``
    (1 s). Randomised per episode, all from ``reset(seed=...)`` (each from its own
    sub-stream, so changing one range does not change the others' draws):

    - command ``U(command_range)`` per axis; at every whole second ``1, 2, … <
      episode_seconds`` it is re-drawn with probability ``command_change_prob`` (and ramped in);
    - ground friction ``U(friction_range)`` (``Solo12Sim.set_friction``);
    - added base mass ``U(added_mass_range)`` kg (the simulator is rebuilt when it changes;
      the controller is *not* told: its MPC keeps the nominal mass);
    - on a terrain: its difficulty ``U(terrain_difficulty)`` (or the given number) and its
      seed; the terrain is ``make_terrain(terrain, difficulty, seed)`` (:attr:`terrain`), the
      robot starts on its platform, and the simulator is rebuilt with it (~0.1 s; a reset to
      the same terrain restores the saved world instead). These two are drawn from their own
      sub-stream and only off flat ground, so the other draws are those of flat ground with
      the same seed;
    - pushes: the first after ``U(push_interval_range)`` s, then one every
      ``U(push_interval_range)`` s; horizontal impulse of magnitude ``U(push_impulse_range)``
      N·s in a uniformly random direction, applied to the base over one 1 ms tick (times on
      the 1 ms grid). No pushes when ``push_impulse_range == (0, 0)``.

    ``info["scenario"]`` records it all (initial command, command changes ``(t, vx, vy,
    wz)``, friction, added mass, pushes ``(t, ix, iy)``, joint noise and, on a terrain only,
    ``terrain``, ``terrain_difficulty``, ``terrain_seed``), a function of the seed
    only: it does not depend on the actions or on ``decision``, so evaluations can show that
    policies met identical scenarios (:class:`envs.footstep.scenario.Scenario`, also
    :attr:`scenario`). ``reset(options={"command": (vx, vy, wz)})`` overrides the initial
    command (the other draws are unchanged): three finite numbers within ±(1.5, 1.0, 2.0);
    another value, another key or an ``options`` that is not a dict raises ``ValueError``
    naming ``options["command"]`` or the key.

    ## Episode End
    ### Termination
    The robot falls (:func:`envs.termination.is_fallen`, checked every 10 ms of simulation): base
    below 0.12 m, ``|roll|`` or ``|pitch|`` above 0.6 rad, a non-foot link touching the
    ground or, on a terrain, a foot in a pit: its sole more than 2 cm below the walkable tops
    (``envs.termination.BELOW_GROUND``; more than the foot's 1.7 cm radius, so no edge carries it),
    ``info["fall_cause"] == "pit"``, checked first. The step stops at the fall.

    ### Truncation
    At ``episode_seconds`` (default 10 s): the registered ``max_episode_steps`` is 62
    (10 s / 0.16 s, ``decision="step"``). The env also truncates by itself the step after
    which the next decision would end beyond ``episode_seconds``, so with ``decision="cycle"``
    or another ``episode_seconds`` use ``gym.make(..., max_episode_steps=-1)`` (no
    ``TimeLimit``; the env's own truncation applies) or the matching count
    (:attr:`max_decisions`, e.g. 500 for ``"cycle"``): the registered limit of 62 would cut
    those episodes short.

    ### After the end
    Once a step has returned ``terminated`` or ``truncated``, ``step`` raises
    ``RuntimeError`` (saying which, and when) until ``reset()``: the env does not simulate
    a fallen robot on, nor run past ``episode_seconds``.

    ## Arguments
    | Parameter | Type | Default | Description |
    |-----------|------|---------|-------------|
    | ``decision`` | str | ``"step"`` | ``"step"`` (one step per footstep) or ``"cycle"`` (one step per 20 ms MPC cycle) |
    | ``collision`` | str | ``"lean"`` | collision model of :class:`envs.sim.Solo12Sim`: ``"lean"`` (primitives) or ``"mesh"`` (stock URDF) |
    | ``episode_seconds`` | float | ``10.0`` | simulated episode length (s), from one decision period (0.16 s with ``"step"``, 0.02 s with ``"cycle"``, default trot) to 600 |
    | ``action_scale`` | float | ``0.1`` | metres per action unit, in (0, 0.5] |
    | ``command_range`` | 3 × (min, max) | ``((-0.3, 0.6), (-0.3, 0.3), (-0.6, 0.6))`` | ranges of vx (m/s), vy (m/s), wz (rad/s); within ±(1.5, 1.0, 2.0) |
    | ``command_change_prob`` | float | ``0.0`` | probability, at each whole second, that the command is re-drawn; in [0, 1] |
    | ``push_impulse_range`` | (min, max) | ``(0.0, 0.0)`` | horizontal push magnitude (N·s), in [0, 20] |
    | ``push_interval_range`` | (min, max) | ``(1.0, 3.0)`` | time before the first push and between pushes (s), in (0, 600] |
    | ``friction_range`` | (min, max) | ``(0.8, 0.8)`` | ground friction coefficient, in (0, 5] |
    | ``added_mass_range`` | (min, max) | ``(0.0, 0.0)`` | mass added at the base origin (kg), in [0, 5] |
    | ``init_noise`` | float | ``0.01`` | half-width of the uniform initial joint-angle noise (rad), in [0, 0.5] |
    | ``reward_weights`` | dict or None | ``None`` | overrides of :data:`DEFAULT_REWARD_WEIGHTS` (keys as in the reward table) |
    | ``tracking_sigma`` | (float, float) | ``(0.05, 0.1)`` | ``σ_lin`` ((m/s)²), ``σ_yaw`` ((rad/s)²) of the tracking terms, > 0 |
    | ``render_mode`` | str or None | ``None`` | ``"rgb_array"`` (320×240 headless camera following the robot, footholds drawn) or ``"human"`` (PyBullet GUI) |
    | ``controller_config`` | ControllerConfig, mapping or None | ``None`` | controller parameters (default ``ControllerConfig(force_params=None)``: the force MPC plans with the footstep MPC's cost, footholds fixed, see :class:`envs.controller.ControllerConfig`); a mapping replaces fields of that default (:meth:`~envs.controller.ControllerConfig.with_fields`, e.g. ``{"dt": 0.002}`` or ``{"mpc_params": {"reach": [0.2, 0.16, 0.08]}}``: what ``--env-kwargs`` JSON can say); ``planner`` must be ``"heuristic"`` and the gait must lift feet off |
    | ``terrain`` | str | ``"flat"`` | ground: ``"flat"`` (the infinite plane; the observation has 67 entries), ``"stones"`` or ``"gaps"`` (:mod:`envs.terrain`, a new layout each episode; the height scan is appended) |
    | ``terrain_difficulty`` | float or (min, max) | ``0.5`` | terrain difficulty in [0, 1], or a range within [0, 1] drawn from per episode; ignored on flat ground |
    | ``track_nominal`` | bool | ``True`` | the chosen offset of a foot in the air is re-applied, at every MPC cycle until its target locks, to the heuristic foothold re-computed from the measured state (the action stays *relative to the feedback reference* while the swing unfolds); ``False``: the world target is fixed at the decision |

    Invalid values raise ``ValueError`` naming the argument (``min > max`` included);
    numbers must be real numbers (a bool, a string such as ``"0.1"`` or a complex number is
    refused, not converted).

    ## Reading the full state (planner-based / expert policies)
    These are stable for policies that need more than the observation:

    - ``env.unwrapped.controller``: the :class:`~envs.controller.LocomotionController` of the
      episode (``schedule`` (a :class:`mpc.gait.GaitSchedule`), ``x_ref``, ``shoulders``,
      ``plan``, ``targets``, ``stance``, ``stats``, ``current_command()``, ``config``). It is
      **rebuilt at every reset** (fresh solver state makes episodes reproducible): fetch it
      again after ``reset``.
      A decision point lies *between* two MPC cycles: the next cycle has not run yet, so
      ``controller.schedule`` still describes the node that just ended (after ``reset`` the
      first cycle uses node 0 without advancing); the ``info`` timings below are already
      those of the next cycle.
    - ``env.unwrapped.sim``: the :class:`~envs.sim.Solo12Sim` (``state()``, ``contacts()``,
      ``foot_positions()``, ...); rebuilt on reset when the added mass or the terrain changes.
    - ``env.unwrapped.terrain``: the episode's :class:`~envs.terrain.Terrain` (the flat one
      on flat ground, whose ``regions`` and ``regions_near`` are ``None``): the walkable
      regions for planners (:class:`agents.HeuristicSnapPolicy` snaps onto them).
    - In worker processes started by spawn or forkserver (SB3's ``SubprocVecEnv``), make
      the env as ``gym.make("envs:Solo12Footstep-v0")`` so that the worker imports the
      package that registers it.
    - ``info`` of ``reset`` and ``step`` describes the **next** decision (the one the next
      action controls): ``"liftoff"`` (4,) bool, feet lifting off at its start;
      ``"settable"`` (4,) bool, feet whose action entries it applies; ``"command"`` (3,) target
      command; ``"command_in_effect"`` (3,) ramped command; ``"nominal_footholds"`` (4, 2)
      world xy; ``"targets"`` (4, 2) world xy landing targets the controller holds now;
      ``"time_to_touchdown"`` (4,) s from the start of the next decision to each foot's next
      touchdown; ``"stance_duration"`` (4,) s of the stance after it; ``"base_yaw"``;
      ``"t"`` simulated time; ``"scenario"``. ``step`` adds ``"reward_terms"``,
      ``"reward_raw"``, ``"action_clipped"``, ``"pushes_applied"`` (``(t, ix, iy)`` applied
      during the step), ``"fallen"``, ``"fall_cause"`` (:func:`envs.termination.fall_cause`:
      ``"pit"`` (terrain only), ``"height"``, ``"roll"``, ``"pitch"``, ``"contact:<link>"``;
      ``None`` without a fall), ``"torque_saturation"`` (fraction of joint-ticks of the step
      at the torque limit), ``"decision_ticks"``; on a terrain only (flat ground's ``info``
      is unchanged) also ``"feet_below_ground"`` (4,) bool, each foot's sole more than 2 cm
      below the walkable tops in the state the step ends in, and
      ``"feet_below_ground_ticks"`` (4,) int, how many of the step's ticks ended with it so.

    A planner policy computes world footholds and converts them::

        env = gym.make("Solo12Footstep-v0")
        obs, info = env.reset(seed=0)
        u = env.unwrapped
        world = my_planner(u.controller, u.sim.state(), info)   # (4, 2) world xy
        obs, r, term, trunc, info = env.step(u.footholds_to_action(world))

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(
        self,
        decision: str = "step",
        collision: str = "lean",
        episode_seconds: float = DEFAULT_EPISODE_SECONDS,
        action_scale: float = 0.1,
        command_range=((-0.3, 0.6), (-0.3, 0.3), (-0.6, 0.6)),
        command_change_prob: float = 0.0,
        push_impulse_range=(0.0, 0.0),
        push_interval_range=(1.0, 3.0),
        friction_range=(0.8, 0.8),
        added_mass_range=(0.0, 0.0),
        init_noise: float = 0.01,
        reward_weights: dict | None = None,
        tracking_sigma=(0.05, 0.1),
        render_mode: str | None = None,
        controller_config: ControllerConfig | None = None,
        track_nominal: bool = True,
        terrain: str = "flat",
        terrain_difficulty=0.5,
    ) -> None:
        self._sim: Solo12Sim | None = None  # first, so close() works if validation fails
        self.track_nominal = bool(track_nominal)
        # ---------------------------------------------------------------- validation
        if decision not in DECISIONS:
            raise ValueError(f"decision must be one of {DECISIONS}, got {decision!r}")
        if collision not in ("lean", "mesh"):
            raise ValueError(f"collision must be one of ('lean', 'mesh'), got {collision!r}")
        if not isinstance(terrain, str) or terrain not in TERRAINS:
            raise ValueError(f"terrain must be one of {TERRAINS}, got {terrain!r}")
        self.terrain_kind = terrain
        self.terrain_difficulty = check_terrain_difficulty(terrain_difficulty)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        if controller_config is None or isinstance(controller_config, Mapping):
            # One cost for the force MPC and the footstep MPC (force_params=None): footholds
            # chosen by the MPC expert are then executed by forces planned for its own cost.
            default = ControllerConfig(force_params=None)
            controller_config = default if controller_config is None else default.with_fields(controller_config)
        if not isinstance(controller_config, ControllerConfig):
            raise ValueError(f"controller_config must be a ControllerConfig, a mapping of its fields or None, "
                             f"got {type(controller_config).__name__}")
        if controller_config.planner != "heuristic":
            raise ValueError(f"controller_config.planner must be 'heuristic' (the env chooses the "
                             f"footholds), got {controller_config.planner!r}")
        self.decision = decision
        self.collision = collision
        self.episode_seconds = check_scalar("episode_seconds", episode_seconds, 0.0, 600.0, lo_open=True)
        self.action_scale = check_scalar("action_scale", action_scale, 0.0, 0.5, lo_open=True)
        cr = check_vector("command_range", command_range, (3, 2), "3 (min, max) pairs (vx, vy, wz)",
                          finite=False)
        self.command_range = tuple(
            check_range(f"command_range[{i}] ({axis})", cr[i], -lim, lim)
            for i, (axis, lim) in enumerate(zip(("vx", "vy", "wz"), COMMAND_LIMITS))
        )
        self.command_change_prob = check_scalar("command_change_prob", command_change_prob, 0.0, 1.0)
        self.push_impulse_range = check_range("push_impulse_range", push_impulse_range, 0.0, MAX_PUSH_IMPULSE)
        self.push_interval_range = check_range("push_interval_range", push_interval_range, 0.0, 600.0,
                                               lo_open=True)
        self.friction_range = check_range("friction_range", friction_range, 0.0, 5.0, lo_open=True)
        self.added_mass_range = check_range("added_mass_range", added_mass_range, 0.0, 5.0)
        self.init_noise = check_scalar("init_noise", init_noise, 0.0, 0.5)
        self.reward_weights = check_reward_weights(reward_weights)
        ts = check_vector("tracking_sigma", tracking_sigma, (2,), "two numbers (lin, yaw)", flatten=True,
                          finite=False)
        self.tracking_sigma = (check_scalar("tracking_sigma[0]", ts[0], 0.0, 1e3, lo_open=True),
                               check_scalar("tracking_sigma[1]", ts[1], 0.0, 1e3, lo_open=True))
        self.render_mode = render_mode

        # ---------------------------------------------------------------- gait tables
        cfg = controller_config
        self.controller_config = cfg
        self._dt = cfg.dt
        self._tpn = int(round(cfg.mpc_dt / cfg.dt))
        self._gait = GaitTables.from_contacts(gait_contacts(make_gait(cfg.gait, cfg.n_nodes)), cfg.mpc_dt)
        if not self._gait.liftoff_any.any():
            raise ValueError(f"controller_config.gait {cfg.gait!r} never lifts a foot off: "
                             f"there are no footsteps to choose")
        if decision == "step":
            gaps = self._gait.next_liftoff_gap[self._gait.liftoff_any]
            self._nominal_decision_ticks = int(gaps.min()) * self._tpn
        else:
            self._nominal_decision_ticks = self._tpn
        decision_dt = self._nominal_decision_ticks * self._dt
        if self.episode_seconds < decision_dt - 1e-9:
            raise ValueError(f"episode_seconds must allow at least one decision: in [{decision_dt:g}, 600] "
                             f"(a decision={decision!r} decision lasts {decision_dt:g} s), "
                             f"got {episode_seconds!r}")
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / decision_dt}

        # ---------------------------------------------------------------- spaces
        self.action_space = spaces.Box(-1.0, 1.0, shape=(8,), dtype=np.float32)
        self.observation_space = observation_space(terrain=terrain != "flat")

        # ---------------------------------------------------------------- runtime state
        self._kin_ctrl = Kinematics()   # shared by the per-episode controllers
        self._kin_obs = Kinematics()    # observation / nominal footholds
        self._ctrl: LocomotionController | None = None
        self._ticks: TickLoop | None = None   # the episode's 1 kHz loop (its tick count is the clock)
        self._sim_key: tuple | None = None   # (added mass, terrain) the simulator was built with
        self._terrain: Terrain | None = None
        self._snapshot = -1
        self._ready = False
        self._ended: str | None = None   # why the episode ended ("terminated ..."), None while it runs
        self._human = HumanView()
        #: optional ``callable(tick, state)`` run after every 1 kHz physics tick (e.g. video
        #: frames between decisions); None (default): nothing runs
        self.frame_callback = None

    # ======================================================================= properties
    @property
    def controller(self) -> LocomotionController | None:
        """The episode's :class:`~envs.controller.LocomotionController` (rebuilt at reset)."""
        return self._ctrl

    @property
    def sim(self) -> Solo12Sim | None:
        """The :class:`~envs.sim.Solo12Sim` (rebuilt at reset when the added mass changes)."""
        return self._sim

    @property
    def terrain(self) -> Terrain | None:
        """The episode's :class:`~envs.terrain.Terrain` (None before reset): the flat one on
        flat ground (its ``regions`` are ``None``), else
        ``make_terrain(terrain, scenario.terrain_difficulty, scenario.terrain_seed)``, what
        planner policies read the walkable regions from."""
        return self._terrain

    @property
    def scenario(self) -> Scenario | None:
        """The :class:`~envs.footstep.scenario.Scenario` of the episode (None before reset);
        ``info["scenario"]`` is its :meth:`~envs.footstep.scenario.Scenario.to_dict`."""
        return getattr(self, "_scenario", None)

    @property
    def max_decisions(self) -> int:
        """Decisions in an episode of ``episode_seconds`` (the ``max_episode_steps`` to pass
        to ``gym.make`` for this configuration), for gaits with evenly spaced lift-offs."""
        return int(math.floor(self.episode_seconds / (self._nominal_decision_ticks * self._dt) + 1e-9))

    @property
    def _tick(self) -> int:
        """Ticks since the reset: the count of the episode's 1 kHz loop, the env's clock."""
        return 0 if self._ticks is None else self._ticks.tick

    def _upcoming_node(self) -> int:
        """Gait node of the next MPC cycle (the controller advances before each but the first)."""
        ctrl = self._ctrl
        node = ctrl.schedule.node
        return node if ctrl.tick == 0 else (node + 1) % self._gait.N

    # ======================================================================= reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        command_override = _check_reset_options(options)
        scen = sample_scenario(
            int(self.np_random.integers(0, 2**62)), command_range=self.command_range,
            command_change_prob=self.command_change_prob, push_impulse_range=self.push_impulse_range,
            push_interval_range=self.push_interval_range, friction_range=self.friction_range,
            added_mass_range=self.added_mass_range, init_noise=self.init_noise, dt=self._dt,
            episode_seconds=self.episode_seconds, command=command_override, terrain=self.terrain_kind,
            terrain_difficulty_range=self.terrain_difficulty)
        self._scenario = scen
        self._terrain = scen.make_terrain()
        self._build_or_restore_sim(scen.added_mass, None if self._terrain.is_flat else self._terrain)
        sim = self._sim
        sim.set_friction(scen.friction)
        state = sim.reset(q=np.asarray(STANDING_Q) + np.asarray(scen.joint_noise))
        # A fresh controller per episode: its OSQP workspaces keep their state (iterates,
        # step size rho) across solves, so reusing them would make episodes depend on history.
        # Its terrain is for planners that read it (MPCExpert's regions); the env's own
        # heuristic planner stays blind.
        self._ctrl = LocomotionController(self.controller_config, self._kin_ctrl,
                                          terrain=None if self._terrain.is_flat else self._terrain)
        self._ctrl.reset(state)
        self._command = np.array(scen.command, dtype=float)
        self._ctrl.set_command(self._command, ramp=True)
        self._state = state
        self._ticks = TickLoop(sim, self._ctrl, pushes=scen.pushes, command_changes=scen.command_changes,
                               record=_RECORDED)
        self._chosen = self._ctrl.targets.copy()
        self._offsets = np.zeros((4, 2))          # chosen offsets (horizontal frame, m)
        self._prev_action = np.zeros(8, dtype=np.float32)
        self._clipped_total = 0
        self._ready = True
        self._ended = None
        self._fallen = False
        self._prepare_decision()
        if self.decision == "step":
            # Gaits without a lift-off at node 0: walk (unrecorded) to the first lift-off.
            while not self._gait.liftoff[self._k0].any():
                self._run_ticks(self._tpn)
                self._prepare_decision()
        if self.render_mode == "human":
            self._render_human()
        return self._observation(), self._decision_info()

    def _build_or_restore_sim(self, added_mass: float, terrain: Terrain | None) -> None:
        key = (added_mass, terrain)
        if self._sim is not None and self._sim_key == key:
            # Back to the saved just-built world: no contact caches or solver warm starts
            # from the previous episode, so a reset is as reproducible as a fresh env.
            p.restoreState(self._snapshot, physicsClientId=self._sim.client)
            return
        if self._sim is not None:
            # The added mass is fixed at construction, and a new terrain body in the old
            # world would not be that of a fresh env (body order, contact caches): rebuild.
            # Closing the client drops the previous terrain body with it. Measured ~0.1 s a
            # rebuild (a terrain is a new one each episode) against 5-10 s an episode.
            self._sim.close()
            self._sim = None
        cfg = self.controller_config
        self._sim = Solo12Sim(gui=self.render_mode == "human", collision=self.collision, dt=cfg.dt,
                              torque_limit=cfg.torque_limit, added_mass=added_mass, terrain=terrain,
                              visuals=self.render_mode is not None)
        self._sim_key = key
        self._snapshot = p.saveState(physicsClientId=self._sim.client)
        self._human.forget_markers()

    # ======================================================================= step
    def step(self, action):
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        if self._ended is not None:
            raise RuntimeError(f"step() after the end of the episode ({self._ended}): call reset() first")
        a, clipped_mask = self._check_action(action)
        world = self._action_world(a)
        settable = self._settable
        if self.track_nominal:
            self._offsets[settable] = self.action_scale * a.reshape(4, 2)[settable]
            self._ctrl.set_foothold_offsets(self._offsets)
        else:
            self._chosen[settable] = world[settable]
            self._ctrl.set_footholds(self._chosen)
        n_clipped = int(np.count_nonzero(clipped_mask.reshape(4, 2)[settable]))
        self._clipped_total += n_clipped

        n_ticks = self._next_ticks
        rec = self._run_ticks(n_ticks)
        fallen = rec["fallen"]
        reward, terms, raw = self._reward(rec, a, fallen)

        self._prev_action = a.astype(np.float32)
        self._fallen = fallen
        self._prepare_decision()
        truncated = (not fallen) and (self._tick + self._next_ticks) * self._dt > self.episode_seconds + 1e-9
        t = self._tick * self._dt
        if fallen:
            self._ended = f"terminated: the robot fell ({rec['fall_cause']}) at t = {t:.3f} s"
        elif truncated:
            self._ended = (f"truncated: the next decision would end beyond episode_seconds = "
                           f"{self.episode_seconds:g} s, at t = {t:.3f} s")
        obs = self._observation()
        info = self._decision_info()
        info.update(
            reward_terms=terms,
            reward_raw=raw,
            action_clipped=n_clipped,
            action_clipped_total=self._clipped_total,
            pushes_applied=rec["pushes"],
            fallen=fallen,
            fall_cause=rec["fall_cause"],
            torque_saturation=rec["torque_saturation"],
            decision_ticks=rec["ticks"],
        )
        if not self._terrain.is_flat:
            # In the state the decision ends in, and over the states after each of its ticks
            # (the tick log holds the states before them: drop the first, add the last).
            below = feet_below_ground(self._kin_obs.foot_pos[:, 2])
            info.update(feet_below_ground=below,
                        feet_below_ground_ticks=feet_below_ground(rec["foot_z"][1:]).sum(axis=0) + below)
        if self.render_mode == "human":
            self._render_human()
        return obs, reward, bool(fallen), bool(truncated), info

    def _check_action(self, action) -> tuple[np.ndarray, np.ndarray]:
        """Validated, clipped float64 action and the mask of clipped entries."""
        a = check_vector("action", action, (8,), "8 finite real numbers (shape (8,))")
        clipped = np.clip(a, -1.0, 1.0)
        return clipped, clipped != a

    def _action_world(self, a: np.ndarray) -> np.ndarray:
        return self._nominal + rotate_xy(self._yaw, self.action_scale * a.reshape(4, 2))

    def _reward(self, rec: dict, a: np.ndarray, fallen: bool) -> tuple[float, dict, dict]:
        """``(reward, weighted terms, raw terms)`` of a decision from its tick log ``rec``
        (:meth:`_run_ticks`) and its clipped action ``a``."""
        raw = raw_terms(rec, a, self._prev_action, fallen, tracking_sigma=self.tracking_sigma,
                        height_ref=self.controller_config.height, dt=self._dt)
        reward, terms = weighted_reward(raw, self.reward_weights)
        return reward, terms, raw

    def _run_ticks(self, n_ticks: int) -> dict:
        """Run the controller and the physics for ``n_ticks`` 1 kHz ticks (stops at a fall)."""
        run = self._ticks.run(self._state, n_ticks, on_tick=self.frame_callback)
        if run.command is not None:
            self._command = run.command
        self._state = run.state
        n, log = run.ticks, run.log
        saturated = np.abs(log["tau"]) >= self.controller_config.torque_limit - 1e-9
        states = log["state"]
        dq = states[:, STATE_SLICES["dq"]]
        return {"fall_cause": run.fall_cause,
                "torque_saturation": float(saturated.mean()) if n else 0.0,
                "quat": states[:, STATE_SLICES["base_quat"]], "lin": states[:, STATE_SLICES["base_lin_vel"]],
                "wz": states[:, STATE_SLICES["base_ang_vel"].start + 2], "com_z": log["com_z"],
                "foot_v": log["foot_vel"][:, :, :2], "stance": log["stance"],
                "power": np.abs(log["tau"] * dq).sum(axis=1),
                "cmd": log["command"], "foot_z": log["foot_pos"][:, :, 2],
                "pushes": run.pushes, "fallen": run.fallen, "ticks": n}

    # ======================================================================= decisions
    def _prepare_decision(self) -> None:
        """Everything about the next decision: its node, masks, nominal footholds, length."""
        ctrl = self._ctrl
        k0 = self._upcoming_node()
        self._k0 = k0
        swinging = ~self._gait.C[k0]
        lifting = self._gait.liftoff[k0]
        if self.decision == "step":
            self._settable = lifting.copy()
            self._next_ticks = int(self._gait.next_liftoff_gap[k0]) * self._tpn
        else:
            # Feet in the air at the next cycle whose target is not locked; lift-off clears
            # the lock of a foot (it starts a new swing).
            self._settable = swinging & ~(ctrl.locked & ~lifting)
            self._next_ticks = self._tpn
        state = self._state
        preview = ctrl.preview(state, self._kin_obs)   # also updates the observation's kinematics
        self._yaw = yaw_from_quat(state.base_quat)
        gait = self._gait
        td = gait.td_nodes[k0]
        t_td = np.where(np.isfinite(td), td, 0.0) * gait.node_dt
        t_stance = gait.stance_nodes[k0] * gait.node_dt
        self._t_td, self._t_stance = t_td, t_stance
        # The action's reference: the heuristic foothold the next cycle computes (velocity
        # feedback from the measured state), which the controller re-computes every cycle.
        self._nominal = ctrl.heuristic_footholds(preview.x0, preview.command, t_stance, t_td)
        self._reference_command = preview.command
        self._command_nominal = self._nominal_at(state.base_pos[:2], self._yaw, preview.raw_command,
                                                 t_td, t_stance)

    def _nominal_at(self, base_xy, yaw, cmd, t_td, t_stance) -> np.ndarray:
        """The heuristic foothold at the commanded velocity: each shoulder's ground projection
        at mid-stance under the constant command (touchdown + ``t_stance/2`` of the
        shoulder's commanded velocity, yaw rate included), plus the capture-point term
        ``½·√(h/g)·(v_cmd × ω_cmd)`` (the velocity-feedback term vanishes at ``v = v_cmd``).
        Without that term a turning walk has no centripetal support and drifts outward."""
        v = np.asarray(cmd[:2], dtype=float)
        wz = float(cmd[2])
        t_mid = t_td + 0.5 * t_stance                                    # (4,)
        base_mid = base_xy + arc_displacement(yaw, v, wz, t_mid)         # (4, 2)
        capture = 0.5 * math.sqrt(self._ctrl.config.height / 9.81) * np.array([v[1] * wz, -v[0] * wz])
        return base_mid + rotate_xy(yaw + wz * t_mid, self._ctrl.shoulders_base + capture)

    # ======================================================================= helpers (API)
    def settable_feet(self) -> np.ndarray:
        """(4,) bool: the feet whose action entries the next decision applies (the other
        entries are ignored), FL FR HL HR; the same as ``info["settable"]``."""
        self._require_reset()
        return self._settable.copy()

    def nominal_footholds(self) -> np.ndarray:
        """(4, 2) world xy nominal footholds of the next decision (action zero), FL FR HL HR:
        the heuristic footholds (velocity feedback from the measured state) that the next MPC
        cycle computes, at each foot's next touchdown."""
        self._require_reset()
        return self._nominal.copy()

    def command_footholds(self) -> np.ndarray:
        """(4, 2) world xy *open-loop* footholds of the next decision: each shoulder's ground
        projection at mid-stance under the command in effect, from the measured base pose,
        plus the capture-point term at the commanded velocity, without velocity feedback
        (the action reference of earlier versions; :class:`agents.NominalPolicy` steps on
        them)."""
        self._require_reset()
        return self._command_nominal.copy()

    def action_to_footholds(self, action) -> np.ndarray:
        """World xy footholds ``(4, 2)`` an action selects at the next decision.

        :param action: ``(8,)`` action; clipped to ``[-1, 1]`` as :meth:`step` does; NaN, inf
            or another shape raise ``ValueError``.
        :returns: ``nominal + R_z(yaw)·action_scale·action`` per foot (all four feet, also
            those whose entries the next step ignores).
        """
        self._require_reset()
        a, _ = self._check_action(action)
        return self._action_world(a)

    def footholds_to_action(self, world_xy, reference: tuple | None = None) -> np.ndarray:
        """Action ``(8,)`` float32 that places the feet at world xy ``(4, 2)`` at the next
        decision (inverse of :meth:`action_to_footholds`; not clipped, so targets farther
        than ``action_scale`` from the nominal give entries outside ``[-1, 1]``).

        :param world_xy: ``(4, 2)`` world xy, FL FR HL HR (finite).
        :param reference: ``(nominal (4, 2), yaw (4,))`` to express the offsets against
            instead of the decision's nominal and base yaw, e.g. :meth:`nominal_along` of a
            predicted motion, so that the target the controller finally fixes is ``world_xy``
            when the base moves as predicted.
        """
        self._require_reset()
        w = check_vector("world_xy", world_xy, (4, 2), "a finite (4, 2) array of world xy")
        if reference is None:
            nominal, yaw = self._nominal, self._yaw
        else:
            nominal = check_vector("reference nominal", reference[0], (4, 2), "a finite (4, 2) array of world xy")
            yaw = check_vector("reference yaw", reference[1], (4,), "4 finite yaw angles (rad)")
        local = rotate_xy(-np.asarray(yaw, dtype=float), w - nominal)
        return (local / self.action_scale).reshape(8).astype(np.float32)

    def nominal_along(self, states) -> tuple[np.ndarray, np.ndarray]:
        """The nominal footholds, and the yaws, to which the controller will add each foot's
        offset when it last sets that foot's target, if the base follows ``states``.

        With ``track_nominal`` the controller re-computes the nominal (the heuristic foothold
        from the measured state) and adds the held offset, rotated by the measured yaw, at
        every MPC cycle until the target locks. A planner that predicts the base motion (an
        MPC plan) must express its footholds against the nominal of that last cycle: against
        the decision's nominal, the velocity change it predicts would be counted twice, once
        in its own footholds and once more by the heuristic's velocity feedback (period-2
        oscillations of the trot that grow until a fall).

        :param states: ``(K, 12)`` centroidal states (CoM, rpy, v, ω; world) at the MPC cycles
            from the next one on, ``mpc_dt`` apart (``Plan.states`` of the next cycle's problem).
        :returns: ``nominal (4, 2)`` world xy and ``yaw (4,)``, per foot. The last update is
            the cycle that locks the target (``decision="step"``) or the next cycle
            (``"cycle"``, whose next decision sets new offsets); with ``track_nominal=False``
            the world target is fixed at the decision: the decision's nominal and yaw.
        """
        self._require_reset()
        states = np.asarray(states, dtype=float)
        if states.ndim != 2 or states.shape[1] != 12 or states.shape[0] < 1 or not np.all(np.isfinite(states)):
            raise ValueError(f"states must be a finite (K >= 1, 12) array, got shape {states.shape}")
        if not self.track_nominal:
            return self._nominal.copy(), np.full(4, self._yaw)
        dt = self._gait.node_dt
        if self.decision == "step":
            lock = self.controller_config.lock_time
            # the cycle that locks the target, at the latest the last one before touchdown
            k = np.minimum(np.ceil((self._t_td - lock - 1e-9) / dt), np.ceil(self._t_td / dt - 1e-9) - 1)
            k = np.clip(k, 0, states.shape[0] - 1).astype(int)
        else:
            k = np.zeros(4, dtype=int)
        nominal = np.empty((4, 2))
        for kk in np.unique(k):           # the feet of one decision share one or two cycles
            feet = k == kk
            t_rem = np.maximum(self._t_td - kk * dt, 0.0)
            holds = self._ctrl.heuristic_footholds(states[kk], self._reference_command, self._t_stance, t_rem)
            nominal[feet] = holds[feet]
        return nominal, states[k, 5].copy()

    def _require_reset(self) -> None:
        if not self._ready:
            raise RuntimeError("call reset() first")

    # ======================================================================= observation
    def _observation(self) -> np.ndarray:
        # self._kin_obs was updated on self._state by _prepare_decision
        scan = None if self._terrain.is_flat else height_scan(self._terrain, self._nominal, self._yaw)
        return build_observation(self._state, self._kin_obs, self._command, self._sim.contacts().foot_contact,
                                 self._k0, self._gait.N, self._gait.next_event[self._k0], self._prev_action,
                                 scan=scan)

    def _decision_info(self) -> dict:
        ctrl = self._ctrl
        return {
            "t": self._tick * self._dt,
            "command": self._command.copy(),
            "command_in_effect": ctrl.current_command(),
            "liftoff": self._gait.liftoff[self._k0].copy(),
            "settable": self._settable.copy(),
            "nominal_footholds": self._nominal.copy(),
            "targets": np.array(ctrl.targets, dtype=float),
            "time_to_touchdown": self._t_td.copy(),
            "stance_duration": self._t_stance.copy(),
            "base_yaw": float(self._yaw),
            "scenario": self._scenario.to_dict(),
        }

    # ======================================================================= rendering
    def render(self):
        """``"rgb_array"``: (240, 320, 3) uint8 image from a camera following the base, with
        the controller's landing targets (filled squares) and the next decision's nominal
        footholds (outlined squares) drawn over it, colours FL red, FR green, HL blue,
        HR yellow (markers are not occluded). ``"human"``: updates the GUI camera and
        markers; returns ``None``. ``None`` mode: returns ``None``."""
        if self.render_mode == "rgb_array":
            self._require_reset()
            return render_rgb(self._sim, self._state.base_pos, self._ctrl.targets, self._nominal)
        if self.render_mode == "human":
            self._require_reset()
            self._render_human()
        return None

    def _render_human(self) -> None:
        self._human.update(self._sim, self._state.base_pos, self._ctrl.targets, self._nominal,
                           self._tick, self._dt)

    # ======================================================================= lifetime
    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        sim, self._sim = getattr(self, "_sim", None), None
        if sim is not None:
            sim.close()
        self._ready = False

"""The 1 kHz loop of simulator and controller: scheduled events, the control step, the
physics step and the fall check, written once for the Gymnasium env
(:class:`envs.footstep.Solo12FootstepEnv`) and :func:`envs.walking.run_walk`.

One rule for each thing both of them do:

* an event at time ``t`` (a push ``(t, ix, iy)``, a command change ``(t, vx, vy, wz)``) acts
  on tick ``round(t / dt)`` (:func:`event_tick`), before that tick's control step, pushes
  first: an impulse at ``t`` is felt by the physics step from ``t`` to ``t + dt``;
* the fall criteria (:func:`envs.termination.is_fallen`) are checked after every
  :data:`FALL_CHECK_TICKS`-th physics step counted from the reset (10 ms), and the loop
  stops at the first fall.

What a caller wants to keep of each tick it names from :data:`CHANNELS`; a run returns those
rows as arrays: each tick keeps a reference per channel (the readers hand out arrays that
nothing writes afterwards: the simulator and the kinematics make new ones every tick), copied
into the arrays once after the loop, and the derived quantities are left to numpy.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .controller import LocomotionController
from .sim import STATE_SIZE, SimState, Solo12Sim
from .termination import fall_cause, is_fallen

__all__ = ["CHANNELS", "FALL_CHECK_TICKS", "TickLoop", "TickRun", "event_tick"]

#: The fall criteria are checked after every this many 1 kHz ticks (10 ms).
FALL_CHECK_TICKS = 10

#: What a :class:`TickLoop` can record of a tick: name → (shape of one row, dtype). All but
#: ``next_state`` are taken after the control step, before the physics step: the state the
#: controller stepped from, its torques, the ramped command in effect, its kinematics (CoM
#: height, feet) and stance legs; ``next_state`` is the state after the physics step.
CHANNELS: dict[str, tuple[tuple[int, ...], type]] = {
    "state": ((STATE_SIZE,), float),
    "tau": ((12,), float),
    "command": ((3,), float),
    "com_z": ((), float),
    "foot_pos": ((4, 3), float),
    "foot_vel": ((4, 3), float),
    "stance": ((4,), bool),
    "next_state": ((STATE_SIZE,), float),
}

# How each channel reads a tick: from the controller, the state it stepped from and its torques
# (an object that is not written after the tick: the run keeps it until its end).
_READERS: dict[str, Callable[[LocomotionController, SimState, np.ndarray], object]] = {
    "state": lambda ctrl, state, tau: state.vector,
    "tau": lambda ctrl, state, tau: tau,
    "command": lambda ctrl, state, tau: ctrl.current_command(),
    "com_z": lambda ctrl, state, tau: ctrl.kin.com[2],
    "foot_pos": lambda ctrl, state, tau: ctrl.kin.foot_pos,
    "foot_vel": lambda ctrl, state, tau: ctrl.kin.foot_vel,
    "stance": lambda ctrl, state, tau: ctrl.stance,
}


def _rows(name: str, rows: list) -> np.ndarray:
    """The recorded rows of channel ``name`` as one array (``(0, ...)`` for none)."""
    shape, dtype = CHANNELS[name]
    return np.array(rows, dtype=dtype) if rows else np.empty((0, *shape), dtype=dtype)


def _next_tick(ticks: list[int], i: int, never: int) -> int:
    """Tick of the ``i``-th event, ``never`` when there is none."""
    return ticks[i] if i < len(ticks) else never


def event_tick(t: float, dt: float) -> int:
    """The tick on which an event at time ``t`` (s) acts, with ticks of ``dt`` s."""
    return int(round(t / dt))


@dataclass(frozen=True)
class TickRun:
    """What one :meth:`TickLoop.run` did."""

    #: the state after the last tick run
    state: SimState
    #: ticks run: those asked for, fewer when the robot fell
    ticks: int
    #: whether the fall check found a fall (the run stopped on that tick)
    fallen: bool
    #: :func:`envs.termination.fall_cause` of the fall, ``None`` without one
    fall_cause: str | None
    #: pushes ``(t, ix, iy)`` applied during the run
    pushes: tuple
    #: the last command ``(vx, vy, wz)`` a command change set during the run, ``None`` if none
    command: np.ndarray | None
    #: the recorded rows of each channel asked for (:data:`CHANNELS`)
    log: dict[str, np.ndarray]


class TickLoop:
    """The 1 kHz loop of one episode, from the reset of ``sim`` and ``ctrl`` on.

    :param sim: the simulator, just reset (tick 0).
    :param ctrl: the controller, reset on the simulator's state; its ``config.dt`` must be
        the simulator's ``dt``.
    :param pushes: ``(t, ix, iy)`` horizontal impulses (N·s) on the base, sorted by time.
    :param command_changes: ``(t, vx, vy, wz)`` new commands (ramped in), sorted by time.
    :param record: the :data:`CHANNELS` to record.
    :param log_every: record the ticks whose index (from the reset) is a multiple of this.
    :raises ValueError: naming the argument, for an unknown channel, ``log_every < 1``,
        mismatched time steps or unsorted events.
    """

    def __init__(self, sim: Solo12Sim, ctrl: LocomotionController, *, pushes: Sequence = (),
                 command_changes: Sequence = (), record: Sequence[str] = (), log_every: int = 1) -> None:
        unknown = [name for name in record if name not in CHANNELS]
        if unknown:
            raise ValueError(f"record must name channels of {tuple(CHANNELS)}, got {unknown[0]!r}")
        if int(log_every) != log_every or log_every < 1:
            raise ValueError(f"log_every must be an integer >= 1, got {log_every!r}")
        if abs(ctrl.config.dt - sim.dt) > 1e-12:
            raise ValueError(f"controller dt ({ctrl.config.dt}) must equal the simulator's dt ({sim.dt})")
        self.sim, self.ctrl, self.dt = sim, ctrl, sim.dt
        self._pushes = tuple(pushes)
        self._changes = tuple(command_changes)
        self._push_ticks = [event_tick(p[0], self.dt) for p in self._pushes]
        self._change_ticks = [event_tick(c[0], self.dt) for c in self._changes]
        for name, ticks in (("pushes", self._push_ticks), ("command_changes", self._change_ticks)):
            if any(b < a for a, b in zip(ticks, ticks[1:])):
                raise ValueError(f"{name} must be sorted by time")
        self._record = tuple(record)
        self.log_every = int(log_every)
        #: ticks run since the reset
        self.tick = 0
        self._push_idx = 0
        self._change_idx = 0

    def run(self, state: SimState, n_ticks: int,
            on_tick: Callable[[int, SimState], None] | None = None) -> TickRun:
        """Run ``n_ticks`` ticks from ``state`` (the simulator's current state), stopping at a fall.

        :param state: the state the first control step reads (the last run's ``state``).
        :param n_ticks: ticks to run, >= 0.
        :param on_tick: optional ``callable(tick, state)`` after each physics step, with the
            tick count since the reset and the new state.
        """
        if n_ticks < 0:
            raise ValueError(f"n_ticks must be >= 0, got {n_ticks}")
        sim, ctrl, every = self.sim, self.ctrl, self.log_every
        start = self.tick
        never = start + n_ticks + 1          # past this run: no event left in it
        next_push = _next_tick(self._push_ticks, self._push_idx, never)
        next_change = _next_tick(self._change_ticks, self._change_idx, never)
        rows = {name: [] for name in self._record}
        before = [(rows[name].append, _READERS[name]) for name in self._record if name != "next_state"]
        after = rows["next_state"].append if "next_state" in rows else None
        applied, command = [], None
        fallen = False
        for tick in range(start, start + n_ticks):
            while next_push <= tick:
                push = self._pushes[self._push_idx]
                sim.apply_push((push[1], push[2], 0.0))
                applied.append(tuple(push))
                self._push_idx += 1
                next_push = _next_tick(self._push_ticks, self._push_idx, never)
            while next_change <= tick:
                command = np.array(self._changes[self._change_idx][1:], dtype=float)
                ctrl.set_command(command, ramp=True)
                self._change_idx += 1
                next_change = _next_tick(self._change_ticks, self._change_idx, never)
            tau = ctrl.step(state)
            recorded = tick % every == 0
            if recorded:
                for keep, read in before:
                    keep(read(ctrl, state, tau))
            sim.step(tau)
            self.tick = tick + 1
            state = sim.state()
            if recorded and after is not None:
                after(state.vector)
            if on_tick is not None:
                on_tick(self.tick, state)
            if self.tick % FALL_CHECK_TICKS == 0 and is_fallen(sim, state.base_pos, state.base_quat):
                fallen = True
                break
        return TickRun(state=state, ticks=self.tick - start, fallen=fallen,
                       fall_cause=fall_cause(sim, state.base_pos, state.base_quat) if fallen else None,
                       pushes=tuple(applied), command=command,
                       log={name: _rows(name, kept) for name, kept in rows.items()})

"""The one 1 kHz loop (envs.tick_loop): events on the tick round(t / dt), the fall check after
every tenth tick, the recorded channels, and run_walk keeping to the same rules."""

from __future__ import annotations

import numpy as np
import pytest

from envs.controller import ControllerConfig, LocomotionController
from envs.kinematics import Kinematics
from envs.sim import STATE_SIZE, STATE_SLICES, Solo12Sim
from envs.tick_loop import CHANNELS, FALL_CHECK_TICKS, TickLoop, event_tick
from envs.walking import run_walk


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


@pytest.fixture()
def sim():
    with Solo12Sim() as s:
        yield s


def _loop(sim: Solo12Sim, kin: Kinematics, **kwargs) -> tuple[TickLoop, object]:
    ctrl = LocomotionController(ControllerConfig(), kin)
    state = sim.reset()
    ctrl.reset(state)
    return TickLoop(sim, ctrl, **kwargs), state


def test_event_tick_rounds_to_the_nearest_tick():
    assert [event_tick(t, 0.001) for t in (0.0, 0.0004, 0.0006, 0.05, 0.0506, 3.08)] == [0, 0, 1, 50, 51, 3080]


def test_push_acts_on_the_tick_of_its_rounded_time(sim, kin):
    """A push at 0.0506 s acts before the physics step of tick 51: the base's lateral speed
    jumps across that step (by about impulse / mass: the base link moves a little faster
    than the whole robot's centre of mass) and not across the step before."""
    impulse = 1.0
    loop, state = _loop(sim, kin, pushes=[(0.0506, 0.0, impulse)], record=("state", "next_state"))
    first = loop.run(state, 51)
    assert first.pushes == () and loop.tick == 51
    second = loop.run(first.state, 2)
    assert second.pushes == ((0.0506, 0.0, impulse),)
    vy = STATE_SLICES["base_lin_vel"].start + 1
    jump = second.log["next_state"][0, vy] - second.log["state"][0, vy]
    assert 0.8 * impulse / sim.total_mass < jump < 1.5 * impulse / sim.total_mass
    assert abs(first.log["next_state"][-1, vy] - first.log["state"][-1, vy]) < 0.05


def test_command_change_acts_on_its_tick_and_is_returned(sim, kin):
    loop, state = _loop(sim, kin, command_changes=[(0.0104, 0.2, 0.0, 0.1)], record=("command",))
    first = loop.run(state, 10)
    assert first.command is None
    second = loop.run(first.state, 1)
    np.testing.assert_array_equal(second.command, [0.2, 0.0, 0.1])
    np.testing.assert_array_equal(loop.ctrl.command, [0.2, 0.0, 0.1])
    # ramped in from zero: the command in effect right after the change is still ~0
    assert np.all(np.abs(second.log["command"][0]) < 1e-2)


def test_fall_check_runs_after_every_tenth_tick_from_the_reset(sim, kin):
    """An upside-down robot is fallen from the start: the loop stops after tick 10 whether
    the run started at tick 0 or at tick 3, and names the cause."""
    ctrl = LocomotionController(ControllerConfig(), kin)
    state = sim.reset(base_pos=(0.0, 0.0, 0.3), base_quat=(1.0, 0.0, 0.0, 0.0))
    ctrl.reset(state)
    loop = TickLoop(sim, ctrl)
    head = loop.run(state, 3)
    assert not head.fallen and head.ticks == 3
    run = loop.run(head.state, 25)
    assert run.fallen and run.ticks == FALL_CHECK_TICKS - 3 and loop.tick == FALL_CHECK_TICKS
    assert run.fall_cause is not None


def test_recorded_channels_shapes_and_log_every(sim, kin):
    loop, state = _loop(sim, kin, record=tuple(CHANNELS), log_every=10)
    run = loop.run(state, 25)                # ticks 0, 10, 20 are recorded
    for name, (shape, dtype) in CHANNELS.items():
        assert run.log[name].shape == (3, *shape) and run.log[name].dtype == dtype, name
    np.testing.assert_array_equal(run.log["state"][0], state.vector)
    assert run.log["state"].shape[1] == STATE_SIZE
    more = loop.run(run.state, 10)           # ticks 25-34: only tick 30
    assert more.log["tau"].shape == (1, 12)
    assert np.all(np.abs(run.log["tau"]) <= loop.ctrl.config.torque_limit)
    last = loop.run(more.state, 1)           # tick 35: not recorded, the state still returned
    assert last.log["next_state"].shape == (0, STATE_SIZE) and last.ticks == 1


def test_bad_arguments_name_the_field(sim, kin):
    ctrl = LocomotionController(ControllerConfig(), kin)
    with pytest.raises(ValueError, match="record must name channels of .*, got 'torque'"):
        TickLoop(sim, ctrl, record=("torque",))
    with pytest.raises(ValueError, match="log_every must be an integer >= 1, got 0"):
        TickLoop(sim, ctrl, log_every=0)
    with pytest.raises(ValueError, match="pushes must be sorted by time"):
        TickLoop(sim, ctrl, pushes=[(0.2, 1.0, 0.0), (0.1, 1.0, 0.0)])
    with pytest.raises(ValueError, match="n_ticks must be >= 0, got -1"):
        TickLoop(sim, ctrl).run(sim.reset(), -1)
    with pytest.raises(ValueError, match=r"controller dt \(0.002\) must equal the simulator's dt \(0.001\)"):
        TickLoop(sim, LocomotionController(ControllerConfig(dt=0.002, mpc_dt=0.02), kin))


def test_walk_push_between_ticks_is_the_push_on_the_rounded_tick():
    """run_walk applies a push by the env's rule: at 0.3004 s it is the push at 0.300 s, to
    the bit, and differs from the push at 0.301 s."""
    def end(t_push: float) -> np.ndarray:
        walk = run_walk("heuristic", duration=0.5, seed=2, pushes=[(t_push, 0.0, 1.5)])
        return walk.base_pos[-1]

    np.testing.assert_array_equal(end(0.3004), end(0.300))
    assert np.abs(end(0.301) - end(0.300)).max() > 1e-6


def test_walk_refuses_a_push_after_its_last_tick():
    run_walk("heuristic", duration=0.02, pushes=[(0.0194, 0.1, 0.0)])   # tick 19 of 20
    late = r"push time must be before the end of the run \(duration 0.02 s\), got 0.0196"
    with pytest.raises(ValueError, match=late):
        run_walk("heuristic", duration=0.02, pushes=[(0.0196, 0.1, 0.0)])

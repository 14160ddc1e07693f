"""The handover search finds the decision from which another policy still saves an episode."""

import numpy as np
import pytest

from agents import MPCExpert, ZeroPolicy
from benchmarks import handover as ho
from envs.footstep_env import Solo12FootstepEnv


class _Unwrapped:
    scenario = type("S", (), {"pushes": ((0.5, 3.0, 0.0),)})()


class _FatedEnv:
    """A stand-in env, 0.16 s a decision: an action > 0.5 chosen at decision 3 makes the
    robot fall at decision 5; otherwise the episode ends walking after 8 decisions."""

    unwrapped = _Unwrapped()

    def reset(self, seed=None):
        self.n, self.doomed = 0, False
        return np.zeros(1), {"t": 0.0}

    def step(self, action):
        self.doomed |= self.n == 3 and float(action[0]) > 0.5
        self.n += 1
        fell = self.doomed and self.n == 6
        return np.zeros(1), 0.0, fell, self.n == 8 and not fell, {"t": 0.16 * self.n}


class _Const:
    def __init__(self, value):
        self.value = value

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full(8, self.value, dtype=np.float32), state


def test_the_handover_is_the_decision_that_lost_the_episode(monkeypatch):
    monkeypatch.setattr(ho.evaluate, "policy_on", lambda name, env, seed=0: _Const(0.0))
    row = ho.handover_episode(_FatedEnv(), _Const(1.0), seed=7, other="zero", max_back=12)
    assert not row["success"] and row["other_success"]
    assert row["fall_decision"] == 5 and row["fall_t"] == pytest.approx(0.96)
    # the push at 0.5 s hits the step of decision 3 (0.48-0.64 s), the decision that doomed it
    assert row["push_decision"] == 3 and row["handover"] == 3 and row["handover_vs_push"] == 0
    assert row["where"] == "the push's step" and row["push"] == pytest.approx(3.0)
    # searching back fewer decisions than the fall lies after the doom finds nothing
    short = ho.handover_episode(_FatedEnv(), _Const(1.0), seed=7, max_back=2)
    assert short["handover"] is None and short["where"] == "not found"
    summary = ho.summarize([row, short, {"success": True, "other_success": None}])
    assert summary["episodes"] == 3 and summary["falls"] == 2 and summary["other_walks"] == 2
    assert summary["where"]["the push's step"] == 1 and summary["where"]["not found"] == 1


def test_classify_orders_the_handover_against_the_push():
    assert ho.classify(5, 3) == "after the push"
    assert ho.classify(3, 3) == "the push's step"
    assert ho.classify(1, 3) == "before the push"
    assert ho.classify(2, None) == "no push"
    assert ho.classify(None, 3) == "not found"


@pytest.mark.slow
def test_a_replay_repeats_the_policy_up_to_the_handover():
    env = Solo12FootstepEnv(episode_seconds=1.0, push_impulse_range=(2.0, 2.0), push_interval_range=(0.4, 0.4))
    try:
        mpc = ho._play(env, MPCExpert(env), seed=3)
        never = ho._play(env, ho.Handover(MPCExpert(env), ZeroPolicy(), k=10**6), seed=3)
        zero = ho._play(env, ZeroPolicy(), seed=3)
        at_once = ho._play(env, ho.Handover(MPCExpert(env), ZeroPolicy(), k=0), seed=3)
    finally:
        env.close()
    assert never == mpc and at_once == zero


def test_bad_input_exits_2(capsys):
    for argv, field in ((["--episodes", "0"], "--episodes"), (["--max-back", "0"], "--max-back"),
                        (["--env-kwargs", "{"], "env-kwargs")):
        with pytest.raises(SystemExit) as exc:
            ho.main(argv)
        assert exc.value.code == 2
        assert field in capsys.readouterr().err

"""The fall-analysis tool records why and when episodes fall."""

import numpy as np
import pytest

from agents import ZeroPolicy
from benchmarks.fall_analysis import fall_episode, main, summarize
from envs.footstep_env import Solo12FootstepEnv


@pytest.mark.slow
def test_a_hard_push_is_recorded_as_a_fall_with_its_cause():
    env = Solo12FootstepEnv(episode_seconds=2.0, push_impulse_range=(8.0, 8.0), push_interval_range=(0.5, 0.5))
    try:
        out = fall_episode(env, ZeroPolicy(), seed=1)
    finally:
        env.close()
    assert not out["success"]
    fall = out["fall"]
    assert fall["cause"] in ("height", "roll", "pitch") or fall["cause"].startswith("contact:")
    assert 0.5 < fall["t"] < 2.0
    assert fall["push"] == pytest.approx(8.0)
    assert 0.0 <= fall["since_push"] < fall["t"]
    assert 0.0 <= fall["phase"] < 1.0
    assert fall["vs_nominal"] == 0.0          # the zero action steps on the nominal
    assert 0.0 <= fall["saturation"] <= 1.0
    rows = summarize([fall, dict(fall, t=fall["t"] + 1.0)])
    assert rows[0]["falls"] == 2 and rows[0]["mean_t"] == pytest.approx(fall["t"] + 0.5)


@pytest.mark.slow
def test_a_walk_without_falls_and_bad_input(capsys):
    env = Solo12FootstepEnv(episode_seconds=1.0)
    try:
        out = fall_episode(env, ZeroPolicy(), seed=0)
    finally:
        env.close()
    assert out["success"] and out["fall"] is None
    with pytest.raises(SystemExit) as exc:
        main(["--episodes", "0"])
    assert exc.value.code == 2
    assert "--episodes" in capsys.readouterr().err


@pytest.mark.slow
def test_terrain_landings_are_counted():
    env = Solo12FootstepEnv(episode_seconds=3.0, terrain="stones", terrain_difficulty=0.5, action_scale=0.2)
    try:
        out = fall_episode(env, ZeroPolicy(), seed=2)
    finally:
        env.close()
    land = out["landings"]
    assert land["n"] > 0 and 0 <= land["near_edge"] <= land["n"] and land["pit"] >= 1   # blind: into a gap
    assert not out["success"] and out["fall"]["cause"] == "pit"
    clearance = out["fall"]["min_clearance"]
    assert clearance is not None and (np.isnan(clearance) or clearance >= 0.0)
    # the pits between d = 0.5 stones are 3.5-7.5 cm wide (envs.terrain's table, jitter included)
    assert 0.035 - 1e-9 <= out["fall"]["gap_width"] <= 0.075 + 1e-9
    assert isinstance(out["fall"]["scan_saw_pit"], bool)

"""The fall-analysis tool records why and when episodes fall."""

import math
from pathlib import Path

import numpy as np
import pytest

from agents import MPCExpert, ZeroPolicy
from benchmarks.fall_analysis import (capture_point, compare_fatal, fall_episode, main, pit_entry, reach_excess,
                                      summarize, summarize_pushes)
from envs.footstep_env import Solo12FootstepEnv
from envs.robot_model import FOOT_RADIUS, STANDING_Q
from envs.terrain import Terrain
from train import evaluate

ROOT = Path(__file__).resolve().parents[1]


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


class _ConstantResidual:
    """A residual policy that always asks for the same residual."""

    def __init__(self, r: float) -> None:
        self.r = r

    def predict(self, obs, deterministic=True):
        return np.full(8, self.r, dtype=np.float32), None


@pytest.mark.slow
def test_a_residual_policy_is_analysed_on_the_action_the_env_receives():
    # residual 0.5 on a zero base at scale 0.3: the env receives 0.15 in every entry, so each
    # settable foot lands 0.15 · action_scale · √2 from the nominal (not the residual's 0.5)
    from agents import ResidualWrapper

    env = ResidualWrapper(Solo12FootstepEnv(episode_seconds=2.0, push_impulse_range=(8.0, 8.0),
                                            push_interval_range=(0.5, 0.5)), ZeroPolicy(), residual_scale=0.3)
    try:
        out = fall_episode(env, _ConstantResidual(0.5), seed=1)
        scale = env.unwrapped.action_scale
    finally:
        env.close()
    assert not out["success"]
    assert out["fall"]["vs_nominal"] == pytest.approx(0.15 * scale * math.sqrt(2), rel=1e-5)
    assert out["fall"]["clipped"] == 0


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
    # the pits between d = 0.5 stones are 3.5-7.5 cm wide (envs.terrain's table, jitter included),
    # up to √2 that across the crossing of two channels (here the foot lands in one)
    assert 0.035 - 1e-9 <= out["fall"]["gap_width"] <= 0.075 * math.sqrt(2.0) + 1e-9
    assert isinstance(out["fall"]["scan_saw_pit"], bool)
    pit = out["fall"]["pit"]
    assert pit["entry"] in ("stance", "swing") and pit["foot"] in ("FL", "FR", "HL", "HR")
    assert pit["t"] <= out["fall"]["t"] + 1e-9


def _pit_log(xy_path, stance, knee_sign=1.0, sink_at=None):
    """A 1 kHz log of foot FL moving along ``xy_path`` (n, 2) at the standing height, its
    sole dropping 3 cm below the tops from tick ``sink_at`` on."""
    n = len(xy_path)
    feet = np.zeros((n, 4, 2))
    feet[:, 0] = xy_path
    z = np.full((n, 4), FOOT_RADIUS)
    if sink_at is not None:
        z[sink_at:, 0] = FOOT_RADIUS - 0.03
    knee = np.tile(STANDING_Q[2::3], (n, 1)) * 0.05   # nearly straight legs
    knee[:, 0] *= knee_sign
    return {"t": np.arange(n) * 0.001, "stance": np.tile(np.asarray(stance, dtype=bool)[:, None], (1, 4)),
            "feet": feet, "foot_z": z, "knee": knee}


def test_pit_entry_tells_a_slip_after_landing_from_a_swing_into_the_pit():
    terrain = Terrain("gaps", 0.9, seed=0)
    x0, y0, x1, y1 = terrain.rectangles[1]          # the first strip after the platform
    inside = np.array([x1 - 0.03, (y0 + y1) / 2])
    pit = np.array([x1 + 0.02, inside[1]])          # 2 cm past its far edge: the pit before the next strip
    assert np.isnan(terrain.edge_clearance(pit[None])[0])
    path = np.linspace(inside, pit, 50)
    landed, target = [(0.0, 0, inside)], [(-0.01, 0, inside + [0.004, 0.003])]
    # landed 3 cm from the edge, then slid 5 cm in stance with its knee through straight
    slip = pit_entry(_pit_log(path, [True] * 50, knee_sign=-1.0, sink_at=40), landed, target, terrain)
    assert slip["entry"] == "stance" and slip["foot"] == "FL"
    assert slip["t"] == pytest.approx(0.040)
    assert slip["since_touchdown"] == pytest.approx(0.040)
    assert slip["slid"] == pytest.approx(np.linalg.norm(path[40] - inside), abs=1e-12)
    assert slip["landing_error"] == pytest.approx(0.005, abs=1e-12)
    assert slip["touchdown_clearance"] == pytest.approx(0.03, abs=1e-9)
    assert slip["knee_at_touchdown"] == pytest.approx(0.05 * 1.6)
    assert slip["knee_flipped"] is True
    same_knee = pit_entry(_pit_log(path, [True] * 50, sink_at=40), landed, target, terrain)
    assert same_knee["knee_flipped"] is False
    # in the air over the pit, short of a target on the next strip
    nx0, _, nx1, _ = terrain.rectangles[2]
    on_next = np.array([(nx0 + nx1) / 2, inside[1]])
    swing = pit_entry(_pit_log(path, [False] * 50, sink_at=45), [], [(0.0, 0, on_next)], terrain)
    assert swing["entry"] == "swing" and swing["slid"] is None and swing["knee_flipped"] is None
    assert swing["vs_target"] == pytest.approx(np.linalg.norm(path[45] - on_next), abs=1e-12)
    assert swing["target_clearance"] == pytest.approx((nx1 - nx0) / 2, abs=1e-9)
    assert pit_entry(_pit_log(path, [True] * 50), landed, target, terrain) is None   # no foot went in
    # a foot that went in on the last tick is only in the state after it
    last = np.zeros((4, 3))
    last[:, 2] = FOOT_RADIUS
    last[0] = [*path[-1], FOOT_RADIUS - 0.03]
    late = pit_entry(_pit_log(path, [True] * 50), landed, target, terrain, final_feet=last)
    assert late["entry"] == "stance" and late["t"] == pytest.approx(0.050)
    assert late["slid"] == pytest.approx(np.linalg.norm(path[-1] - inside), abs=1e-12)


# ---------------------------------------------------------------- pushes and the decisions after them

STILL = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))


def _pushed(impulse: float, expert: bool = False, seed: int = 3) -> dict:
    """A trot in place with one push of ``impulse`` N·s at 0.955 s, 5 ms before a decision,
    walked by the zero action or the MPC expert."""
    env = Solo12FootstepEnv(episode_seconds=1.8, command_range=STILL, command_change_prob=0.0,
                            push_impulse_range=(impulse, impulse), push_interval_range=(0.955, 0.955))
    try:
        out = fall_episode(env, MPCExpert(env) if expert else ZeroPolicy(), seed=seed)
        out["mass"] = env.unwrapped.controller.kin.total_mass
        out["height"] = env.unwrapped.controller.config.height
    finally:
        env.close()
    return out


def test_reach_excess_and_capture_point_have_their_formulas():
    centre = np.array([[0.19, 0.15], [0.19, -0.15], [-0.19, 0.15], [-0.19, -0.15]])
    reach = (0.15, 0.12, 0.04)
    rel = centre + np.array([[0.20, 0.0],      # 5 cm past the forward bound
                             [0.0, 0.05],      # FR 5 cm inward: 1 cm past r_in
                             [0.0, 0.13],      # HL 13 cm outward: 1 cm past r_out
                             [-0.1, -0.1]])    # HR inside
    np.testing.assert_allclose(reach_excess(rel, centre, reach), [0.05, 0.01, 0.01, 0.0], atol=1e-12)
    np.testing.assert_allclose(reach_excess(centre, centre, reach), 0.0)
    # p + v·sqrt(h/g): 1 m/s at h = g / 100 moves it 0.1 m
    np.testing.assert_allclose(capture_point([1.0, 2.0], [1.0, -2.0], 9.81 / 100, 9.81), [1.1, 1.8])


@pytest.mark.slow
def test_a_push_moves_the_capture_point_by_impulse_over_mass():
    strong, faint = _pushed(2.0), _pushed(0.01)
    p, q = strong["pushes"][0], faint["pushes"][0]
    assert p["t"] == pytest.approx(0.955) and p["impulse"] == pytest.approx(2.0) and not p["fatal"]
    # the faint push is the same scenario without the impulse: its jump is the trot's own drift
    expected = 2.0 / strong["mass"] * np.sqrt(strong["height"] / 9.81)          # 0.119 m
    assert abs(p["cp_jump"] - q["cp_jump"] - expected) < 0.1 * expected
    assert abs(q["cp_jump"]) < 0.02
    assert len(p["decisions"]) == 3 and p["decisions"][0]["t"] == pytest.approx(0.96)
    # 0.8 m/s · 0.148 s = 0.119 m along the push: past the reach box of some landing foot
    # (±0.15 m along x, 0.04 m inward), while the faint push leaves every one inside
    assert max(max(d["cp_excess"]) for d in p["decisions"][:1]) > 0.01
    assert all(max(d["cp_excess"]) == 0.0 for d in q["decisions"])
    for d in p["decisions"]:                   # the zero action steps on the nominal
        assert d["offset"] == [[0.0, 0.0]] * len(d["feet"]) and not any(d["clipped"])
        assert d["chosen_excess"] == d["nominal_excess"] and "fallback" not in d
    # the trot's schedule: lift-offs and touchdowns on the 20 ms grid, each within a period
    for times in (p["liftoff"], p["touchdown"]):
        assert all(0.0 < x <= 0.32 + 1e-9 for x in times)
        nodes = (np.array(times) + 0.955) / 0.02
        np.testing.assert_allclose(nodes, np.round(nodes), atol=1e-6)
    # shares of the 500 ticks of the window
    sat = np.array(p["saturation"]) * 500
    assert np.all((0 <= sat) & (sat <= 500)) and np.allclose(sat, np.round(sat), atol=1e-6)
    # a 2 N·s push brings the feet closer together laterally than trotting in place does
    assert q["min_lateral_gap"] > 0.25 and p["min_lateral_gap"] < q["min_lateral_gap"]


@pytest.mark.slow
def test_landings_on_flat_ground_hit_their_targets():
    q = _pushed(0.01)["pushes"][0]
    errors = [e["error"] for e in q["landing_error"]]
    assert len(errors) >= 6                    # 0.5 s of a 0.32 s trot: three pairs of touchdowns
    assert max(errors) < 0.035                 # the swing's landing error (the region margin's 2-3 cm)
    assert all(0.0 <= e["t"] < 0.5 for e in q["landing_error"])
    assert all(e["vs_plan"] is None for e in q["landing_error"])


@pytest.mark.slow
def test_the_expert_records_its_plan_status_and_offsets():
    out = _pushed(2.0, expert=True)
    p = out["pushes"][0]
    for d in p["decisions"]:
        assert isinstance(d["fallback"], bool) and isinstance(d["converged"], bool) and d["status"]
        assert all(len(o) == 2 for o in d["offset"]) and len(d["clipped"]) == len(d["feet"])
        # the action box: a clipped foot sits at the box's edge, 0.1 m from the nominal per axis
        for off, clipped in zip(d["offset"], d["clipped"]):
            assert max(abs(x) for x in off) <= 0.1 + 1e-9
            assert not clipped or max(abs(x) for x in off) == pytest.approx(0.1)
    assert any(e["vs_plan"] is not None and e["vs_plan"] < 0.2 for e in p["landing_error"])


def test_push_summaries_and_the_comparison():
    def push(fatal, excess, err):
        dec = {"feet": [0, 3], "cp_excess": [excess, 0.0], "nominal_excess": [excess, 0.0], "chosen_excess": [0.0, 0.0],
               "offset": [[0.03, 0.04], [0.0, 0.0]], "along_push": [0.05, 0.0], "clipped": [True, False]}
        return {"t": 1.0, "impulse": 3.0, "fatal": fatal, "cp_jump": 0.2, "decisions": [dec],
                "liftoff": [0.1, 0.2, 0.2, 0.1], "touchdown": [0.2, 0.1, 0.1, 0.2], "saturation": [0.5, 0.0, 0.0, 0.1],
                "min_lateral_gap": -0.01 if fatal else 0.2, "force_mpc_failures": 0,
                "landing_error": [{"t": 0.1, "foot": 1, "error": err, "vs_chosen": err, "vs_plan": None}]}
    falls = [{"seed": 7, "success": False, "pushes": [push(True, 0.06, 0.04)]}]
    walks = [{"seed": 7, "success": True, "pushes": [push(False, 0.02, 0.01)]}]
    rows = summarize_pushes(falls + [dict(w, seed=8) for w in walks])
    assert [r["outcome"] for r in rows] == ["fatal", "survived"]
    fatal = rows[0]
    assert fatal["cp_excess"] == pytest.approx(0.03) and fatal["cp_out_of_reach"] == pytest.approx(0.5)
    assert fatal["offset"] == pytest.approx(0.025) and fatal["clipped"] == pytest.approx(0.5)
    # FL's nominal 6 cm beyond the reach box (more than REACH_OUT), HR's inside it
    assert fatal["nominal_beyond_reach"] == 0.5 and rows[1]["nominal_beyond_reach"] == 0.0
    assert fatal["along_push_beyond"] == pytest.approx(0.05) and fatal["along_push_within"] == pytest.approx(0.0)
    assert fatal["crossed"] == 1.0 and rows[1]["crossed"] == 0.0 and fatal["saturation_max_leg"] == 0.5
    assert fatal["first_touchdown"] == pytest.approx(0.1) and fatal["landing_error"] == pytest.approx(0.04)
    cmp = compare_fatal(falls, walks)
    assert [(r["seed"], r["who"]) for r in cmp] == [(7, "this"), (7, "other")]
    assert cmp[0]["cp_excess"] == pytest.approx(0.03) and cmp[1]["cp_excess"] == pytest.approx(0.01)
    assert compare_fatal(walks, falls) == []


@pytest.mark.parametrize("argv, needle", [
    (["--policy", "residual"], "--policy residual needs --checkpoint PATH"),
    (["--policy", "ppo", "--checkpoint", "no/such/run"], "checkpoint not found: no/such/run"),
    (["--policy", "ppo", "--checkpoint", "tests"], "checkpoint folder tests holds none of"),
])
def test_a_learned_policy_needs_its_checkpoint(argv, needle, capsys):
    """Checked before any episode, as evaluate checks it (a folder stands for its model file)."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and needle in capsys.readouterr().err


def test_a_baseline_folder_stands_for_its_model(monkeypatch):
    seen = {}

    def fake_run_episodes(spec, seeds, **_):
        seen.update(spec)
        return [{"success": True, "fall": None, "pushes": [], "seed": s} for s in seeds]

    monkeypatch.setattr(evaluate, "run_episodes", fake_run_episodes)
    main(["--policy", "residual", "--checkpoint", str(ROOT / "baselines" / "residual_mpc_pushes_hard_s0"),
          "--episodes", "1", "--num-workers", "1"])
    assert seen["checkpoint"].endswith("residual_mpc_pushes_hard_s0/model.zip")

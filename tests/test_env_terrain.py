"""Solo12Footstep-v0 on a terrain: arguments, the height scan, the scenario's terrain draws,
determinism, pit falls and ``info["feet_below_ground"]``, rendering, the heuristic-snap
policy, the terrain suites and ``solostep walk --terrain``. Flat ground unchanged is
``tests/test_env_pinned.py``'s (bit for bit) and the shape checks below."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from envs.footstep.observation import OBS_LAYOUT, SCAN_OFFSETS, TERRAIN_OBS_SIZE, height_scan
from envs.footstep_env import Solo12FootstepEnv
from envs.terrain import PLATFORM_HALF, make_terrain

ZERO = np.zeros(8, dtype=np.float32)
#: both front feet 0.07 m ahead of the nominal: on gaps at high difficulty FL misses the
#: next strip (measured: the 7th decision, FL in the pit, as at 0.06 and 0.08 m; at the box
#: edge, 0.1 m, FR's shin catches the strip's far edge one decision earlier, a "contact" fall)
FRONT_FORWARD = np.array([0.7, 0, 0.7, 0, 0, 0, 0, 0], dtype=np.float32)


def _scenario_without_terrain(scen: dict) -> dict:
    return {k: v for k, v in scen.items() if not k.startswith("terrain")}


# --------------------------------------------------------------------------- flat unchanged
def test_flat_keeps_the_67_entries_and_its_info():
    e = Solo12FootstepEnv()
    try:
        assert e.observation_space.shape == (67,)
        obs, info = e.reset(seed=0)
        assert obs.shape == (67,)
        assert e.terrain.is_flat and e.terrain.regions is None and e.sim.terrain is None
        assert list(info["scenario"]) == ["command", "command_changes", "friction", "added_mass", "pushes",
                                          "joint_noise"]
    finally:
        e.close()


# --------------------------------------------------------------------------- arguments
@pytest.mark.parametrize("kwargs, name", [
    (dict(terrain="hills"), "terrain"),
    (dict(terrain=None), "terrain"),
    (dict(terrain="stones", terrain_difficulty=1.5), "terrain_difficulty"),
    (dict(terrain="stones", terrain_difficulty=-0.1), "terrain_difficulty"),
    (dict(terrain="stones", terrain_difficulty=float("nan")), "terrain_difficulty"),
    (dict(terrain="stones", terrain_difficulty=(0.7, 0.3)), "terrain_difficulty"),
    (dict(terrain="gaps", terrain_difficulty=(0.2, 1.2)), "terrain_difficulty"),
    (dict(terrain="gaps", terrain_difficulty="hard"), "terrain_difficulty"),
    (dict(terrain="gaps", terrain_difficulty=True), "terrain_difficulty"),
])
def test_bad_terrain_arguments_name_the_argument_in_one_line(kwargs, name):
    with pytest.raises(ValueError, match=name) as exc:
        Solo12FootstepEnv(**kwargs)
    message = str(exc.value)
    assert "\n" not in message
    assert "[0, 1]" in message if name == "terrain_difficulty" else "('flat', 'stones', 'gaps')" in message


# --------------------------------------------------------------------------- height scan
def test_height_scan_values_at_known_points():
    gaps = make_terrain("gaps", 1.0, 0)   # the first gap: from the platform edge x = 0.4, >= 0.13 m wide
    edge = PLATFORM_HALF[0]
    nominal = np.array([[edge, 0.0], [0.0, 0.0], [20.0, 0.0], [edge, 0.0]])
    scan = height_scan(gaps, nominal, 0.0).reshape(4, 5, 5)   # foot, x offset, y offset
    # on the edge facing forward: x offsets -8, -4, 0 cm on the platform (the edge counts),
    # +4, +8 cm in the pit (scaled to -1)
    assert np.array_equal(scan[0], np.repeat([[0.0], [0.0], [0.0], [-1.0], [-1.0]], 5, axis=1))
    assert np.all(scan[1] == 0.0)         # inside the platform
    assert np.all(scan[2] == -1.0)        # beyond the field: pit floor
    # the grid turns with the base yaw: facing backward the pit is behind (offsets +x first)
    back = height_scan(gaps, nominal, math.pi).reshape(4, 5, 5)
    assert np.array_equal(back[3], scan[0][::-1])
    assert SCAN_OFFSETS.shape == (25, 2) and np.allclose(SCAN_OFFSETS[[0, 24]], [[-0.08, -0.08], [0.08, 0.08]])


def test_terrain_observation_space_and_scan_in_the_observation():
    e = Solo12FootstepEnv(terrain="stones", terrain_difficulty=0.5)
    try:
        assert e.observation_space.shape == (TERRAIN_OBS_SIZE,) == (167,)
        lo, hi = e.observation_space.low[OBS_LAYOUT["height_scan"]], e.observation_space.high[OBS_LAYOUT["height_scan"]]
        assert np.all(lo == -1) and np.all(hi == 0)
        obs, info = e.reset(seed=2)
        assert obs.shape == (167,) and obs in e.observation_space
        # standing on the platform: every scan point around the nominal footholds is on it
        assert np.all(obs[OBS_LAYOUT["height_scan"]] == 0.0)
        obs, _, _, _, info = e.step(ZERO)
        want = height_scan(e.terrain, e.nominal_footholds(), info["base_yaw"])
        assert np.array_equal(obs[OBS_LAYOUT["height_scan"]], want.astype(np.float32))
    finally:
        e.close()


# --------------------------------------------------------------------------- scenario, determinism
def test_terrain_is_drawn_from_the_seed_and_leaves_the_flat_draws_alone():
    kwargs = dict(command_range=((0.2, 0.5), (-0.05, 0.05), (-0.1, 0.1)), push_impulse_range=(0.5, 1.0))
    flat, stones = Solo12FootstepEnv(**kwargs), Solo12FootstepEnv(terrain="stones", terrain_difficulty=(0.3, 0.7),
                                                                   **kwargs)
    other = Solo12FootstepEnv(terrain="stones", terrain_difficulty=(0.3, 0.7), **kwargs)
    try:
        _, info_flat = flat.reset(seed=7)
        obs_a, info = stones.reset(seed=7)
        scen = info["scenario"]
        assert scen["terrain"] == "stones" and 0.3 <= scen["terrain_difficulty"] <= 0.7
        assert _scenario_without_terrain(scen) == info_flat["scenario"]   # command, pushes, ... unchanged
        assert stones.terrain == make_terrain("stones", scen["terrain_difficulty"], scen["terrain_seed"])
        assert stones.scenario.make_terrain() == stones.terrain
        steps_a = [stones.step(FRONT_FORWARD)[0] for _ in range(2)]
        # another episode first, then the same seed: the same terrain and the same first steps
        other.reset(seed=8)
        assert other.terrain != stones.terrain
        obs_b, info_b = other.reset(seed=7)
        assert info_b["scenario"] == scen and other.terrain == stones.terrain
        assert np.array_equal(obs_a, obs_b)
        for want in steps_a:
            assert np.array_equal(other.step(FRONT_FORWARD)[0], want)
        # a fixed difficulty is that difficulty
        fixed = Solo12FootstepEnv(terrain="gaps", terrain_difficulty=0.25)
        try:
            assert fixed.reset(seed=3)[1]["scenario"]["terrain_difficulty"] == 0.25
        finally:
            fixed.close()
    finally:
        for e in (flat, stones, other):
            e.close()


# --------------------------------------------------------------------------- pits, info
def test_a_foot_in_a_pit_ends_the_episode_and_is_reported():
    e = Solo12FootstepEnv(terrain="gaps", terrain_difficulty=1.0, init_noise=0.0)
    try:
        _, info = e.reset(seed=0, options={"command": (0.5, 0.0, 0.0)})
        assert "feet_below_ground" not in info   # a step's info: the decision's feet
        for _ in range(12):
            _, _, term, trunc, info = e.step(FRONT_FORWARD)
            assert info["feet_below_ground"].shape == (4,) and info["feet_below_ground_ticks"].shape == (4,)
            if term:
                break
            assert not info["feet_below_ground"].any() and not info["feet_below_ground_ticks"].any()
        assert term and info["fallen"] and info["fall_cause"] == "pit"
        assert info["feet_below_ground"].any()
        below = info["feet_below_ground"]
        assert np.all(info["feet_below_ground_ticks"][below] >= 1)
        assert np.all(e.sim.foot_positions()[below, 2] < 0.0)
        with pytest.raises(RuntimeError, match="pit"):
            e.step(ZERO)
    finally:
        e.close()


def test_rgb_array_shows_the_terrain():
    e = Solo12FootstepEnv(terrain="gaps", terrain_difficulty=0.9, render_mode="rgb_array")
    f = Solo12FootstepEnv(render_mode="rgb_array")
    try:
        e.reset(seed=0)
        f.reset(seed=0)
        img, flat = e.render(), f.render()
        assert img.shape == (240, 320, 3)
        assert (img != flat).any(axis=2).mean() > 0.3   # the ground differs over most of the image
        for colour in ([230, 30, 30], [30, 200, 30], [30, 90, 240], [240, 200, 20]):
            assert np.all(img == colour, axis=2).sum() >= 9   # the foothold markers are still drawn
    finally:
        e.close()
        f.close()


# --------------------------------------------------------------------------- heuristic-snap
def test_snap_to_regions_is_the_nearest_point_of_the_shrunk_regions():
    from agents.policies import snap_to_regions

    t = make_terrain("stones", 0.6, 4)
    rng = np.random.default_rng(0)
    xy = rng.uniform([-0.9, -0.9], [3.0, 0.9], (200, 2))
    snapped = snap_to_regions(t, xy, 0.02)
    rects = t.rectangles
    lo, hi = rects[:, :2] + 0.02, rects[:, 2:] - 0.02
    inside = np.all((lo[None] - 1e-12 <= snapped[:, None]) & (snapped[:, None] <= hi[None] + 1e-12), axis=2)
    assert inside.any(axis=1).all()
    # brute force: the nearest point over every shrunk rectangle
    dist = np.linalg.norm(np.clip(xy[:, None], lo, hi) - xy[:, None], axis=2).min(axis=1)
    assert np.allclose(np.linalg.norm(snapped - xy, axis=1), dist)
    on = t.region_at(xy) == 0   # inside the platform, far from its edges: unchanged
    deep = on & np.all(np.abs(xy) < np.asarray(PLATFORM_HALF) - 0.03, axis=1)
    assert deep.any() and np.array_equal(snapped[deep], xy[deep])
    assert np.array_equal(snap_to_regions(make_terrain("flat"), xy), xy)


def test_heuristic_snap_steps_on_shrunk_regions_and_is_the_heuristic_on_flat():
    from agents import HeuristicPolicy, HeuristicSnapPolicy

    flat = Solo12FootstepEnv()
    try:
        obs, _ = flat.reset(seed=1)
        snap, heur = HeuristicSnapPolicy(flat), HeuristicPolicy(flat)
        for _ in range(2):
            a = snap.predict(obs)[0]
            assert np.array_equal(a, heur.predict(obs)[0])
            obs, *_ = flat.step(a)
    finally:
        flat.close()
    with pytest.raises(ValueError, match="margin"):
        HeuristicSnapPolicy(flat, margin=0.5)
    # the terrain suites' fixed world targets: the controller holds the snapped footholds
    e = Solo12FootstepEnv(terrain="stones", terrain_difficulty=0.3, init_noise=0.0, track_nominal=False)
    try:
        obs, _ = e.reset(seed=0, options={"command": (0.3, 0.0, 0.0)})
        pol = HeuristicSnapPolicy(e)
        rects = e.terrain.rectangles
        moved = 0
        for _ in range(14):
            action = pol.predict(obs)[0]
            rec = pol.last_record
            feet = rec["settable"]
            world = rec["footholds"][feet]
            ok = np.all((rects[None, :, :2] + 0.02 - 1e-9 <= world[:, None])
                        & (world[:, None] <= rects[None, :, 2:] - 0.02 + 1e-9), axis=2).any(axis=1)
            assert ok.all()
            moved += int(np.any(np.abs(world - rec["heuristic"][feet]) > 1e-9))
            reach = np.all(np.abs(e.footholds_to_action(rec["footholds"])) <= 1.0)
            obs, _, term, trunc, _ = e.step(action)
            if reach:   # the action selects exactly the snapped footholds, and the controller holds them
                assert np.allclose(np.asarray(e.controller.targets)[feet], world)
            assert not term
        assert moved >= 1   # past the platform some heuristic foothold lay off the stones
    finally:
        e.close()


def _scan_obs(walkable: np.ndarray) -> np.ndarray:
    """A terrain observation whose four scans are ``walkable`` (4, G²) bool (0 / -1)."""
    obs = np.zeros(TERRAIN_OBS_SIZE, dtype=np.float32)
    obs[OBS_LAYOUT["height_scan"]] = np.where(walkable, 0.0, -1.0).ravel()
    return obs


def test_scan_snap_moves_the_nominal_onto_walkable_scan_points_only():
    from agents import ScanSnapPolicy
    from envs.footstep.observation import SCAN_GRID, SCAN_SPACING

    G = SCAN_GRID
    x, y = SCAN_OFFSETS[:, 0], SCAN_OFFSETS[:, 1]
    walk = np.ones((4, G * G), dtype=bool)
    walk[1] = x > 0.01                    # FR: pit up to x = 0 (the nominal is in it), stone ahead
    walk[2] = x < -0.01                   # HL: stone behind
    walk[3] = False                       # HR: no walkable point
    walk[0] = np.abs(y) < 0.05            # FL: on a 3-point-wide strip along x, at its middle
    a = ScanSnapPolicy(action_scale=0.1, margin=0.02).predict(_scan_obs(walk))[0].reshape(4, 2) * 0.1
    np.testing.assert_allclose(a[0], 0.0, atol=1e-7)                 # the nominal lies inside: unchanged
    # FR: onto the first walkable point ahead (x = 0.04), then 2 cm inside the run's pit end
    np.testing.assert_allclose(a[1], [SCAN_SPACING + 0.02, 0.0], atol=1e-6)
    np.testing.assert_allclose(a[2], [-SCAN_SPACING - 0.02, 0.0], atol=1e-6)
    np.testing.assert_allclose(a[3], 0.0, atol=1e-7)                 # nothing walkable: the nominal
    batch = ScanSnapPolicy().predict(np.stack([_scan_obs(walk)] * 3))[0]
    assert batch.shape == (3, 8) and np.allclose(batch, batch[0])
    with pytest.raises(ValueError, match=r"terrain observation \(167,\)"):
        ScanSnapPolicy().predict(np.zeros(67, dtype=np.float32))
    with pytest.raises(ValueError, match="margin"):
        ScanSnapPolicy(margin=0.5)
    with pytest.raises(ValueError, match="action_scale"):
        ScanSnapPolicy(action_scale=0.0)


# --------------------------------------------------------------------------- suites, tools
def test_terrain_suites():
    from train.suites import SUITES, TERRAIN_SUITES, resolve_suites, suite_kwargs, suite_scenario

    assert set(TERRAIN_SUITES) == {"stones", "gaps", "stones-hard", "gaps-hard"} <= set(SUITES)
    assert not set(resolve_suites(["all"])) & set(TERRAIN_SUITES)
    assert resolve_suites(["all", "gaps"])[-1] == "gaps"
    for name in TERRAIN_SUITES:
        kw = suite_kwargs(name)
        hard = name.endswith("-hard")
        assert kw["terrain"] == name.removesuffix("-hard") and kw["track_nominal"] is False
        assert kw["terrain_difficulty"] == ((0.7, 1.0) if hard else (0.3, 0.7))
        assert kw["command_range"] == ((0.2, 0.5), (-0.05, 0.05), (-0.1, 0.1))
    scen, seconds = suite_scenario("stones:3")
    assert scen["terrain"] == "stones" and seconds == 10.0
    from envs.walking import scenario_walk_kwargs
    assert scenario_walk_kwargs(scen)["terrain"] == make_terrain("stones", scen["terrain_difficulty"],
                                                                 scen["terrain_seed"])
    assert "terrain" not in scenario_walk_kwargs(suite_scenario("flat:3")[0])


def test_evaluate_heuristic_snap_on_the_stones_suite(tmp_path):
    from train.cli import main

    out = tmp_path / "eval"
    rc = main(["evaluate", "--policy", "heuristic-snap", "--suite", "stones", "--episodes", "1", "--quiet",
               "--env-kwargs", '{"episode_seconds": 0.5}', "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    assert res["results"]["heuristic-snap"]["stones"]["episodes"] == 1


def test_walk_on_stones_writes_its_plot_and_reports_the_fall(tmp_path, capsys):
    from train.cli import main

    plot, summary = tmp_path / "walk.png", tmp_path / "walk.json"
    rc = main(["walk", "--terrain", "stones", "--terrain-difficulty", "0.2", "--duration", "2", "--quiet",
               "--plot", str(plot), "--json", str(summary)])
    assert rc == 0 and plot.stat().st_size > 0
    s = json.loads(summary.read_text())
    assert s["terrain"] == {"kind": "stones", "difficulty": 0.2, "seed": 0}
    assert s["fell"] == (s["fall_cause"] is not None)
    out = capsys.readouterr().out
    assert "terrain stones" in out and (not s["fell"] or f"({s['fall_cause']})" in out)


@pytest.mark.parametrize("argv, message", [
    (["--terrain", "hills"], "--terrain must be one of flat, stones, gaps"),
    (["--terrain", "stones", "--terrain-difficulty", "1.5"], "--terrain-difficulty must be in [0, 1]"),
    (["--terrain", "gaps", "--terrain-difficulty", "nan"], "--terrain-difficulty"),
    (["--terrain", "gaps", "--terrain-seed", "-1"], "--terrain-seed must be >= 0"),
    (["--terrain", "gaps", "--scenario", "stones:1"], "--terrain"),
])
def test_walk_terrain_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    from train.cli import main

    assert main(["walk", "--duration", "0.1", "--quiet"] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


def test_collect_metadata_keeps_the_terrain_kind():
    from train.collect import scenario_metadata

    meta = scenario_metadata({"command": (0.3, 0.0, 0.0), "pushes": (), "terrain": "gaps",
                              "terrain_difficulty": 0.4, "terrain_seed": 12})
    assert meta["scenario/terrain"] == "gaps" and meta["scenario/terrain_difficulty"] == 0.4
    assert meta["scenario/terrain_seed"] == 12 and meta["scenario/pushes"].shape == (0, 3)


def _expert_until(seed: int, t_max: float, env_kwargs: dict | None) -> tuple[bool, float, str | None]:
    """The expert on ``stones-hard`` scenario ``seed`` until it falls or passes ``t_max`` s:
    (fell, time, fall cause)."""
    from agents import MPCExpert
    from train.suites import suite_kwargs

    env = Solo12FootstepEnv(**suite_kwargs("stones-hard", env_kwargs))
    try:
        policy = MPCExpert(env)
        obs, info = env.reset(seed=seed)
        term = trunc = False
        while not (term or trunc) and info["t"] <= t_max:
            obs, _, term, trunc, info = env.step(policy.predict(obs, deterministic=True)[0])
    finally:
        env.close()
    return term, info["t"], info.get("fall_cause")


@pytest.mark.slow
def test_an_unheld_stance_foot_slides_into_the_pit():
    # Stones-hard scenario 98002 without the stance damping (kd_stance 0): the front-left foot
    # lands 4 cm from its stone's edge with a nearly straight knee (0.3 rad), the force MPC
    # then gives it next to no load, it slides
    # 13 cm in stance with its knee bending through straight and drops into the pit at 2.6 s
    # (benchmarks.fall_analysis, the "pit" record).
    fell, t, cause = _expert_until(98002, 3.2, {"controller_config": {"kd_stance": 0.0}})
    assert fell and cause == "pit" and 2.4 < t < 2.8


@pytest.mark.slow
@pytest.mark.parametrize("hold", [{"kd_stance": 0.0, "force_params": {"fz_min": 2.0}}, {}],
                         ids=["normal-force-floor", "stance-damping-default"])
def test_a_stance_foot_held_does_not_slide_into_the_pit(hold):
    # The scenario above: the default damping of the stance feet's velocity (kd_stance 8), or
    # without it a 2 N floor on the stance feet's normal force, keeps the foot on its stone.
    fell, t, _ = _expert_until(98002, 3.2, {"controller_config": hold})
    assert not fell and t > 3.2

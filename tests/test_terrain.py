"""envs.terrain: determinism, difficulty, regions, heights against PyBullet, the sim hook."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pybullet as p
import pytest

from envs.footstep_env import Solo12FootstepEnv
from envs.robot_model import FOOT_RADIUS, STANDING_Q
from envs.sim import Solo12Sim
from envs.terrain import FIELD_X, FIELD_Y, KINDS, PIT_DEPTH, Terrain, make_terrain, terrain_params

ROUGH = ("stones", "gaps")
DIFFICULTIES = (0.0, 0.25, 0.5, 0.75, 1.0)


@pytest.fixture
def client():
    """A fresh, empty PyBullet world."""
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


def _edge_distance(terrain: Terrain, pts: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest region edge (inside or outside)."""
    r = terrain.rectangles
    d = pts[:, None, :]
    lo, hi = r[None, :, :2], r[None, :, 2:]
    outside = np.maximum(np.maximum(lo - d, d - hi), 0.0)
    dist_out = np.linalg.norm(outside, axis=-1)
    dist_in = np.min(np.concatenate([d - lo, hi - d], axis=-1), axis=-1)
    inside = np.all((lo <= d) & (d <= hi), axis=-1)
    return np.where(inside, dist_in, dist_out).min(axis=1)


def _field_points(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(FIELD_X[0] - 0.3, FIELD_X[1] + 0.3, n), rng.uniform(FIELD_Y[0] - 0.3, FIELD_Y[1] + 0.3, n)]


# --------------------------------------------------------------------------- construction
@pytest.mark.parametrize("kind", ROUGH)
def test_deterministic_per_seed_and_seeds_differ(kind):
    a, b = make_terrain(kind, 0.5, 7), make_terrain(kind, 0.5, 7)
    assert a == b and np.array_equal(a.rectangles, b.rectangles)
    c = make_terrain(kind, 0.5, 8)
    assert a != c and not np.array_equal(a.rectangles[: len(c)], c.rectangles[: len(a)])


@pytest.mark.parametrize("kind", ROUGH)
def test_difficulty_is_monotone(kind):
    walkable, sizes, gaps = [], [], []
    pts = _field_points(20000)
    for d in DIFFICULTIES:
        t = make_terrain(kind, d, 3)
        field = t.rectangles[1:]
        extent = field[:, 2:] - field[:, :2]
        sizes.append(extent[:, 0].mean())  # stone side, strip depth (along x)
        away = np.abs(pts[:, 0]) > 0.6
        walkable.append(np.mean(t.height_at(pts[away]) == 0.0))
        if kind == "gaps":
            ahead = field[field[:, 0] > 0]
            gaps.append(np.mean(ahead[1:, 0] - ahead[:-1, 2]))
    assert np.all(np.diff(sizes) < 0), sizes
    assert np.all(np.diff(walkable) < 0), walkable
    if kind == "gaps":
        assert np.all(np.diff(gaps) > 0), gaps
    par = [terrain_params(d) for d in DIFFICULTIES]
    assert all(np.diff([q.stone_gap for q in par]) > 0) and all(np.diff([q.strip_gap for q in par]) > 0)
    assert max(q.strip_gap + q.strip_jitter for q in par) < 0.2  # crossable with a ~0.2 m step


def test_docstring_table_matches_the_mapping():
    import envs.terrain as module

    fields = {"stone side": "stone_side", "gap between neighbours": "stone_gap",
              "position jitter": "stone_jitter", "strip depth": "strip_depth", "gap width": "strip_gap",
              "jitter (±) of each": "strip_jitter"}
    rows = [line for line in module.__doc__.splitlines() if line.startswith(("stones ", "gaps "))]
    assert len(rows) == len(fields)
    for line in rows:
        field = next(v for k, v in fields.items() if k in line)
        values = [float(x) for x in line.split()[-3:]]
        np.testing.assert_allclose(values, [getattr(terrain_params(d), field) for d in (0.0, 0.5, 1.0)],
                                   atol=1e-12, err_msg=line)


@pytest.mark.parametrize("kind", ROUGH)
@pytest.mark.parametrize("d", (0.0, 1.0))
def test_regions_convex_ccw_disjoint_and_cover_the_field(kind, d):
    t = make_terrain(kind, d, 1)
    for poly in t.regions:
        assert poly.shape == (4, 2)
        e = np.roll(poly, -1, axis=0) - poly
        cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        assert np.all(cross > 0)  # convex, counter-clockwise
    r = t.rectangles
    overlap_x = np.minimum(r[:, None, 2], r[None, :, 2]) - np.maximum(r[:, None, 0], r[None, :, 0])
    overlap_y = np.minimum(r[:, None, 3], r[None, :, 3]) - np.maximum(r[:, None, 1], r[None, :, 1])
    both = (overlap_x > 0) & (overlap_y > 0)
    np.fill_diagonal(both, False)
    assert not both.any()
    assert r[:, 2].max() > 6.0 and r[:, 1].min() < -0.9 and r[:, 3].max() > 0.9  # 6 m ahead, ±1 m


@pytest.mark.parametrize("kind", ROUGH)
def test_platform_holds_the_standing_feet(kind):
    t = make_terrain(kind, 1.0, 0)
    feet = np.array([[0.1946, 0.147], [0.1946, -0.147], [-0.1946, 0.147], [-0.1946, -0.147]])
    np.testing.assert_array_equal(t.region_at(feet), 0)
    A, b = t.halfspaces(margin=0.15)[0]  # 0.15 m of margin on every side
    assert np.all(feet @ A.T <= b)
    plat = t.platform
    assert np.ptp(plat[:, 0]) >= 0.6 and np.ptp(plat[:, 1]) >= 0.5


def test_flat_terrain():
    t = make_terrain("flat")
    assert t.is_flat and len(t) == 0
    assert t.regions is None and t.regions_near([1.0, 2.0]) is None and t.halfspaces() is None
    assert t.indices_near([0.0, 0.0]).size == 0
    np.testing.assert_array_equal(t.height_at(np.ones((3, 5, 2))), np.zeros((3, 5)))
    assert t.build(0) is None


# --------------------------------------------------------------------------- heights and regions
@pytest.mark.parametrize("kind", ROUGH)
def test_height_inside_regions_and_in_pits(kind):
    t = make_terrain(kind, 0.6, 2)
    rng = np.random.default_rng(1)
    r = t.rectangles
    inside = r[:, :2] + rng.uniform(0, 1, (len(r), 2)) * (r[:, 2:] - r[:, :2])
    np.testing.assert_array_equal(t.height_at(inside), 0.0)
    np.testing.assert_array_equal(t.region_at(inside), np.arange(len(r)))
    pts = _field_points(5000)
    h = t.height_at(pts.reshape(50, 100, 2))
    assert h.shape == (50, 100)
    pit = h.reshape(-1) != 0.0
    assert pit.any() and np.all(h.reshape(-1)[pit] <= -0.2) and PIT_DEPTH >= 0.2
    assert np.all(t.region_at(pts)[pit] == -1)


@pytest.mark.parametrize("kind", ROUGH)
def test_edge_clearance(kind):
    t = make_terrain(kind, 0.5, 3)
    x0, y0, x1, y1 = t.rectangles[1]
    inset = 0.3 * min(x1 - x0, y1 - y0)
    pts = np.array([[x0 + inset, (y0 + y1) / 2], [(x0 + x1) / 2, y1 - inset / 2], [x0 - 0.005, (y0 + y1) / 2]])
    clr = t.edge_clearance(pts)
    np.testing.assert_allclose(clr[:2], [inset, inset / 2], atol=1e-12)
    assert np.isnan(clr[2])                      # 5 mm off the edge: a pit (the gaps are wider)
    assert np.all(np.isnan(make_terrain("flat").edge_clearance(np.zeros((2, 2)))))


def _march(t: Terrain, start, direction, want_walkable: bool, step: float = 1e-5, limit: float = 0.4) -> float:
    """Distance along ``direction`` to the first sample whose walkability is ``want_walkable``."""
    s = np.arange(step, limit, step)
    hit = (t.region_at(np.asarray(start) + s[:, None] * np.asarray(direction, float)) >= 0) == want_walkable
    return float(s[np.argmax(hit)]) if hit.any() else math.inf


def _across(t: Terrain, point) -> float:
    """The shortest way across the pit through ``point`` along y or a diagonal, marched."""
    ways = [([0, 1], [0, -1]), ([1, 1], [-1, -1]), ([1, -1], [-1, 1])]
    return min(sum(_march(t, point, np.asarray(d, float) / np.linalg.norm(d), True) for d in pair) for pair in ways)


def test_gap_width_at_a_crossing_of_two_channels_is_the_diagonal_way_across():
    # where two channels between stones cross, the x and y rays run down the channels (to
    # the field's edge); the pit a foot there meets is the diagonal between the corners
    t = make_terrain("stones", 0.5, 6)
    pts = _field_points(4000, seed=3)
    inside = ((FIELD_X[0] + 0.1 < pts[:, 0]) & (pts[:, 0] < FIELD_X[1] - 0.1)
              & (FIELD_Y[0] + 0.1 < pts[:, 1]) & (pts[:, 1] < FIELD_Y[1] - 0.1))
    pts = pts[inside & (t.region_at(pts) < 0)]
    along_x, along_y = (np.array([_march(t, q, d, True, step=1e-3) + _march(t, q, -np.asarray(d), True, step=1e-3)
                                  for q in pts[:300]]) for d in ([1, 0], [0, 1]))
    crossing = pts[:300][(along_x > 0.2) & (along_y > 0.2)]
    assert len(crossing) >= 3
    got = t.gap_width(crossing[:5])
    want = [_across(t, q) for q in crossing[:5]]
    assert got == pytest.approx(want, abs=4e-5)
    assert np.all(got < 0.15)                                 # d = 0.5 pits are 3.5-7.5 cm wide, √2 that across a corner


@pytest.mark.parametrize("kind", ROUGH)
def test_gap_width_equals_marching_across_the_pit(kind):
    t = make_terrain(kind, 0.5, 6)
    rng = np.random.default_rng(1)
    for k in rng.choice(np.arange(1, len(t.rectangles)), 6, replace=False):
        x0, y0, x1, y1 = t.rectangles[k]
        y = rng.uniform(y0, y1)
        on_stone = np.array([x1 - 0.004, y])              # 4 mm inside the right edge: that edge is the nearest
        if min(x1 - x0, y1 - y0) < 0.02 or min(y - y0, y1 - y) < 0.004:
            continue
        want = _march(t, [x1, y], [1, 0], True)
        in_pit = np.array([x1 + min(want, 0.4) / 2, y])   # halfway across that pit
        got = t.gap_width(np.stack([on_stone, in_pit]))
        assert got[0] == pytest.approx(want, abs=2e-5)
        if kind == "gaps" and math.isfinite(want):         # a strip gap: x is the narrow way through it
            assert got[1] == pytest.approx(want, abs=2e-5)
        else:                                             # between stones: the narrowest of x, y and the diagonals
            assert got[1] == pytest.approx(min(want, _across(t, in_pit)), abs=4e-5)
    assert t.gap_width(np.zeros((2, 3, 2))).shape == (2, 3)
    assert np.all(np.isnan(make_terrain("flat").gap_width(np.zeros((2, 2)))))


def _colours(client: int, body: int) -> set:
    """The RGBA colours of a body's visual shapes (PyBullet stores them as float32)."""
    return {tuple(round(c, 3) for c in row[7]) for row in p.getVisualShapeData(body, physicsClientId=client)}


def test_a_body_without_visuals_collides_the_same_and_draws_nothing():
    t = make_terrain("stones", 0.5, 3)
    worlds = {}
    try:
        for visuals in (True, False):
            cid = p.connect(p.DIRECT)
            worlds[visuals] = (cid, t.build(cid, visuals=visuals))
        (drawn, body_drawn), (bare, body_bare) = worlds[True], worlds[False]
        tops = (0.75, 0.72, 0.65, 1.0)
        assert tops in _colours(drawn, body_drawn)
        assert tops not in _colours(bare, body_bare)     # PyBullet lists at most the collision mesh
        assert p.getAABB(body_bare, -1, physicsClientId=bare) == p.getAABB(body_drawn, -1, physicsClientId=drawn)
        assert p.getNumJoints(body_bare, physicsClientId=bare) == p.getNumJoints(body_drawn, physicsClientId=drawn) == 1
    finally:
        for cid, _ in worlds.values():
            p.disconnect(physicsClientId=cid)
    env = Solo12FootstepEnv(terrain="stones", terrain_difficulty=0.5)    # no render mode: no visuals
    try:
        env.reset(seed=0)
        assert tops not in _colours(env.sim.client, env.sim.plane)
    finally:
        env.close()


@pytest.mark.parametrize("kind", ROUGH)
def test_height_agrees_with_pybullet_rays(kind, client):
    t = make_terrain(kind, 0.5, 4)
    body = t.build(client)
    pts = _field_points(6000, seed=5)
    pts = pts[_edge_distance(t, pts) >= 0.002][:4000]
    hits = p.rayTestBatch(np.c_[pts, np.full(len(pts), 1.0)].tolist(),
                          np.c_[pts, np.full(len(pts), -1.0)].tolist(), physicsClientId=client)
    assert all(h[0] == body for h in hits)
    z = np.array([h[3][2] for h in hits])
    np.testing.assert_allclose(z, t.height_at(pts), atol=1e-3)


@pytest.mark.parametrize("kind", ROUGH)
def test_mesh_tops_tile_the_regions(kind):
    t = make_terrain(kind, 0.5, 0)
    vertices, triangles = t.mesh()
    tri = vertices[triangles]
    top = np.all(tri[..., 2] == 0.0, axis=1)
    e1, e2 = tri[top, 1, :2] - tri[top, 0, :2], tri[top, 2, :2] - tri[top, 0, :2]
    signed = (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) / 2
    assert np.all(signed > 0)  # counter-clockwise from above, none degenerate
    r = t.rectangles
    assert signed.sum() == pytest.approx(np.prod(r[:, 2:] - r[:, :2], axis=1).sum(), rel=1e-12)
    assert np.all(t.region_at(tri[top, :, :2].mean(axis=1)) >= 0)


def test_build_is_idempotent_per_client(client):
    t = make_terrain("stones", 0.3, 0)
    body = t.build(client)
    n = p.getNumBodies(physicsClientId=client)
    assert t.build(client) == body and t.load_into(client) == body
    assert p.getNumBodies(physicsClientId=client) == n
    other = p.connect(p.DIRECT)
    try:
        assert t.build(other) >= 0 and p.getNumBodies(physicsClientId=other) == 1
    finally:
        p.disconnect(physicsClientId=other)
    again = p.connect(p.DIRECT)  # may reuse the closed client's id: a new, empty world
    try:
        t.build(again)
        assert p.getNumBodies(physicsClientId=again) == 1
    finally:
        p.disconnect(physicsClientId=again)


@pytest.mark.parametrize("kind", ROUGH)
def test_regions_near_equals_brute_force(kind):
    t = make_terrain(kind, 0.7, 9)
    rng = np.random.default_rng(2)
    polys = t.regions
    for xy in rng.uniform([-1.5, -1.5], [7.5, 1.5], (20, 2)):
        radius = float(rng.uniform(0.0, 0.8))
        expect = []
        for k, poly in enumerate(polys):  # exact point-polygon distance, region by region
            lo, hi = poly.min(axis=0), poly.max(axis=0)
            if math.hypot(*np.maximum(np.maximum(lo - xy, xy - hi), 0.0)) <= radius:
                expect.append(k)
        np.testing.assert_array_equal(t.indices_near(xy, radius), expect)
        near = t.regions_near(xy, radius)
        assert len(near) == len(expect)
        for (A, b), k in zip(near, expect):
            assert np.all(A @ polys[k].T <= b[:, None] + 1e-12)
            np.testing.assert_allclose(np.linalg.norm(A, axis=1), 1.0)
            assert np.all(A @ polys[k].mean(axis=0) < b)
        shrunk = t.regions_near(xy, radius, margin=0.02)
        for (A, b), (A0, b0) in zip(shrunk, near):
            np.testing.assert_allclose(b, b0 - 0.02)


def test_margin_drops_regions_too_small():
    t = make_terrain("stones", 1.0, 0)  # 0.11 m stones
    assert len(t.halfspaces(margin=0.054)) == len(t)
    assert len(t.halfspaces(margin=0.056)) == 1  # only the platform is left


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs, name", [
    ({"kind": "ice"}, "kind"), ({"kind": "Stones"}, "kind"),
    ({"kind": "stones", "difficulty": -0.1}, "difficulty"), ({"kind": "gaps", "difficulty": 1.5}, "difficulty"),
    ({"kind": "stones", "difficulty": float("nan")}, "difficulty"),
    ({"kind": "flat", "difficulty": "0.5"}, "difficulty"),
    ({"kind": "stones", "seed": -1}, "seed"), ({"kind": "stones", "seed": 1.5}, "seed"),
])
def test_bad_input(kwargs, name):
    with pytest.raises(ValueError, match=name) as info:
        make_terrain(**kwargs)
    assert "\n" not in str(info.value)
    if name == "kind":
        assert all(k in str(info.value) for k in KINDS)
    if name == "difficulty":
        assert "[0, 1]" in str(info.value)


def test_bad_query_input():
    t = make_terrain("stones", 0.5, 0)
    with pytest.raises(ValueError, match="xy"):
        t.height_at(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="radius"):
        t.regions_near([0.0, 0.0], radius=-1.0)
    with pytest.raises(ValueError, match="margin"):
        t.regions_near([0.0, 0.0], margin=float("nan"))


# --------------------------------------------------------------------------- pickling, drawing
@pytest.mark.parametrize("kind", KINDS)
def test_pickle_round_trip(kind, client):
    t = make_terrain(kind, 0.4, 11)
    t.build(client)
    u = pickle.loads(pickle.dumps(t))
    assert u == t and u._bodies == {}
    pts = _field_points(500)
    np.testing.assert_array_equal(u.height_at(pts), t.height_at(pts))


def test_draw_top_view():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    try:
        t = make_terrain("stones", 0.5, 0)
        polys = t.draw(ax)
        assert len(polys.get_paths()) == len(t)
        assert make_terrain("flat").draw(ax) is None
    finally:
        plt.close(fig)


# --------------------------------------------------------------------------- physics
def _drop_sphere(client: int, xy) -> float:
    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=FOOT_RADIUS, physicsClientId=client)
    ball = p.createMultiBody(0.05, shape, basePosition=[xy[0], xy[1], 0.05], physicsClientId=client)
    for _ in range(600):
        p.stepSimulation(physicsClientId=client)
    z = p.getBasePositionAndOrientation(ball, physicsClientId=client)[0][2]
    p.removeBody(ball, physicsClientId=client)
    return z


def test_foot_sphere_rests_on_a_stone_and_falls_into_a_pit(client):
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    p.setPhysicsEngineParameter(fixedTimeStep=0.001, physicsClientId=client)
    t = make_terrain("stones", 0.5, 6)
    t.build(client)
    stone = t.rectangles[20]
    assert _drop_sphere(client, (stone[:2] + stone[2:]) / 2) == pytest.approx(FOOT_RADIUS, abs=2e-3)
    pts = _field_points(2000)
    clear = (t.height_at(pts) < 0) & (_edge_distance(t, pts) > 0.03)  # the ball fits in the gap
    pit_xy = pts[np.flatnonzero(clear)[0]]
    assert _drop_sphere(client, pit_xy) < -0.15


def _pd(state) -> np.ndarray:
    return np.clip(5.0 * (STANDING_Q - state.q) - 0.25 * state.dq, -3.0, 3.0)


def _run(sim: Solo12Sim, steps: int) -> np.ndarray:
    for _ in range(steps):
        sim.step(_pd(sim.state()))
    st = sim.state()
    return np.concatenate([st.base_pos, st.base_quat, st.base_lin_vel, st.base_ang_vel, st.q, st.dq])


def test_flat_terrain_leaves_the_sim_identical():
    with Solo12Sim() as a, Solo12Sim(terrain=make_terrain("flat")) as b:
        assert p.getNumBodies(physicsClientId=a.client) == p.getNumBodies(physicsClientId=b.client)
        np.testing.assert_array_equal(_run(a, 300), _run(b, 300))
        assert b.terrain.is_flat and a.terrain is None


@pytest.mark.parametrize("kind", ROUGH)
def test_sim_stands_on_the_platform_with_terrain_friction_and_contacts(kind):
    t = make_terrain(kind, 0.5, 0)
    with Solo12Sim(terrain=t, friction=0.6) as sim:
        assert sim.plane == t.build(sim.client)  # the terrain body is the ground
        assert p.getDynamicsInfo(sim.plane, -1, physicsClientId=sim.client)[1] == pytest.approx(0.6)
        sim.set_friction(1.1)
        assert p.getDynamicsInfo(sim.plane, -1, physicsClientId=sim.client)[1] == pytest.approx(1.1)
        snapshot = p.saveState(physicsClientId=sim.client)
        x = _run(sim, 500)
        assert x[2] > 0.2 and sim.contacts().foot_contact.all() and not sim.body_contact()
        # One contact point per foot, as on the plane (no idle extra from an interior edge).
        assert len(p.getContactPoints(bodyA=sim.robot, bodyB=sim.plane, physicsClientId=sim.client)) == 4
        p.restoreState(snapshot, physicsClientId=sim.client)  # the env's episode reset
        sim.reset()
        np.testing.assert_allclose(_run(sim, 500), x, atol=1e-9)


def test_sim_robot_dropped_over_a_pit_falls():
    t = make_terrain("gaps", 1.0, 0)
    first_gap = t.rectangles[1:, 0][t.rectangles[1:, 0] > 0].min() - 0.4
    with Solo12Sim(terrain=t) as sim:
        # Front feet (x ≈ +0.195) over the first gap, hind feet on the platform.
        sim.reset(base_pos=[0.4 + first_gap / 2 - 0.195, 0.0, sim.standing_height])
        x = _run(sim, 800)
        assert x[2] < 0.2 or sim.body_contact()


def test_sim_refuses_terrain_with_stock_ground_and_non_terrains():
    with pytest.raises(ValueError, match="ground"):
        Solo12Sim(terrain=make_terrain("stones", 0.5, 0), ground="stock")
    with pytest.raises(ValueError, match="terrain"):
        Solo12Sim(terrain="stones")


def test_benchmark_runs(tmp_path):
    from benchmarks import bench_terrain

    res = bench_terrain.main(["--rounds", "1", "--seconds", "0.01", "--collision", "lean", "--representations",
                              "--heightfield-cell", "0.05", "--json", str(tmp_path / "b.json")])
    assert res["ratio_lean_stones_over_flat"] > 0 and res["regions"]["stones"] == len(make_terrain("stones", 0.5, 0))
    assert (tmp_path / "b.json").is_file()

"""Gait matrices and the gait clock (docs/formulation.md §1)."""

import numpy as np
import pytest

from mpc.gait import (GAIT_NAMES, GaitSchedule, contacts_to_gait, gait_contacts, landing_feet, make_gait, roll_gait,
                      validate_gait)

TROT = [[8, 1, 0, 0, 1], [8, 0, 1, 1, 0]]
TROT_DS = [[1, 1, 1, 1, 1], [7, 1, 0, 0, 1], [1, 1, 1, 1, 1], [7, 0, 1, 1, 0]]
DT = 0.02


# --- validate_gait ---------------------------------------------------------------------------
def test_validate_returns_int_copy():
    G = np.array(TROT, dtype=float)
    out = validate_gait(G, 16)
    assert out.dtype.kind == "i" and out.shape == (2, 5)
    out[0, 0] = 99
    assert G[0, 0] == 8


@pytest.mark.parametrize(
    "G, n_nodes, match",
    [
        ([[8, 1, 0, 0]], None, r"G must have shape \(R, 5\)"),
        (np.zeros((0, 5)), None, r"G must have shape"),
        ([[0, 1, 0, 0, 1]], None, r"G\[:, 0\].*>= 1"),
        ([[8, 2, 0, 0, 1]], None, r"0 or 1"),
        ([[8.5, 1, 0, 0, 1]], None, r"integers"),
        (TROT, 15, r"sum to n_nodes=15, got 16"),
        (TROT, 0, r"n_nodes must be an integer >= 1"),
    ],
)
def test_validate_rejects(G, n_nodes, match):
    with pytest.raises(ValueError, match=match):
        validate_gait(G, n_nodes)


# --- contacts / RLE --------------------------------------------------------------------------
def test_contacts_and_rle_roundtrip():
    C = gait_contacts(TROT_DS)
    assert C.shape == (16, 4) and C.dtype == bool
    assert C[0].all() and np.array_equal(C[1], [1, 0, 0, 1]) and np.array_equal(C[9], [0, 1, 1, 0])
    assert np.array_equal(contacts_to_gait(C), np.array(TROT_DS))
    # adjacent equal rows are merged
    assert np.array_equal(contacts_to_gait(gait_contacts([[3, 1, 0, 0, 1], [5, 1, 0, 0, 1]])), [[8, 1, 0, 0, 1]])
    with pytest.raises(ValueError, match=r"C must have shape \(N, 4\)"):
        contacts_to_gait(np.ones((3, 5)))


# --- roll_gait -------------------------------------------------------------------------------
@pytest.mark.parametrize("G", [TROT, TROT_DS, make_gait("walk"), make_gait("walk", 16, True), make_gait("static")])
def test_roll_matches_np_roll_for_a_full_period(G):
    C = gait_contacts(G)
    Gk = np.array(G)
    for k in range(1, 2 * C.shape[0] + 1):
        Gk = roll_gait(Gk)
        assert Gk[:, 0].sum() == C.shape[0]
        assert np.array_equal(gait_contacts(Gk), np.roll(C, -k, axis=0))
    assert np.array_equal(Gk, np.array(G))  # two periods later: the same matrix


def test_roll_rules():
    assert np.array_equal(roll_gait(TROT), [[7, 1, 0, 0, 1], [8, 0, 1, 1, 0], [1, 1, 0, 0, 1]])
    # first row vanishes, node merges into the last row with the same contacts
    G = [[1, 1, 0, 0, 1], [8, 0, 1, 1, 0], [7, 1, 0, 0, 1]]
    assert np.array_equal(roll_gait(G), [[8, 0, 1, 1, 0], [8, 1, 0, 0, 1]])
    assert np.array_equal(roll_gait([[16, 1, 1, 1, 1]]), [[16, 1, 1, 1, 1]])
    assert np.array_equal(roll_gait([[1, 1, 1, 1, 1]]), [[1, 1, 1, 1, 1]])


# --- landing_feet ----------------------------------------------------------------------------
def test_landing_feet():
    out = landing_feet(TROT)
    assert len(out) == 1 and out[0][0] == 1
    assert np.array_equal(out[0][1], [False, True, True, False])
    out = landing_feet(TROT_DS)
    assert [r for r, _ in out] == [2]  # row 1 (stance FL+HR after all-down) lands nobody
    assert np.array_equal(out[0][1], [False, True, True, False])  # all-down row 2 lands FR+HL
    assert landing_feet([[16, 1, 1, 1, 1]]) == []
    walk = landing_feet(make_gait("walk"))
    assert [r for r, _ in walk] == [1, 2, 3]
    assert [int(np.flatnonzero(m)[0]) for _, m in walk] == [2, 0, 3]  # HL, FL, HR land


# --- make_gait -------------------------------------------------------------------------------
def test_make_gait_shapes():
    assert np.array_equal(make_gait("trot"), TROT)
    assert np.array_equal(make_gait("trot", 16, double_support=True), TROT_DS)
    assert np.array_equal(make_gait("trot", 32, True), [[2, 1, 1, 1, 1], [14, 1, 0, 0, 1], [2, 1, 1, 1, 1], [14, 0, 1, 1, 0]])
    assert np.array_equal(make_gait("pace", 8), [[4, 1, 0, 1, 0], [4, 0, 1, 0, 1]])
    assert np.array_equal(make_gait("bound", 8), [[4, 1, 1, 0, 0], [4, 0, 0, 1, 1]])
    assert np.array_equal(make_gait("static", 10), [[10, 1, 1, 1, 1]])
    for name in GAIT_NAMES:
        for ds in (False, True):
            G = make_gait(name, 16, ds)
            assert G[:, 0].sum() == 16
            C = gait_contacts(G)
            assert C.any(axis=0).all()  # every foot touches the ground


def test_make_gait_walk_is_one_foot_at_a_time():
    for ds in (False, True):
        C = gait_contacts(make_gait("walk", 16, ds))
        assert np.all((~C).sum(axis=1) <= 1)  # at most one foot in the air
        assert np.all((~C).sum(axis=0) >= 3)  # each foot swings
    C = gait_contacts(make_gait("walk"))
    swing_order = [int(np.flatnonzero(~C[k])[0]) for k in (0, 4, 8, 12)]
    assert swing_order == [2, 0, 3, 1]  # HL, FL, HR, FR


def test_make_gait_errors():
    with pytest.raises(ValueError, match=r"name must be one of .*trot.*walk"):
        make_gait("gallop")
    with pytest.raises(ValueError, match=r"n_nodes must be a positive multiple of 2"):
        make_gait("trot", 15)
    with pytest.raises(ValueError, match=r"n_nodes must be a positive multiple of 4"):
        make_gait("walk", 18)
    with pytest.raises(ValueError, match=r"too small"):
        make_gait("trot", 2, double_support=True)


# --- GaitSchedule ----------------------------------------------------------------------------
def test_schedule_trot_timings():
    s = GaitSchedule(TROT, dt=DT)
    assert s.node == 0 and s.period == pytest.approx(0.32) and s.phase == 0.0
    assert np.array_equal(s.contacts_now(), [1, 0, 0, 1])
    np.testing.assert_allclose(s.time_to_touchdown(), [0, 0.16, 0.16, 0])
    np.testing.assert_allclose(s.time_to_touchdown(0.005), [0, 0.155, 0.155, 0])
    np.testing.assert_allclose(s.time_to_liftoff(0.005), [0.155, 0, 0, 0.155])
    np.testing.assert_allclose(s.swing_elapsed(0.005), [0, 0.005, 0.005, 0])
    np.testing.assert_allclose(s.swing_duration(), [0.16] * 4)
    np.testing.assert_allclose(s.stance_duration(), [0.16] * 4)
    assert np.array_equal(s.liftoff_now(), [0, 1, 1, 0])
    for _ in range(7):
        s.advance()
    assert s.node == 7 and s.phase == pytest.approx(7 / 16)
    np.testing.assert_allclose(s.time_to_touchdown(DT), [0, 0, 0, 0], atol=1e-12)  # lands at the node boundary
    np.testing.assert_allclose(s.swing_elapsed(DT), [0, 0.16, 0.16, 0])
    assert not s.liftoff_now().any()
    s.advance()
    assert np.array_equal(s.contacts_now(), [0, 1, 1, 0])
    assert np.array_equal(s.liftoff_now(), [1, 0, 0, 1])
    np.testing.assert_allclose(s.time_to_touchdown(), [0.16, 0, 0, 0.16])
    np.testing.assert_allclose(s.swing_elapsed(), [0, 0, 0, 0])


def test_schedule_invariants_every_node():
    for G in (TROT, TROT_DS, make_gait("walk", 16, True), make_gait("bound", 12)):
        s = GaitSchedule(G, dt=DT)
        C = gait_contacts(G)
        N = C.shape[0]
        for k in range(2 * N):
            assert s.node == k % N
            assert np.array_equal(gait_contacts(s.matrix), np.roll(C, -(k % N), axis=0))
            assert np.array_equal(s.contacts_horizon(), np.roll(C, -(k % N), axis=0))
            assert np.array_equal(s.contacts_now(), C[k % N])
            for t in (0.0, 0.007, DT):
                sw = ~s.contacts_now()
                tot = s.swing_elapsed(t) + s.time_to_touchdown(t)
                np.testing.assert_allclose(tot[sw], s.swing_duration()[sw], atol=1e-12)
                assert np.all(s.time_to_touchdown(t)[~sw] == 0)
                assert np.all(s.time_to_liftoff(t)[sw] == 0)
                assert np.all(s.time_to_liftoff(t)[~sw] > 0) or t == DT
            # brute-force touchdown: first later node with contact
            ttd = s.time_to_touchdown()
            for i in np.flatnonzero(~C[k % N]):
                j = 1
                while not C[(k + j) % N, i]:
                    j += 1
                assert ttd[i] == pytest.approx(j * DT)
            s.advance()


def test_schedule_ds_durations_and_static():
    s = GaitSchedule(TROT_DS, dt=DT)
    # node 0 all down: FL/HR stay 8 nodes, FR/HL lift off after 1 node
    np.testing.assert_allclose(s.stance_duration(), [0.18, 0.18, 0.18, 0.18])
    np.testing.assert_allclose(s.time_to_liftoff(), [0.18, 0.02, 0.02, 0.18])
    np.testing.assert_allclose(s.swing_duration(), [0.14] * 4)
    st = GaitSchedule([[16, 1, 1, 1, 1]])
    assert np.all(np.isinf(st.time_to_liftoff()))
    np.testing.assert_allclose(st.swing_duration(), 0.0)
    np.testing.assert_allclose(st.stance_duration(), 0.32)
    assert not st.liftoff_now().any()


def test_schedule_errors_and_reset():
    with pytest.raises(ValueError, match=r"dt must be a finite value > 0"):
        GaitSchedule(TROT, dt=0.0)
    s = GaitSchedule(TROT)
    with pytest.raises(ValueError, match=r"t_in_node must be in \[0, dt=0.02\]"):
        s.time_to_touchdown(0.03)
    with pytest.raises(ValueError, match=r"node must be an integer in \[0, 15\]"):
        s.reset(16)
    s.reset(9)
    ref = GaitSchedule(TROT)
    for _ in range(9):
        ref.advance()
    assert s.node == 9 and np.array_equal(s.matrix, ref.matrix)
    np.testing.assert_allclose(s.time_to_touchdown(0.004), ref.time_to_touchdown(0.004))


def test_a_copied_schedule_is_an_independent_clock():
    """Advancing a copy leaves the original at its node (and vice versa); both then give the
    timings of a fresh schedule advanced as far."""
    sched = GaitSchedule(make_gait("trot", 16), dt=0.02)
    for _ in range(3):
        sched.advance()
    twin = sched.copy()
    for _ in range(5):
        twin.advance()
    assert (sched.node, twin.node) == (3, 8)
    fresh = GaitSchedule(make_gait("trot", 16), dt=0.02)
    fresh.reset(8)
    np.testing.assert_array_equal(twin.matrix, fresh.matrix)
    np.testing.assert_array_equal(twin.time_to_touchdown(0.01), fresh.time_to_touchdown(0.01))
    fresh.reset(3)
    np.testing.assert_array_equal(sched.matrix, fresh.matrix)
    sched.advance()
    assert (sched.node, twin.node) == (4, 8)

"""The foothold-heatmap head of the imitation students (``BCConfig.head``): head selection,
persistence, and the reason it exists (a two-mode expert: the mlp lands between the modes,
in the pit; the heatmap picks a walkable cell)."""

import numpy as np
import pytest

from agents import BCConfig, BCPolicy
from envs.footstep.observation import OBS_LAYOUT, OBS_SIZE, SCAN_OFFSETS, TERRAIN_OBS_SIZE
from train.train import check_same_task

SCALE = 0.2   # action_scale of the terrain suites


def two_stone_data(n: int, seed: int = 0):
    """Observations whose every scan has walkable cells only at y = ±8 cm (two stones, one
    on each side of the nominal foothold, a pit in between) and an expert that steps onto
    the left or the right one by a coin the observation does not show."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, TERRAIN_OBS_SIZE)).astype(np.float32)
    walkable = np.abs(SCAN_OFFSETS[:, 1]) > 0.07
    obs[:, OBS_LAYOUT["height_scan"]] = np.tile(np.where(walkable, 0.0, -1.0), 4)
    side = rng.choice([-1.0, 1.0], size=(n, 4))
    actions = np.stack([rng.normal(0.0, 0.005, (n, 4)), 0.08 * side], axis=-1) / SCALE
    return obs, actions.reshape(n, 8).astype(np.float32), np.ones((n, 4), bool)


def test_auto_head_follows_the_observation():
    assert BCPolicy(OBS_SIZE, 8, BCConfig()).config.head == "mlp"
    pol = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(action_scale=SCALE))
    assert pol.config.head == "heatmap" and pol.config.hidden == (128, 128)
    assert BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(head="mlp")).config.hidden == (256, 256)


def test_heatmap_picks_a_mode_where_the_mlp_averages_into_the_pit():
    obs, act, mask = two_stone_data(512)
    test_obs, _, _ = two_stone_data(64, seed=1)
    cfg = dict(epochs=40, hidden=(32, 32), batch_size=128, action_scale=SCALE, seed=0)
    heat = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(head="heatmap", **cfg))
    mlp = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(head="mlp", **cfg))
    heat.fit(obs, act, mask)
    mlp.fit(obs, act, mask)
    y_heat = np.abs(heat.predict(test_obs)[0].reshape(-1, 4, 2)[..., 1] * SCALE)
    y_mlp = np.abs(mlp.predict(test_obs)[0].reshape(-1, 4, 2)[..., 1] * SCALE)
    # the stones are the cells at ±8 cm (|y| from 6 to 10 cm), the pit is |y| < 6 cm
    assert np.mean(y_heat > 0.06) > 0.95
    assert np.mean(y_mlp < 0.06) > 0.5            # near the mean of the two modes: the pit


def test_heatmap_save_load_round_trip(tmp_path):
    obs, act, mask = two_stone_data(64)
    pol = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(epochs=2, hidden=(16, 16), action_scale=SCALE))
    losses = pol.fit(obs, act, mask)
    assert len(losses) == 2 and np.all(np.isfinite(losses))
    pol.save(tmp_path / "m.pt")
    back = BCPolicy.load(tmp_path / "m.pt")
    assert back.config == pol.config and back.config.head == "heatmap"
    np.testing.assert_array_equal(back.predict(obs)[0], pol.predict(obs)[0])
    a = pol.predict(obs[0])[0]
    assert a.shape == (8,) and np.all(np.abs(a) <= 1.0)


def test_heatmap_errors_name_the_field():
    with pytest.raises(ValueError, match="heatmap head needs the terrain observation"):
        BCPolicy(OBS_SIZE, 8, BCConfig(head="heatmap"))
    with pytest.raises(ValueError, match="head must be one of"):
        BCConfig(head="cnn")
    with pytest.raises(ValueError, match=r"action_scale must be a number in \(0, 0.5\]"):
        BCConfig(action_scale=0.0)


def test_dagger_refuses_a_dataset_of_another_task():
    check_same_task("d", {"terrain": "stones", "action_scale": 0.2}, {"terrain": "stones", "action_scale": 0.2})
    check_same_task("d", {}, {})
    with pytest.raises(ValueError, match="recorded with terrain='flat', the training env has terrain='stones'"):
        check_same_task("d", {}, {"terrain": "stones", "action_scale": 0.2})
    with pytest.raises(ValueError, match="action_scale=0.2, the training env has action_scale=0.1"):
        check_same_task("d", {"action_scale": 0.2}, {})



def test_labels_round_trip_and_bad_files(tmp_path):
    from agents.bc import load_labels, save_labels

    obs, act, mask = two_stone_data(5)
    save_labels(tmp_path / "labels.npz", obs, act, mask)
    for a, b in zip(load_labels(tmp_path / "labels.npz"), (obs, act, mask)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(FileNotFoundError, match="labels file not found"):
        load_labels(tmp_path / "none.npz")
    np.savez(tmp_path / "short.npz", obs=obs, actions=act)
    with pytest.raises(ValueError, match="lacks the array 'masks'"):
        load_labels(tmp_path / "short.npz")
    np.savez(tmp_path / "objects.npz", obs=np.array([{"a": 1}], dtype=object), actions=act, masks=mask)
    with pytest.raises(ValueError, match="cannot read labels file"):
        load_labels(tmp_path / "objects.npz")


def test_skip_off_grid_leaves_labels_beyond_the_scan_grid_out():
    import torch

    obs, act, _ = two_stone_data(4)
    act[:, 0:2] = (0.2 / SCALE, 0.0)    # foot FL: 20 cm ahead, beyond the grid's 8 cm (+ 2 cm)
    act[:, 2:4] = (0.09 / SCALE, 0.0)   # foot FR: 9 cm, within half a cell of the last points
    for skip in (False, True):
        pol = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(epochs=0, hidden=(8, 8), action_scale=SCALE, skip_off_grid=skip))
        loss = pol.model.loss(torch.as_tensor(obs), torch.as_tensor(act), torch.ones(4, 8)).detach().numpy()
        assert np.all(loss[:, 2:] > 0.0)
        assert np.all(loss[:, 0:2] == 0.0) if skip else np.all(loss[:, 0:2] > 0.0)


# ------------------------------------------------------------------ ensembles (BCConfig.ensemble)
def _fit(seed: int = 0, ensemble: int = 1, head: str = "heatmap", epochs: int = 2):
    obs, act, mask = two_stone_data(96)
    pol = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(epochs=epochs, hidden=(16, 16), batch_size=32, action_scale=SCALE,
                                                 seed=seed, ensemble=ensemble, head=head))
    pol.fit(obs, act, mask)
    return pol, obs


def test_ensemble_members_are_the_single_fits_of_their_seeds_bit_for_bit(tmp_path):
    import torch

    ens, obs = _fit(seed=5, ensemble=3)
    for i, member in enumerate(ens.members):
        single, _ = _fit(seed=5 + i)
        assert list(single.model.state_dict()) == list(member.state_dict())   # K = 1 keeps the old keys
        for key, value in single.model.state_dict().items():
            assert torch.equal(value, member.state_dict()[key]), (i, key)
    single.save(tmp_path / "one.pt")   # K = 1: the old format, the old file
    assert torch.load(tmp_path / "one.pt", weights_only=True)["format"] == "solostep-bc-v1"


def test_ensemble_acts_on_the_mean_of_the_members_logits_and_corrections(tmp_path):
    import torch

    ens, obs = _fit(seed=1, ensemble=3)
    x = torch.as_tensor(obs)
    with torch.no_grad():
        maps = [m.heatmap(x) for m in ens.members]
    logits = np.mean([m[0].numpy() for m in maps], axis=0)           # (B, 4, 25)
    corr = np.mean([m[1].numpy() for m in maps], axis=0)             # (B, 4, 25, 2)
    k = logits.argmax(-1)
    grid = SCAN_OFFSETS / SCALE
    expected = grid[k] + np.take_along_axis(corr, k[..., None, None], axis=2)[:, :, 0]
    np.testing.assert_allclose(ens.predict(obs)[0], np.clip(expected.reshape(-1, 8), -1, 1), atol=1e-6)
    # the members do not all agree (else the test would not tell the mean from one member)
    assert any(not np.array_equal(m[0].argmax(-1).numpy(), k) for m in maps)

    ens.save(tmp_path / "ens.pt")
    assert torch.load(tmp_path / "ens.pt", weights_only=True)["format"] == "solostep-bc-v2"
    back = BCPolicy.load(tmp_path / "ens.pt")
    assert back.config == ens.config and back.config.ensemble == 3 and len(back.members) == 3
    np.testing.assert_array_equal(back.predict(obs)[0], ens.predict(obs)[0])


def test_mlp_ensemble_averages_the_actions(tmp_path):
    ens, obs = _fit(ensemble=2, head="mlp")
    singles = [_fit(seed=i, head="mlp")[0].predict(obs)[0] for i in range(2)]
    np.testing.assert_allclose(ens.predict(obs)[0], np.clip(np.mean(singles, axis=0), -1, 1), atol=1e-6)
    ens.save(tmp_path / "m.pt")
    np.testing.assert_array_equal(BCPolicy.load(tmp_path / "m.pt").predict(obs)[0], ens.predict(obs)[0])


def test_checkpoint_without_the_ensemble_field_loads_as_one_network(tmp_path):
    import torch

    pol, obs = _fit()
    pol.save(tmp_path / "m.pt")
    blob = torch.load(tmp_path / "m.pt", weights_only=True)
    del blob["config"]["ensemble"]        # a file written before the field existed
    torch.save(blob, tmp_path / "old.pt")
    old = BCPolicy.load(tmp_path / "old.pt")
    assert old.config.ensemble == 1
    np.testing.assert_array_equal(old.predict(obs)[0], pol.predict(obs)[0])
    blob["format"] = "solostep-bc-v2"      # an ensemble's format with one network's weights
    torch.save(blob, tmp_path / "mixed.pt")
    with pytest.raises(ValueError, match="does not match ensemble=1"):
        BCPolicy.load(tmp_path / "mixed.pt")


@pytest.mark.parametrize("value", [0, 33, 1.5, True, "2"])
def test_bad_ensemble_is_one_line_naming_the_field_and_range(value):
    with pytest.raises(ValueError, match=r"^ensemble must be an integer in \[1, 32\], got ") as exc:
        BCConfig(ensemble=value)
    assert "\n" not in str(exc.value)


# ------------------------------------------------------------------ the edge-margin decode (BCConfig.edge_margin)
def test_keep_inside_moves_a_landing_away_from_the_pit_side_only():
    import torch

    from agents.scan import keep_inside

    G = 5
    walk = torch.zeros(2, 1, G, G, dtype=torch.bool)
    walk[0, 0, 1:4, :] = True      # a stone over x_1..x_3 (pit at x_0 and x_4), every y up to the scan's border
    walk[1, 0, 2, 1:3] = True      # a stone seen at (x_2, y_1), (x_2, y_2) only
    p = torch.tensor([[[-1.0, 0.3]], [[0.4, -1.3]]])    # grid units: x_i = i - 2
    k = torch.tensor([[1 * G + 2], [2 * G + 1]])
    out = keep_inside(p, walk, k, margin=0.5, spacing=1.0)
    # x: kept 0.5 inside x_1 = -1 (pit beyond it); y: the run reaches the border, nothing bounds it
    np.testing.assert_allclose(out[0, 0].numpy(), [-0.5, 0.3])
    # x: one walkable point, bounded on both sides: its middle; y: run [y_1, y_2] = [-1, 0], too short: middle
    np.testing.assert_allclose(out[1, 0].numpy(), [0.0, -0.5])
    pit = torch.zeros(1, 1, G, G, dtype=torch.bool)      # a chosen cell in a pit is left alone
    np.testing.assert_array_equal(keep_inside(p[:1], pit, k[:1], 0.5, 1.0).numpy(), p[:1].numpy())


def test_edge_margin_keeps_the_landings_off_the_stone_edge():
    obs, act, mask = two_stone_data(512)
    test_obs, _, _ = two_stone_data(64, seed=1)
    cfg = dict(epochs=40, hidden=(32, 32), batch_size=128, action_scale=SCALE, seed=0, head="heatmap")
    plain = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(**cfg))
    plain.fit(obs, act, mask)
    held = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(edge_margin=0.02, **cfg))
    held.model.load_state_dict(plain.model.state_dict())       # the same network, another decode
    y_plain = np.abs(plain.predict(test_obs)[0].reshape(-1, 4, 2)[..., 1] * SCALE)
    y_held = np.abs(held.predict(test_obs)[0].reshape(-1, 4, 2)[..., 1] * SCALE)
    # the walkable points are at |y| = 8 cm, the pit point inside them at 4 cm: landings at |y| >= 10 cm
    assert np.all(y_held >= 0.10 - 1e-6)
    assert np.all(y_held >= y_plain - 1e-6)
    assert BCConfig().edge_margin == 0.0


@pytest.mark.parametrize("value", [-0.01, 0.05, True, "0.02"])
def test_bad_edge_margin_is_one_line_naming_the_field_and_range(value):
    with pytest.raises(ValueError, match=r"^edge_margin must be a number in \[0, 0.04\] \(m\), got "):
        BCConfig(edge_margin=value)


# ------------------------------------------------------------------ the walkable-cells decode (BCConfig.walkable_cells)
def test_walkable_cells_never_choose_a_pit_cell_when_the_scan_shows_a_top():
    import torch

    from agents.bc import _FootholdHeatmap

    net = _FootholdHeatmap(TERRAIN_OBS_SIZE, 8, (16, 16), "tanh", SCALE, walkable_cells=True)
    G2 = len(SCAN_OFFSETS)
    obs = torch.zeros(3, TERRAIN_OBS_SIZE)
    scan = -torch.ones(3, 4, G2)
    scan[0, :, 7] = 0.0            # one walkable point per foot
    scan[1, :, [3, 21]] = 0.0      # two
    # sample 2: no walkable point at all, the best cell of all stays the choice
    obs[:, OBS_SIZE:] = scan.reshape(3, -1)
    logits = torch.zeros(3, 4, G2)
    logits[..., 12] = 5.0          # the network prefers the centre, a pit in every sample
    logits[1, :, 21] = 1.0         # ... then cell 21 over cell 3
    corrections = torch.zeros(3, 4, G2, 2)
    p = net.decode(obs, logits, corrections).reshape(3, 4, 2) * SCALE
    expect = torch.as_tensor(SCAN_OFFSETS, dtype=torch.float32)[[7, 21, 12]]
    np.testing.assert_allclose(p.numpy(), expect[:, None].expand(3, 4, 2).numpy(), atol=1e-6)
    plain = _FootholdHeatmap(TERRAIN_OBS_SIZE, 8, (16, 16), "tanh", SCALE)
    np.testing.assert_allclose(plain.decode(obs, logits, corrections).reshape(3, 4, 2).numpy() * SCALE,
                               np.broadcast_to(SCAN_OFFSETS[12], (3, 4, 2)), atol=1e-6)
    assert BCConfig().walkable_cells is False


def test_decode_options_do_not_change_the_fit():
    obs, act, mask = two_stone_data(128)
    cfg = dict(epochs=2, hidden=(16, 16), batch_size=64, action_scale=SCALE, seed=3, head="heatmap")
    plain = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(**cfg))
    decoded = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(edge_margin=0.02, walkable_cells=True, **cfg))
    plain.fit(obs, act, mask)
    decoded.fit(obs, act, mask)
    a, b = plain.model.state_dict(), decoded.model.state_dict()
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key].numpy(), b[key].numpy(), err_msg=key)


def test_walkable_cells_round_trips_and_old_files_load_without_it(tmp_path):
    import torch

    obs, act, mask = two_stone_data(64)
    pol = BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(epochs=1, hidden=(16, 16), action_scale=SCALE, walkable_cells=True))
    pol.fit(obs, act, mask)
    pol.save(tmp_path / "m.pt")
    back = BCPolicy.load(tmp_path / "m.pt")
    assert back.config.walkable_cells is True
    np.testing.assert_array_equal(back.predict(obs)[0], pol.predict(obs)[0])
    blob = torch.load(tmp_path / "m.pt", weights_only=True)
    del blob["config"]["walkable_cells"]             # a file written before the field existed
    torch.save(blob, tmp_path / "old.pt")
    assert BCPolicy.load(tmp_path / "old.pt").config.walkable_cells is False


@pytest.mark.parametrize("value", [1, "yes", None])
def test_bad_walkable_cells_is_one_line_naming_the_field(value):
    with pytest.raises(ValueError, match=r"^walkable_cells must be True or False, got "):
        BCConfig(walkable_cells=value)

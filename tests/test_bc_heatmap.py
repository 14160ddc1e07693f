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

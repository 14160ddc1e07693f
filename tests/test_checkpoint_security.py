"""Loading a checkpoint never runs code from it (crafted pickles in a BC ``.pt``, a
VecNormalize ``.pkl`` and an SB3 zip's ``:serialized:`` entries), bad run files give one
line naming the file, the kind of a checkpoint is read from its run folder, and videos
have real frame rates."""

import base64
import json
import os
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from train.cli import main

ROOT = Path(__file__).resolve().parents[1]
ENV = '{"episode_seconds": 0.5}'


class _Payload:
    """Unpickling this writes ``marker`` (what a malicious checkpoint would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('pwned')",))


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("pybullet build time")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _evaluate(capsys, checkpoint, out, *extra):
    rc = main(["evaluate", "--checkpoint", str(checkpoint), "--episodes", "1", "--env-kwargs", ENV,
               "--out", str(out), "--quiet", *extra])
    return rc, capsys.readouterr()


@pytest.fixture(scope="module")
def ppo_zip(tmp_path_factory):
    """An untrained SB3 PPO zip of the env, with its statistics as .npz."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import envs  # noqa: F401
    from train.checkpoints import VecNormStats

    torch.set_num_threads(1)
    d = tmp_path_factory.mktemp("ppo")
    env = gym.make("Solo12Footstep-v0", max_episode_steps=-1, episode_seconds=0.5)
    PPO("MlpPolicy", env, n_steps=8, batch_size=8, device="cpu", seed=0).save(d / "model.zip")
    vn = VecNormalize(DummyVecEnv([lambda: env]))
    rng = np.random.default_rng(0)
    vn.obs_rms.mean = rng.normal(size=67)
    vn.obs_rms.var = rng.uniform(0.5, 2.0, size=67)
    vn.obs_rms.count = 123.0
    VecNormStats.from_vecnormalize(vn).save(d / "model_vecnormalize.npz")
    env.close()
    return d / "model.zip"


def _copy_model(ppo_zip, d: Path, stats=True) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(ppo_zip, d / "model.zip")
    if stats:
        shutil.copy(ppo_zip.with_name("model_vecnormalize.npz"), d / "model_vecnormalize.npz")
    return d / "model.zip"


# ============================================================================ crafted payloads
@pytest.mark.slow
def test_bc_pt_with_pickle_payload_is_refused(tmp_path):
    import torch

    marker = tmp_path / "marker"
    evil = tmp_path / "model.pt"
    torch.save({"format": "solostep-bc-v1", "obs_dim": _Payload(marker), "act_dim": 8, "config": {},
                "state_dict": {}}, evil)
    r = subprocess.run([sys.executable, "-m", "train.cli", "evaluate", "--checkpoint", str(evil), "--episodes", "1",
                        "--env-kwargs", ENV, "--out", str(tmp_path / "o"), "--quiet"], cwd=ROOT,
                       capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 2
    line = _one_error_line(r.stderr)
    assert str(evil) in line and "--trust-checkpoint" in line
    assert not marker.exists()
    # the payload is live: a full unpickle runs it
    torch.load(evil, weights_only=False)
    assert marker.exists()


@pytest.mark.slow
def test_vecnormalize_pkl_payload_is_refused(ppo_zip, tmp_path, capsys):
    marker = tmp_path / "marker"
    model = _copy_model(ppo_zip, tmp_path / "run", stats=False)
    pkl = model.with_name("model_vecnormalize.pkl")
    pkl.write_bytes(pickle.dumps(_Payload(marker)))
    rc, cap = _evaluate(capsys, model, tmp_path / "ev")
    assert rc == 2
    line = _one_error_line(cap.err)
    assert str(pkl) in line and "--trust-checkpoint" in line
    # --resume reads the same file: refused as well, before any env starts
    rc = main(["train", "ppo", "--timesteps", "32", "--resume", str(model), "--out", str(tmp_path / "res"),
               "--env-kwargs", ENV, "--quiet"])
    assert rc == 2
    line = _one_error_line(capsys.readouterr().err)
    assert str(pkl) in line and "--trust-checkpoint" in line
    # beside an .npz statistics file the pickle is ignored
    shutil.copy(ppo_zip.with_name("model_vecnormalize.npz"), model.with_name("model_vecnormalize.npz"))
    rc, _ = _evaluate(capsys, model, tmp_path / "ev2")
    assert rc == 0
    assert not marker.exists()


def _inject_serialized(zip_path: Path, marker: Path) -> None:
    """Replace the ``:serialized:`` values of the zip's ``data`` by a pickle writing ``marker``."""
    with zipfile.ZipFile(zip_path) as zf:
        entries = {n: zf.read(n) for n in zf.namelist()}
    data = json.loads(entries["data"])
    payload = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    hits = 0
    for value in data.values():
        if isinstance(value, dict) and ":serialized:" in value:
            value[":serialized:"] = payload
            hits += 1
    assert hits >= 3  # policy_class, spaces, schedules
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(zip_path, "w") as zf:
        for name, raw in entries.items():
            zf.writestr(name, raw)


@pytest.mark.slow
def test_sb3_zip_serialized_payload_is_never_decoded(ppo_zip, tmp_path, capsys, caplog):
    marker = tmp_path / "marker"
    model = _copy_model(ppo_zip, tmp_path / "run")
    _inject_serialized(model, marker)
    rc, cap = _evaluate(capsys, model, tmp_path / "ev")
    assert rc == 0, cap.err
    assert "ppo" in json.loads((tmp_path / "ev" / "results.json").read_text())["results"]
    assert not marker.exists()
    # --resume continues from the same zip without decoding the payload
    rc = main(["train", "ppo", "--timesteps", "8", "--resume", str(model), "--out", str(tmp_path / "res"),
               "--n-steps", "8", "--batch-size", "8", "--n-epochs", "1", "--eval-episodes", "1",
               "--env-kwargs", ENV, "--quiet"])
    assert rc == 0
    assert not marker.exists()
    assert "Adam starts afresh" not in caplog.text  # its optimizer state loads safely too (else train.ppo warns)
    assert json.loads((tmp_path / "res" / "config.json").read_text())["num_timesteps"] == 8
    # the payload is live: SB3's loader decodes it
    from stable_baselines3.common.save_util import load_from_zip_file
    try:
        load_from_zip_file(str(model), device="cpu")
    except Exception:
        pass  # the payload ran before any error of the decoded values
    assert marker.exists()


def test_safe_policy_matches_sb3_load(ppo_zip):
    """The rebuilt policy and statistics act exactly as SB3's PPO.load + VecNormalize."""
    from stable_baselines3 import PPO

    from train.checkpoints import VecNormStats
    from train.evaluate import SB3Policy

    pol = SB3Policy(ppo_zip)
    ref = PPO.load(str(ppo_zip), device="cpu")  # a zip this test wrote: trusted
    stats = VecNormStats.load(ppo_zip.with_name("model_vecnormalize.npz"))
    assert stats.obs_count == 123.0
    obs = np.random.default_rng(1).normal(size=(16, 67)).astype(np.float32) * 3
    norm = np.clip((obs - stats.obs_mean) / np.sqrt(stats.obs_var + stats.epsilon), -10, 10)
    np.testing.assert_allclose(pol.vecnorm.normalize_obs(obs), norm, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(pol.predict(obs)[0], ref.predict(norm.astype(np.float32), deterministic=True)[0],
                               atol=1e-6)


@pytest.mark.slow
def test_trust_checkpoint_allows_an_old_bc_file(tmp_path, capsys):
    """A BC file that needs pickle (here a numpy scalar in its config) is refused unless trusted."""
    import torch

    from agents import BCPolicy

    pol = BCPolicy(67)
    old = tmp_path / "model.pt"
    torch.save({"format": "solostep-bc-v1", "obs_dim": 67, "act_dim": 8, "config": {"lr": np.float64(1e-3)},
                "state_dict": pol.model.state_dict()}, old)
    with pytest.raises(ValueError, match="trust-checkpoint"):
        BCPolicy.load(old)
    assert BCPolicy.load(old, trust=True).obs_dim == 67
    rc, cap = _evaluate(capsys, old, tmp_path / "ev")
    assert rc == 2 and "--trust-checkpoint" in _one_error_line(cap.err)
    rc, cap = _evaluate(capsys, old, tmp_path / "ev", "--trust-checkpoint")
    assert rc == 0, cap.err


# ============================================================================ bad run files
@pytest.mark.parametrize("key", ["obs_dim", "state_dict", "config"])
def test_bc_missing_key(tmp_path, capsys, key):
    import torch

    from agents import BCPolicy

    path = tmp_path / "model.pt"
    BCPolicy(67).save(path)
    blob = torch.load(path, weights_only=True)
    del blob[key]
    torch.save(blob, path)
    with pytest.raises(ValueError, match=key):
        BCPolicy.load(path)
    rc, cap = _evaluate(capsys, path, tmp_path / "ev")
    line = _one_error_line(cap.err)
    assert rc == 2 and str(path) in line and repr(key) in line


@pytest.mark.parametrize("content", [b"", b"garbage, not an npz", pickle.dumps({"obs_mean": 1})])
def test_bad_statistics_file(ppo_zip, tmp_path, capsys, content):
    model = _copy_model(ppo_zip, tmp_path / "run", stats=False)
    stats = model.with_name("model_vecnormalize.npz")
    stats.write_bytes(content)
    rc, cap = _evaluate(capsys, model, tmp_path / "ev")
    line = _one_error_line(cap.err)
    assert rc == 2 and str(stats) in line


def test_statistics_with_a_missing_entry(ppo_zip, tmp_path, capsys):
    model = _copy_model(ppo_zip, tmp_path / "run")
    stats = model.with_name("model_vecnormalize.npz")
    with np.load(stats) as z:
        entries = {k: z[k] for k in z.files if k != "obs_var"}
    with open(stats, "wb") as fh:
        np.savez(fh, **entries)
    rc, cap = _evaluate(capsys, model, tmp_path / "ev")
    line = _one_error_line(cap.err)
    assert rc == 2 and str(stats) in line and "'obs_var'" in line


@pytest.fixture(scope="module")
def residual_zip(tmp_path_factory):
    """An untrained SB3 PPO zip of the residual env (observations 67 + 8)."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    import envs  # noqa: F401
    from agents import ResidualWrapper, ZeroPolicy

    d = tmp_path_factory.mktemp("residual")
    env = ResidualWrapper(gym.make("Solo12Footstep-v0", max_episode_steps=-1, episode_seconds=0.5), ZeroPolicy())
    PPO("MlpPolicy", env, n_steps=8, batch_size=8, device="cpu").save(d / "res.zip")
    env.close()
    return d / "res.zip"


@pytest.mark.parametrize("content, needle", [
    ("[1, 2]", "JSON object"),
    ("{bad", "cannot read"),
    ('{"base": "mcp", "scale": 0.3}', "mpc, heuristic, zero"),
    ('{"base": "mpc", "scale": -1}', "scale"),
])
def test_bad_residual_json(residual_zip, tmp_path, capsys, content, needle):
    d = tmp_path / "run"
    d.mkdir()
    shutil.copy(residual_zip, d / "model.zip")
    (d / "residual.json").write_text(content)
    rc, cap = _evaluate(capsys, d / "model.zip", tmp_path / "ev", "--policy", "residual")
    line = _one_error_line(cap.err)
    assert rc == 2 and str(d / "residual.json") in line and needle in line


@pytest.mark.slow
def test_residual_without_residual_json_says_its_base(residual_zip, tmp_path, capsys):
    d = tmp_path / "run"
    d.mkdir()
    shutil.copy(residual_zip, d / "model.zip")
    rc, cap = _evaluate(capsys, d / "model.zip", tmp_path / "ev", "--policy", "residual")
    assert rc == 0, cap.err
    assert "residual: base heuristic, scale 0.3 (from command line)" in cap.out
    doc = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert doc["residual"] == {"base": "heuristic", "scale": 0.3, "source": "command line"}


@pytest.mark.slow
def test_residual_kind_inferred_from_the_run_folder(residual_zip, tmp_path, capsys):
    from train.checkpoints import infer_kind

    run = tmp_path / "R"
    for sub in ("", "checkpoints", "best"):
        (run / sub).mkdir(parents=True, exist_ok=True)
    shutil.copy(residual_zip, run / "model.zip")
    shutil.copy(residual_zip, run / "checkpoints" / "rl_model_8_steps.zip")
    shutil.copy(residual_zip, run / "best" / "best_model.zip")
    (run / "config.json").write_text(json.dumps({"algorithm": "residual-ppo", "ppo": {"activation": "tanh"}}))
    (run / "residual.json").write_text('{"base": "zero", "scale": 0.3}')
    for ckpt in (run / "model.zip", run / "checkpoints" / "rl_model_8_steps.zip", run / "best" / "best_model.zip"):
        assert infer_kind(ckpt) == "residual", ckpt
    rc, cap = _evaluate(capsys, run / "checkpoints" / "rl_model_8_steps.zip", tmp_path / "ev")
    assert rc == 0, cap.err
    assert list(json.loads((tmp_path / "ev" / "results.json").read_text())["results"]) == ["residual"]
    # a ppo run folder, and a lone zip, stay ppo; a .pt is bc (dagger per its config.json)
    (run / "config.json").write_text(json.dumps({"algorithm": "ppo"}))
    assert infer_kind(run / "model.zip") == "ppo"
    assert infer_kind(tmp_path / "lone.zip") == "ppo"
    (run / "config.json").write_text(json.dumps({"algorithm": "dagger"}))
    assert infer_kind(run / "model.pt") == "dagger"
    # a residual model evaluated as ppo: one line saying so, not a broadcasting traceback
    rc, cap = _evaluate(capsys, run / "model.zip", tmp_path / "ev2", "--policy", "ppo")
    line = _one_error_line(cap.err)
    assert rc == 2 and "--policy residual" in line


# ============================================================================ video
@pytest.mark.slow
def test_video_frames_between_decisions(tmp_path):
    from train.evaluate import VideoRecorder, build, run_episode

    class Frames(list):
        append_data = list.append

    env, pol = build("zero", {"episode_seconds": 0.5})
    try:
        frames = Frames()
        rec = VideoRecorder(env, frames, size=(160, 120), fps=30)
        res = run_episode(env, pol, 0, recorder=rec)
        assert env.unwrapped.frame_callback is None  # unhooked after the episode
    finally:
        env.close()
    # one frame at reset, then 30 per simulated second (decisions are 0.16 s: ~6 per second)
    assert len(frames) == 1 + int(res["episode_s"] * 30 + 1e-6) and len(frames) > 2 * res["decisions"]
    assert frames[0].shape == (120, 160, 3) and frames[0].dtype == np.uint8
    assert any(np.abs(f.astype(int) - frames[0]).max() > 0 for f in frames[1:])  # the robot moves


@pytest.mark.slow
def test_video_cli_size_and_fps(tmp_path, capsys):
    import imageio.v2 as imageio

    rc = main(["evaluate", "--policy", "zero", "--episodes", "1", "--env-kwargs", ENV, "--out", str(tmp_path),
               "--video", "--video-size", "320x240", "--quiet"])
    assert rc == 0
    reader = imageio.get_reader(str(tmp_path / "videos" / "zero_flat.mp4"))
    try:
        frames = [f for f in reader]
        fps = reader.get_meta_data()["fps"]
    finally:
        reader.close()
    assert fps == pytest.approx(30) and frames[0].shape == (240, 320, 3) and len(frames) >= 14
    assert main(["evaluate", "--video", "--video-size", "big"]) == 2
    assert "--video-size" in _one_error_line(capsys.readouterr().err)



@pytest.mark.slow
def test_legacy_pkl_with_trust_and_conversion(ppo_zip, tmp_path, capsys):
    """An old run's pickled statistics: used with --trust-checkpoint, converted once to .npz."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import envs  # noqa: F401
    from train.checkpoints import VecNormStats
    from train.checkpoints import main as convert
    from train.evaluate import SB3Policy

    model = _copy_model(ppo_zip, tmp_path / "run", stats=False)
    stats = VecNormStats.load(ppo_zip.with_name("model_vecnormalize.npz"))
    venv = DummyVecEnv([lambda: gym.make("Solo12Footstep-v0", max_episode_steps=-1, episode_seconds=0.5)])
    vn = VecNormalize(venv)
    stats.apply(vn)
    vn.norm_reward = False
    pkl = model.with_name("model_vecnormalize.pkl")
    vn.save(str(pkl))  # what solostep train wrote before
    venv.close()
    with pytest.raises(ValueError, match="--trust-checkpoint"):
        SB3Policy(model)
    np.testing.assert_array_equal(SB3Policy(model, trust=True).vecnorm.obs_mean, stats.obs_mean)
    rc, cap = _evaluate(capsys, model, tmp_path / "ev", "--trust-checkpoint")
    assert rc == 0, cap.err
    assert convert([str(pkl)]) == 0
    converted = VecNormStats.load(pkl.with_suffix(".npz"))
    np.testing.assert_array_equal(converted.obs_var, stats.obs_var)
    assert converted.norm_reward is False
    assert SB3Policy(model).vecnorm_path == pkl.with_suffix(".npz")  # the .npz is used from now on

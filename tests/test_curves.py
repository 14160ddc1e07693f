"""Training-curve plot of PPO runs (train/curves.py)."""

import json

import numpy as np

from train.curves import load_run, main


def _run(tmp_path, timesteps, results, ep_lengths):
    """A run folder with ``eval/evaluations.npz`` as SB3's EvalCallback writes it."""
    run = tmp_path / "run"
    (run / "eval").mkdir(parents=True)
    np.savez(run / "eval" / "evaluations.npz", timesteps=np.array(timesteps), results=np.array(results),
             ep_lengths=np.array(ep_lengths))
    return run


def _reference(tmp_path, results):
    """An evaluate output folder with ``results.json`` holding ``results``."""
    ref = tmp_path / "ref"
    ref.mkdir()
    (ref / "results.json").write_text(json.dumps({"results": results}))
    return ref


def test_curves_from_eval_file(tmp_path):
    run = _run(tmp_path, [100, 200], [[1.0, 3.0], [5.0, 7.0]], [[62, 40], [62, 62]])
    r = load_run(run)
    np.testing.assert_allclose(r["reward"], [2.0, 6.0])
    np.testing.assert_allclose(r["success"], [0.5, 1.0])
    assert r["success_ci"][0, 0] < 0.5 < r["success_ci"][0, 1] and r["train"] is None
    out = tmp_path / "c.png"
    assert main([str(run), "--out", str(out)]) == 0
    assert out.stat().st_size > 5_000


def test_curves_missing_run_is_exit_2(tmp_path, capsys):
    assert main([str(tmp_path / "nope"), "--out", str(tmp_path / "c.png")]) == 2
    assert "no evaluations" in capsys.readouterr().err


def test_training_returns_from_tensorboard(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    run = _run(tmp_path, [100], [[1.0]], [[62]])
    w = SummaryWriter(str(run / "tb" / "PPO_1"))
    for step, value in ((256, 10.0), (512, 12.5)):
        w.add_scalar("rollout/ep_rew_mean", value, step)
    w.close()
    steps, ret = load_run(run)["train"]
    assert steps.tolist() == [256, 512]
    np.testing.assert_allclose(ret, [10.0, 12.5])
    assert main([str(run), "--out", str(tmp_path / "c.png")]) == 0


def test_reference_lines_from_evaluate_output(tmp_path, capsys):
    run = _run(tmp_path, [100], [[1.0]], [[62]])
    ref = _reference(tmp_path, {"mpc": {"pushes": {"mean_return": 87.8, "success_rate": 0.9}}})
    assert main([str(run), "--reference", str(ref), "--out", str(tmp_path / "c.png")]) == 0
    assert main([str(run), "--reference", str(tmp_path / "none"), "--out", str(tmp_path / "d.png")]) == 2
    assert "no results.json" in capsys.readouterr().err


def test_config_sets_full_length_and_warmup(tmp_path):
    run = _run(tmp_path, [100, 200], [[1.0, 3.0], [5.0, 7.0]], [[50, 40], [50, 62]])
    (run / "config.json").write_text(json.dumps({"max_decisions": 62, "ppo": {"critic_warmup": 150}}))
    r = load_run(run)
    np.testing.assert_allclose(r["success"], [0.0, 0.5])  # 50 decisions is a fall, not the full length
    assert r["critic_warmup"] == 150
    assert main([str(run), "--out", str(tmp_path / "c.png")]) == 0


def test_tracking_panel_from_eval_tracking(tmp_path, capsys):
    run = _run(tmp_path, [1, 100], [[1.0], [2.0]], [[62], [62]])
    np.savez(run / "eval" / "tracking.npz", timesteps=np.array([1, 100]), lin_vel=np.array([0.8, 0.9]),
             yaw_rate=np.array([0.7, 0.75]))
    steps, lin_vel = load_run(run)["tracking"]
    assert steps.tolist() == [1, 100]
    np.testing.assert_allclose(lin_vel, [0.8, 0.9])
    ref = _reference(tmp_path, {"mpc": {"flat": {"mean_return": 90.0, "success_rate": 1.0, "lin_vel_term": 0.85}}})
    assert main([str(run), "--reference", str(ref), "--out", str(tmp_path / "c.png")]) == 0
    from train.curves import load_reference
    assert [r[0] for r in load_reference(ref, "flat")] == ["mpc (flat)"]
    assert main([str(run), "--reference", str(ref), "--reference-suite", "pushes",
                 "--out", str(tmp_path / "d.png")]) == 2
    assert "--reference-suite 'pushes' is not in" in capsys.readouterr().err
    # a run without tracking.npz (older runs) has no tracking curve
    (run / "eval" / "tracking.npz").unlink()
    assert load_run(run)["tracking"] is None

"""Training-curve plot of PPO runs (train/curves.py)."""

import json

import numpy as np
import pytest

from train.curves import core_hours_at, group_summary, load_run, main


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


def _seed_run(tmp_path, name, timesteps, lengths, config):
    """A run folder named ``name`` with one evaluation episode per entry of ``lengths``."""
    run = tmp_path / name
    (run / "eval").mkdir(parents=True)
    np.savez(run / "eval" / "evaluations.npz", timesteps=np.array(timesteps),
             results=np.array([[float(n)] for n in lengths]), ep_lengths=np.array([[n] for n in lengths]))
    (run / "config.json").write_text(json.dumps({"algorithm": "ppo", "max_decisions": 62, **config}))
    return run


def test_group_band_over_seeds_and_core_hours(tmp_path, capsys):
    """--group: the mean and lowest-highest band on the steps both runs cover, and core-hours
    interpolated from each run's recorded wall time and cores."""
    host = {"provenance": {"host": {"cpu_count": 2}}, "start_timesteps": 0}
    a = _seed_run(tmp_path, "s0", [0, 100, 200], [62, 62, 40], {**host, "num_timesteps": 200, "wall_s": 3600.0})
    b = _seed_run(tmp_path, "s1", [0, 50, 150], [40, 62, 62], {**host, "num_timesteps": 150, "wall_s": 1800.0})
    ra, rb = load_run(a), load_run(b)
    np.testing.assert_allclose(ra["core_hours"], [0.0, 1.0, 2.0])   # 1 h x 2 cores over 200 steps
    np.testing.assert_allclose(rb["core_hours"], [0.0, 1 / 3, 1.0])
    g = group_summary("ppo", [ra, rb])
    x, mean, low, high = g["success_by_steps"]
    assert x.tolist() == [0, 50, 100, 150]      # 200 is beyond s1's last evaluation
    np.testing.assert_allclose(mean, [0.5, 1.0, 1.0, 0.75])   # s0 at 150: halfway from 1 to 0
    np.testing.assert_allclose(low, [0.0, 1.0, 1.0, 0.5])
    np.testing.assert_allclose(high, [1.0, 1.0, 1.0, 1.0])
    assert g["success_by_core_hours"][0][-1] == 1.0 and g["final_success"] == [0.0, 1.0]
    out = tmp_path / "g.png"
    assert main(["--group", "ppo", str(a), str(b), "--out", str(out)]) == 0
    assert out.stat().st_size > 5_000
    assert "ppo: 2 runs" in capsys.readouterr().out


def test_group_run_without_wall_time_is_left_out_of_core_hours(tmp_path, capsys):
    run = _seed_run(tmp_path, "s0", [0, 100], [62, 62], {"num_timesteps": None, "wall_s": None})
    assert load_run(run)["core_hours"] is None
    assert main(["--group", "ppo", str(run), "--out", str(tmp_path / "g.png")]) == 0
    assert "s0: no core-hours recorded" in capsys.readouterr().err


def test_shipped_baseline_core_hours_count_its_lineage():
    """A baseline grown with --resume: its core-hours pass through the recorded resume point."""
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "baselines" / "residual_mpc_pushes_hard_s0"
    record = json.loads((folder / "config.json").read_text())["baseline"]
    before = record["resumed_from"]
    hours = core_hours_at(folder, [0, before["env_steps"], record["env_steps"]])
    np.testing.assert_allclose(hours, [0.0, before["core_hours"], record["core_hours"]])


@pytest.mark.parametrize("argv, needle", [
    (["--out", "g.png"], "give run folders or --group"),
    (["--group", "ppo", "--out", "g.png"], "--group needs a label and at least one run folder"),
    (["run", "--group", "ppo", "run", "--out", "g.png"], "not both"),
])
def test_group_bad_input_exit_2(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and needle in capsys.readouterr().err

"""Shipped baselines (``python -m train.baselines``): a tiny residual-PPO run exported as a
data-only folder, evaluated and resumed from it by the existing loaders, the checkpoint
choice, an interrupted export, the training command, and tampered or pickled files refused;
a tiny BC student (and one read as DAgger) exported, verified, evaluated and shown on the
leaderboard with its budget in expert labels, a pickled ``model.pt`` refused, a run folder
without its model one line."""

import io
import json
import shlex
import shutil
import zipfile
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from train import baselines
from train.baselines import export, verify
from train.checkpoints import read_sb3_zip
from train.cli import main
from train.ppo import PPOConfig

ENV = '{"episode_seconds": 1.0}'
TINY = ["--num-envs", "1", "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1", "--eval-every", "32",
        "--eval-episodes", "1", "--checkpoint-every", "32", "--env-kwargs", ENV, "--quiet"]


class _Payload:
    """Unpickling this writes ``marker`` (what a malicious file would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('pwned')",))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A residual-ppo run of 64 env steps (checkpoints at 32 and 64)."""
    out = tmp_path_factory.mktemp("run") / "run"
    rc = main(["train", "residual-ppo", "--base", "heuristic", "--timesteps", "64", "--out", str(out), *TINY])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def baseline(run_dir, tmp_path_factory):
    dest = tmp_path_factory.mktemp("baselines") / "tiny_residual"
    export(run_dir, dest)
    return dest


def _evaluate(checkpoint, out, capsys=None):
    rc = main(["evaluate", "--checkpoint", str(checkpoint), "--episodes", "1", "--seed", "7", "--env-kwargs", ENV,
               "--out", str(out), "--quiet"])
    return rc


def test_export_writes_a_data_only_pruned_run(run_dir, baseline):
    files = sorted(p.relative_to(baseline).as_posix() for p in baseline.rglob("*") if p.is_file())
    assert files == ["config.json", "eval/evaluations.npz", "eval/tracking.npz", "model.zip",
                     "model_vecnormalize.npz", "residual.json"]
    with zipfile.ZipFile(baseline / "model.zip") as zf:
        assert sorted(zf.namelist()) == ["data", "policy.optimizer.pth", "policy.pth"]
        import torch
        policy = torch.load(io.BytesIO(zf.read("policy.pth")), weights_only=True)
        optimizer = torch.load(io.BytesIO(zf.read("policy.optimizer.pth")), weights_only=True)
    source = read_sb3_zip(run_dir / "model.zip")
    assert policy.keys() == source.policy.keys()
    assert all(np.array_equal(policy[k].numpy(), source.policy[k].numpy()) for k in policy)
    assert optimizer["param_groups"][0]["lr"] == pytest.approx(3e-4)
    assert sum(p.stat().st_size for p in baseline.rglob("*") if p.is_file()) < 5e6
    cfg = json.loads((baseline / "config.json").read_text())
    record = cfg["baseline"]
    assert cfg["algorithm"] == "residual-ppo" and cfg["num_timesteps"] == 64
    assert record["env_steps"] == 64 and record["suite"] == "flat" and record["training_seed"] == 0
    assert record["source"] == {"run": str(run_dir), "checkpoint": "model.zip", "selection": "newest"}
    assert record["wall_source"] == "config.json wall_s" and record["wall_s"] == pytest.approx(cfg["wall_s"])
    assert record["core_hours"] == pytest.approx(cfg["wall_s"] * record["cores"] / 3600)
    assert record["host"]["cpu"] and record["host"]["cores"] >= 1 and len(record["commit"].split()[0]) == 40
    assert set(record["files"]) == set(files) - {"config.json"}
    curve = np.load(baseline / "eval" / "evaluations.npz", allow_pickle=False)
    assert curve["timesteps"].tolist() == [1, 32, 64] and curve["results"].shape == (3, 1)
    assert verify(baseline) == []
    assert main(["baseline", "verify", str(baseline)]) == 0   # the solostep subcommand


def test_training_command_rebuilds_the_config(run_dir, baseline):
    from train.cli import module_parser
    from train.ppo import resolve_config

    cfg = json.loads((run_dir / "config.json").read_text())
    argv = shlex.split(json.loads((baseline / "config.json").read_text())["baseline"]["training_command"])
    assert argv[:3] == ["solostep", "train", "residual-ppo"]
    args = module_parser("train.train").parse_args(argv[2:])
    assert asdict(resolve_config(args, None)) == cfg["ppo"]
    assert (args.suite, args.seed, args.timesteps, args.num_envs, args.out) == ("flat", 0, 64, 1, str(run_dir))
    assert json.loads(args.env_kwargs) == {"episode_seconds": 1.0}


def test_evaluate_from_the_baseline_folder(run_dir, baseline, tmp_path):
    assert _evaluate(baseline, tmp_path / "b") == 0
    assert _evaluate(run_dir / "model.zip", tmp_path / "r") == 0
    got = json.loads((tmp_path / "b" / "results.json").read_text())
    ref = json.loads((tmp_path / "r" / "results.json").read_text())
    assert list(got["results"]) == ["residual"]   # the kind is read from the folder's config.json
    assert got["residual"]["base"] == "heuristic"
    a, b = got["episodes"]["residual"]["flat"][0], ref["episodes"]["residual"]["flat"][0]
    assert a["seed"] == b["seed"] == 7
    assert a["return"] == pytest.approx(b["return"], abs=1e-9) and a["decisions"] == b["decisions"]


def test_resume_from_the_baseline_continues_steps_adam_and_curve(baseline, tmp_path, capsys):
    out = tmp_path / "more"
    rc = main(["train", "residual-ppo", "--timesteps", "32", "--resume", str(baseline), "--out", str(out), *TINY])
    cap = capsys.readouterr()
    text = cap.out + cap.err   # results on stdout, notes on stderr
    assert rc == 0
    assert "Adam starts afresh" not in text
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["start_timesteps"] == 64 and cfg["num_timesteps"] == 96
    assert np.load(out / "eval" / "evaluations.npz")["timesteps"].tolist() == [1, 32, 64, 96]
    assert read_sb3_zip(out / "model.zip").data["num_timesteps"] == 96
    # Adam went on from the baseline's state: its step count grew (afresh it would be one update's)
    before = read_sb3_zip(baseline / "model.zip").optimizer["state"][0]["step"]
    after = read_sb3_zip(out / "model.zip").optimizer["state"][0]["step"]
    assert float(before) >= 1 and float(after) == float(before) + 1
    again = export(out, tmp_path / "again")   # the resumed run exports in turn
    assert again["env_steps"] == 96 and again["wall_source"].endswith("resumed at 64 env steps)")
    # its command resumes; the std it starts at is the checkpoint's, not a flag the command takes
    argv = shlex.split(again["training_command"])
    assert argv[argv.index("--resume") + 1].startswith(str(baseline)) and "--log-std-init" not in argv
    assert cfg["ppo"]["residual_log_std_init"] != PPOConfig().residual_log_std_init
    # its budget counts the baseline's training too, and names where it came from
    first = json.loads((baseline / "config.json").read_text())["baseline"]
    lineage = again["resumed_from"]
    assert lineage["baseline"] == str(baseline) and lineage["env_steps"] == 64
    assert lineage["training_commands"] == [first["training_command"]] and lineage["commits"] == [first["commit"]]
    own = again["wall_s"] * again["cores"] / 3600
    assert again["core_hours"] == pytest.approx(first["core_hours"] + own)
    # grown once more from that export: the chain goes on, the hours add up once each
    rc = main(["train", "residual-ppo", "--timesteps", "32", "--resume", str(tmp_path / "again"),
               "--out", str(tmp_path / "more2"), *TINY])
    third = export(tmp_path / "more2", tmp_path / "third")
    assert rc == 0 and third["env_steps"] == 128
    assert third["resumed_from"]["training_commands"] == [first["training_command"], again["training_command"]]
    assert third["core_hours"] == pytest.approx(again["core_hours"] + third["wall_s"] * third["cores"] / 3600)


def test_resume_through_a_run_folder_keeps_the_lineage(baseline, tmp_path):
    """baseline -> run A (--resume baselines/NAME) -> run B (--resume out/A) -> export: B's
    budget counts the baseline's, A's and its own training, with every command and commit."""
    first = json.loads((baseline / "config.json").read_text())["baseline"]
    run_a, run_b = tmp_path / "a", tmp_path / "b"
    assert main(["train", "residual-ppo", "--timesteps", "64", "--resume", str(baseline), "--out", str(run_a), *TINY]) == 0
    assert main(["train", "residual-ppo", "--timesteps", "32", "--resume", str(run_a), "--out", str(run_b), *TINY]) == 0
    cfg_a = json.loads((run_a / "config.json").read_text())
    got = export(run_b, tmp_path / "grown")
    lineage = got["resumed_from"]
    assert got["env_steps"] == 160 and lineage["run"] == str(run_a) and lineage["env_steps"] == 128
    assert lineage["training_commands"] == [first["training_command"], baselines.training_command(cfg_a)]
    assert len(lineage["commits"]) == 2 and lineage["commits"][0] == first["commit"]
    hours_a = cfg_a["wall_s"] * cfg_a["provenance"]["host"]["cpu_count"] / 3600
    assert lineage["core_hours"] == pytest.approx(first["core_hours"] + hours_a)
    assert got["core_hours"] == pytest.approx(lineage["core_hours"] + got["wall_s"] * got["cores"] / 3600)
    # a run resumed from an intermediate checkpoint of A: A's hours up to it are not known
    shutil.rmtree(run_b)
    assert main(["train", "residual-ppo", "--timesteps", "32", "--resume", str(run_a / "checkpoints" / "rl_model_96_steps.zip"),
                 "--out", str(run_b), *TINY]) == 0
    partial = export(run_b, tmp_path / "partial")
    assert partial["resumed_from"]["run"] == str(run_a) and partial["resumed_from"]["env_steps"] == 96
    assert partial["resumed_from"]["core_hours"] is None
    assert partial["core_hours"] is None


def test_choice_passes_over_a_checkpoint_being_written(run_dir, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    (run / "model.zip").unlink()
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "finished": False, "wall_s": None, "num_timesteps": None}))
    raw = (run / "checkpoints" / "rl_model_64_steps.zip").read_bytes()
    (run / "checkpoints" / "rl_model_96_steps.zip").write_bytes(raw[: len(raw) // 2])   # cut mid-write
    shutil.copy(run / "checkpoints" / "rl_model_64_steps_vecnormalize.npz",
                run / "checkpoints" / "rl_model_96_steps_vecnormalize.npz")
    shutil.copy(run / "checkpoints" / "rl_model_64_steps.zip", run / "checkpoints" / "rl_model_128_steps.zip")
    # rl_model_128 has no statistics yet: SB3 wrote the zip, the .npz comes next
    record = export(run, tmp_path / "bl")
    assert record["source"]["checkpoint"] == "checkpoints/rl_model_64_steps.zip" and record["env_steps"] == 64
    err = capsys.readouterr().err
    assert "rl_model_96_steps.zip" in err and "rl_model_128_steps.zip (no .npz statistics)" in err
    assert record["wall_source"].startswith("first tensorboard")   # a run still training
    assert 0 <= record["wall_s"] < 3600
    best = export(run, tmp_path / "best", source="best")
    assert best["source"]["checkpoint"] == "best/best_model.zip"


def test_export_is_atomic_and_refuses_to_overwrite(run_dir, baseline, tmp_path, monkeypatch, capsys):
    dest = tmp_path / "bl" / "x"

    def interrupted(*_args, **_kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(baselines, "_write_curve", interrupted)
    with pytest.raises(KeyboardInterrupt):
        export(run_dir, dest)
    assert list((tmp_path / "bl").iterdir()) == []   # neither the folder nor its temporary
    monkeypatch.undo()
    assert baselines.main(["export", str(run_dir), str(baseline)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists" in err[0] and "--force" in err[0]
    assert baselines.main(["export", str(tmp_path), str(dest)]) == 2
    assert "has no config.json" in capsys.readouterr().err


def test_export_with_force_replaces_and_ships_results(run_dir, baseline, tmp_path):
    dest = tmp_path / "bl"
    export(run_dir, dest)
    (dest / "stale.txt").write_text("old")
    assert _evaluate(baseline, tmp_path / "ev") == 0
    assert baselines.main(["export", str(run_dir), str(dest), "--force", "--results",
                           str(tmp_path / "ev" / "results.json"), "--command", "solostep train residual-ppo x"]) == 0
    assert not (dest / "stale.txt").exists() and (dest / "results.json").is_file()
    record = json.loads((dest / "config.json").read_text())["baseline"]
    assert record["training_command"] == "solostep train residual-ppo x" and record["command_source"] == "given"
    assert "results.json" in record["files"] and verify(dest) == []
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def _tamper_policy(folder: Path, payload) -> None:
    import torch

    buf = io.BytesIO()
    torch.save({"weight": torch.zeros(2), "extra": payload}, buf)
    with zipfile.ZipFile(folder / "model.zip") as zf:
        entries = {n: zf.read(n) for n in zf.namelist()}
    entries["policy.pth"] = buf.getvalue()
    with zipfile.ZipFile(folder / "model.zip", "w") as zf:
        for name, raw in entries.items():
            zf.writestr(name, raw)


def test_a_tampered_baseline_is_refused_without_running_code(baseline, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(baseline, bad)
    marker = tmp_path / "pwned"
    _tamper_policy(bad, _Payload(marker))
    capsys.readouterr()
    assert _evaluate(bad, tmp_path / "ev") == 2
    assert "not a plain state dict" in capsys.readouterr().err
    assert main(["train", "residual-ppo", "--timesteps", "32", "--resume", str(bad), "--out", str(tmp_path / "r"),
                 *TINY]) == 2
    problems = verify(bad)
    assert any("changed since export" in p for p in problems)
    assert any("does not load with weights_only" in p for p in problems)
    assert baselines.main(["verify", str(bad)]) == 1
    assert not marker.exists()


def test_pickled_statistics_are_refused(baseline, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(baseline, bad)
    marker = tmp_path / "pwned"
    (bad / "model_vecnormalize.npz").unlink()
    import pickle
    (bad / "model_vecnormalize.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    capsys.readouterr()
    assert _evaluate(bad, tmp_path / "ev") == 2
    err = capsys.readouterr().err
    assert "--trust-checkpoint" in err and "unpickling can run code" in err
    problems = verify(bad)
    assert any("model_vecnormalize.npz: missing" in p for p in problems)
    assert any("model_vecnormalize.pkl: a file kind a baseline does not hold" in p for p in problems)
    assert not marker.exists()


def test_evaluate_all_baselines(baseline, student_run, tmp_path, capsys):
    assert baselines.main(["evaluate", "--root", str(tmp_path / "none")]) == 0
    assert "no baselines in" in capsys.readouterr().out
    root = tmp_path / "baselines"
    shutil.copytree(baseline, root / baseline.name)
    export(student_run, root / "tiny_bc")
    (root / "not_a_baseline").mkdir()
    assert baselines.main(["evaluate", "--root", str(root), "--episodes", "1", "--out", str(tmp_path / "ev")]) == 0
    doc = json.loads((tmp_path / "ev" / baseline.name / "results.json").read_text())
    assert doc["seeds"] == [200000] and list(doc["results"]["residual"]) == ["flat"]
    doc = json.loads((tmp_path / "ev" / "tiny_bc" / "results.json").read_text())   # a student, on its suite
    assert doc["seeds"] == [200000] and list(doc["results"]) == ["bc"] and list(doc["results"]["bc"]) == ["flat"]
    assert baselines.main(["evaluate", "--root", str(root), "--episodes", "0"]) == 2


# ============================================================================ students (bc / dagger)
@pytest.fixture(scope="module")
def student_run(tmp_path_factory):
    """A ``train bc --initial-labels`` run (2 epochs) on the 32 labels of a (hand-written)
    2-episode DAgger run whose config.json and history.json lie beside its labels."""
    from agents.bc import save_labels

    root = tmp_path_factory.mktemp("student")
    rng = np.random.default_rng(0)
    dagger_run = root / "dagger"
    save_labels(dagger_run / "labels.npz", rng.normal(size=(32, 67)).astype(np.float32),
                np.zeros((32, 8), np.float32), np.ones((32, 4), bool))
    (dagger_run / "config.json").write_text(json.dumps({"algorithm": "dagger", "suite": "flat", "env_kwargs": {},
                                                        "dagger": {"seed": 3, "bc": {"seed": 3}}, "wall_s": 5.0}))
    (dagger_run / "history.json").write_text(json.dumps({"rounds": [{"iteration": 0, "episodes": 2, "labels": 32}],
                                                         "labels": 32}))
    out = root / "bc"
    assert main(["train", "bc", "--initial-labels", str(dagger_run / "labels.npz"), "--epochs", "2", "--seed", "4",
                 "--quiet", "--out", str(out)]) == 0
    return out


def test_a_student_round_trips_export_verify_evaluate(student_run, tmp_path):
    dest = tmp_path / "baselines" / "tiny_bc"
    record = export(student_run, dest)
    files = sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file())
    assert files == ["config.json", "history.json", "model.pt"]
    assert (dest / "model.pt").read_bytes() == (student_run / "model.pt").read_bytes()
    import torch
    blob = torch.load(dest / "model.pt", weights_only=True)
    assert blob["config"]["epochs"] == 2 and blob["config"]["seed"] == 4
    cfg = json.loads((dest / "config.json").read_text())
    run_cfg = json.loads((student_run / "config.json").read_text())
    assert cfg["algorithm"] == "bc" and cfg["model"] == str(dest / "model.pt") and cfg["baseline"] == record
    assert (record["policy"], record["suite"], record["training_seed"], record["env_steps"]) == ("bc", "flat", 4, None)
    assert record["budget_unit"] == "expert labels" and record["expert_labels"] == 32
    # the labels came from the DAgger run beside them: its episodes and wall-clock time count
    assert (record["dataset_episodes"], record["rollout_episodes"], record["expert_episodes"]) == (0, 2, 2)
    assert record["upstream"]["run"] == str(student_run.parent / "dagger")
    assert record["wall_s"] == pytest.approx(run_cfg["wall_s"] + 5.0)
    assert record["core_hours"] == pytest.approx(record["wall_s"] * record["cores"] / 3600)
    assert shlex.split(record["training_command"]) == [
        "solostep", "train", "bc", "--initial-labels", str(student_run.parent / "dagger" / "labels.npz"),
        "--epochs", "2", "--seed", "4", "--out", str(student_run)]
    assert set(record["files"]) == {"history.json", "model.pt"} and len(record["commit"].split()[0]) == 40
    assert verify(dest) == [] and baselines.main(["verify", str(dest)]) == 0
    # the folder evaluates as the run's model.pt does, as a bc policy (read from its config.json)
    assert _evaluate(dest, tmp_path / "b") == 0
    assert _evaluate(student_run / "model.pt", tmp_path / "r") == 0
    got = json.loads((tmp_path / "b" / "results.json").read_text())
    ref = json.loads((tmp_path / "r" / "results.json").read_text())
    assert list(got["results"]) == ["bc"]
    a, b = got["episodes"]["bc"]["flat"][0], ref["episodes"]["bc"]["flat"][0]
    assert a["seed"] == 7 and a["return"] == pytest.approx(b["return"], abs=1e-9) and a["decisions"] == b["decisions"]
    # shipped with its results, the leaderboard shows it with its budget in labels / episodes
    assert baselines.main(["export", str(student_run), str(dest), "--force", "--results",
                           str(tmp_path / "b" / "results.json")]) == 0
    from train.leaderboard import _budget_text, collect_entries
    entries, _ = collect_entries(tmp_path)
    assert [(e.label, e.suite, e.n) for e in entries] == [("tiny_bc", "flat", 1)]
    assert _budget_text(entries[0].budget)[0] == "32 labels / 2 episodes"


def test_a_dagger_student_is_read_as_dagger(student_run, tmp_path):
    run = tmp_path / "dagger_run"
    shutil.copytree(student_run, run)
    bc_cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({
        **bc_cfg, "algorithm": "dagger", "dataset_id": None, "initial_labels": None, "suite": "flat",
        "dagger": {"iterations": 2, "episodes_per_iteration": 3, "beta0": 1.0, "beta_decay": 0.5, "seed": 9,
                   "bc": bc_cfg["bc"]}, "backend": "local"}))
    (run / "history.json").write_text(json.dumps({"rounds": [{"episodes": 3, "labels": 20},
                                                             {"episodes": 3, "labels": 32}], "labels": 32}))
    dest = tmp_path / "baselines" / "tiny_dagger"
    record = export(run, dest)
    assert (record["policy"], record["training_seed"], record["expert_episodes"]) == ("dagger", 9, 6)
    assert record["wall_source"].startswith("config.json wall_s (the DAgger rounds' expert labelling")
    argv = shlex.split(record["training_command"])
    assert argv[:5] == ["solostep", "train", "dagger", "--suite", "flat"]
    assert argv[5:] == ["--iterations", "2", "--episodes-per-iteration", "3", "--epochs", "2", "--seed", "4",
                        "--out", str(run)]
    assert _evaluate(dest, tmp_path / "ev") == 0
    assert list(json.loads((tmp_path / "ev" / "results.json").read_text())["results"]) == ["dagger"]


def test_a_pickled_student_is_refused_without_running_code(student_run, tmp_path, capsys):
    import torch

    good = tmp_path / "good"
    export(student_run, good)
    bad = tmp_path / "bad"
    shutil.copytree(good, bad)
    marker = tmp_path / "pwned"
    blob = torch.load(good / "model.pt", weights_only=True)
    torch.save({**blob, "extra": _Payload(marker)}, bad / "model.pt")
    torch.save({"w": torch.zeros(2)}, bad / "other.pt")   # plain tensors, but no file a baseline holds
    problems = verify(bad)
    assert any("model.pt: changed since export" in p for p in problems)
    assert any("model.pt: does not load with weights_only" in p for p in problems)
    assert any("other.pt: a file kind a baseline does not hold" in p for p in problems)
    assert baselines.main(["verify", str(bad)]) == 1
    capsys.readouterr()
    assert _evaluate(bad, tmp_path / "ev") == 2
    assert "not data-only" in capsys.readouterr().err
    assert baselines.main(["export", str(bad), str(tmp_path / "again")]) == 2   # export checks it too
    assert "not data-only" in capsys.readouterr().err
    assert not marker.exists()


@pytest.mark.parametrize("missing, message", [("model.pt", "no model.pt (a solostep train bc run writes"),
                                              ("history.json", "no history.json")])
def test_a_student_run_without_its_files_is_one_line(student_run, tmp_path, capsys, missing, message):
    run = tmp_path / "run"
    shutil.copytree(student_run, run)
    (run / missing).unlink()
    capsys.readouterr()
    assert baselines.main(["export", str(run), str(tmp_path / "bl")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and str(run) in err[0], err
    assert not (tmp_path / "bl").exists()


def test_student_export_options_checked(student_run, tmp_path, capsys):
    assert baselines.main(["export", str(student_run), str(tmp_path / "bl"), "--best"]) == 2
    assert "has one model, its model.pt" in capsys.readouterr().err
    assert baselines.main(["export", str(student_run), str(tmp_path / "bl"), "--suite", "moon"]) == 2
    assert "--suite: unknown suite 'moon'" in capsys.readouterr().err
    run = tmp_path / "run"
    shutil.copytree(student_run, run)
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "env_kwargs": {"friction_range": [0.1, 0.2]}}))
    assert baselines.main(["export", str(run), str(tmp_path / "bl")]) == 2
    assert "pass --suite SUITE" in capsys.readouterr().err
    assert export(run, tmp_path / "bl", suite="low-friction")["suite"] == "low-friction"


def test_resume_into_the_same_folder_keeps_the_earlier_part(tmp_path):
    """--resume RUN --out RUN replaces RUN/config.json: the lineage is read when the run starts."""
    run = tmp_path / "run"
    assert main(["train", "residual-ppo", "--base", "heuristic", "--timesteps", "64", "--out", str(run), *TINY]) == 0
    first = json.loads((run / "config.json").read_text())
    assert main(["train", "residual-ppo", "--timesteps", "32", "--resume", str(run), "--out", str(run), *TINY]) == 0
    got = export(run, tmp_path / "grown")
    lineage = got["resumed_from"]
    assert got["env_steps"] == 96 and lineage["run"] == str(run) and lineage["env_steps"] == 64
    hours = first["wall_s"] * first["provenance"]["host"]["cpu_count"] / 3600
    assert lineage["core_hours"] == pytest.approx(hours)
    assert lineage["training_commands"] == [baselines.training_command(first)]
    assert got["core_hours"] == pytest.approx(hours + got["wall_s"] * got["cores"] / 3600)

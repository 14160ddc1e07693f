"""CLI input handling: negative numbers as option values, and walk's checks before it simulates."""

import json
import os
import subprocess
import sys

import pytest

from tests.helpers import ROOT, function_imports_and_prints
from train.cli import (
    SUBCOMMANDS,
    build_parser,
    join_negative_values,
    main,
    module_parser,
)


def _one_value_number_options(parser):
    """(option, type) of every option of ``parser`` taking one number or comma list."""
    from train.walk import _triple

    return [(a.option_strings[-1], a.type) for a in parser._actions
            if a.option_strings and a.nargs is None and a.type in (int, float, _triple)]


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if a.choices and set(SUBCOMMANDS) <= set(a.choices))
    return {name: action.choices[name] for name in SUBCOMMANDS}


def test_every_number_option_takes_a_negative_value():
    seen = 0
    for name, sub in _subparsers().items():
        prefix = [name] + (["bc"] if name == "train" else []) + (["--dataset-id", "a/b-v0"]
                                                                 if name == "collect" else [])
        for option, typ in _one_value_number_options(sub):
            value, want = ("-0.3,0,-1e-3", (-0.3, 0.0, -1e-3)) if typ not in (int, float) else ("-2", typ(-2))
            key = option.lstrip("-").replace("-", "_")
            solostep = build_parser().parse_args(prefix + [option, value])
            python_m = module_parser(SUBCOMMANDS[name][0]).parse_args(prefix[1:] + [option, value])
            for args in (solostep, python_m):
                assert getattr(args, key) in (want, [want]), (name, option)
            seen += 1
    # walk --command/--push/--duration/--seed/--friction, evaluate, collect, train ppo/dagger numbers
    assert seen >= 20


@pytest.mark.parametrize("argv, field, want", [
    (["walk", "--command", "-0.3,0,0"], "command", (-0.3, 0.0, 0.0)),
    (["walk", "--command", "-.3,-0.1,-1"], "command", (-0.3, -0.1, -1.0)),
    (["walk", "--comm", "-0.3,0,0"], "command", (-0.3, 0.0, 0.0)),          # an abbreviation
    (["walk", "--command=-0.3,0,0"], "command", (-0.3, 0.0, 0.0)),
    (["walk", "--push", "-1,0,0", "--push", "2,-1,-2"], "push", [(-1.0, 0.0, 0.0), (2.0, -1.0, -2.0)]),
    (["walk", "--friction", "-inf"], "friction", float("-inf")),
    (["train", "ppo", "--log-std-init", "-0.5"], "log_std_init", -0.5),
    (["train", "dagger", "--beta-decay", "-1e-2"], "beta_decay", -0.01),
    (["evaluate", "--residual-scale", "-0.3"], "residual_scale", -0.3),
    (["collect", "--dataset-id", "a/b-v0", "--seed", "-3"], "seed", -3),
])
def test_negative_values_parse(argv, field, want):
    assert getattr(build_parser().parse_args(argv), field) == want


def test_join_leaves_other_tokens_alone():
    parser = module_parser("train.walk")
    argv = ["--command", "-0.3,0,0", "--quiet", "--planner", "mpc", "--", "--seed", "-1"]
    assert join_negative_values(parser, argv) == ["--command=-0.3,0,0", "--quiet", "--planner", "mpc",
                                                  "--", "--seed", "-1"]
    # a flag is not given the next token; an unknown option stays an error
    assert join_negative_values(parser, ["--quiet", "-1"]) == ["--quiet", "-1"]
    with pytest.raises(SystemExit):
        parser.parse_args(["--nope", "-1"])


def test_walk_negative_command_runs(tmp_path, capsys):
    out = tmp_path / "w.json"
    assert main(["walk", "--command", "-0.2,0,-0.1", "--duration", "0.2", "--push", "0.1,-0.5,0",
                 "--json", str(out), "--quiet"]) == 0
    s = json.loads(out.read_text())
    assert s["command"] == [-0.2, 0.0, -0.1] and s["pushes"] == [[0.1, -0.5, 0.0]]


@pytest.mark.slow
def test_python_m_walk_negative_command(tmp_path):
    out = tmp_path / "w.json"
    proc = subprocess.run([sys.executable, "-m", "train.walk", "--command", "-0.3,0,0", "--duration", "0.1",
                           "--json", str(out), "--quiet"], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out.read_text())["command"] == [-0.3, 0.0, 0.0]


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail a test that builds a simulator: the checks must come first."""
    import envs.walking

    def refuse(*a, **k):
        raise AssertionError("walk simulated before refusing its input")

    monkeypatch.setattr(envs.walking, "Solo12Sim", refuse)


@pytest.mark.parametrize("extra, needle", [
    (["--json", "/nonexistent/x.json"], "--json '/nonexistent/x.json': folder /nonexistent does not exist"),
    (["--plot", "/nonexistent/p.png"], "--plot '/nonexistent/p.png': folder /nonexistent does not exist"),
    (["--json", "{tmp}"], "is a folder"),
    (["--push", "30,1,0", "--duration", "10"], "push time must be before the end of the run (duration 10 s), got 30"),
    (["--push", "10,1,0", "--duration", "10"], "push time must be before the end of the run"),
    (["--push", "-1,0,0"], "push time must be >= 0 s, got -1"),
    (["--command", "-9,0,0"], "got (-9.0, 0.0, 0.0)"),
    (["--gui"], "--gui needs a display: DISPLAY is not set"),
])
def test_walk_refuses_before_simulating(extra, needle, tmp_path, capsys, monkeypatch, no_simulation):
    monkeypatch.delenv("DISPLAY", raising=False)
    rc = main(["walk", "--quiet"] + [e.replace("{tmp}", str(tmp_path)) for e in extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("solostep walk: error: ") and needle in err[0], err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_walk_refuses_unwritable_folder(tmp_path, capsys, no_simulation):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    rc = main(["walk", "--quiet", "--plot", str(ro / "p.png")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not writable" in err[0], err


@pytest.fixture
def flat_bc_checkpoint(tmp_path):
    """A BC model sized for the flat suite's observation (no height scan)."""
    from agents import BCConfig, BCPolicy
    from envs.footstep.observation import OBS_SIZE

    path = tmp_path / "flat_bc" / "model.pt"
    path.parent.mkdir()
    BCPolicy(OBS_SIZE, 8, BCConfig(epochs=0, hidden=(8, 8))).save(path)
    return path


@pytest.mark.parametrize("argv, needle", [
    (["evaluate", "--policy", "zero", "--episodes", "99999999999999999999"],
     "--episodes must be in [1, 100000], got 99999999999999999999"),
    (["collect", "--dataset-id", "a/b-v0", "--episodes", "99999999999999999999"],
     "--episodes must be in [1, 100000], got 99999999999999999999"),
    (["evaluate", "--policy", "zero", "--seed", "-3"], "--seed must be in [0, 4294967286], got -3"),  # 10 episodes
    (["evaluate", "--policy", "zero", "--seed", "4294967290", "--episodes", "10"],
     "--seed must be in [0, 4294967286], got 4294967290"),
    (["collect", "--dataset-id", "a/b-v0", "--seed", "-1"], "--seed must be in [0, 4294967286], got -1"),
    # a training seed (train.seeds): refused by evaluate, whose seeds never meet the training stream
    (["evaluate", "--policy", "zero", "--seed", "4294967296"],
     "--seed must be in [0, 4294967286], got 4294967296: seeds above 4294967295 are the training stream"),
    (["walk", "--seed", "-1"], "--seed must be in [0, 4294967295], got -1"),
    (["evaluate", "--policy", "zero", "--out", "{file}"], "--out '{file}' exists and is not a folder"),
    (["collect", "--dataset-id", "a/b-v0", "--root", "{file}"], "--root '{file}' exists and is not a folder"),
    (["evaluate", "--policy", "bc", "--checkpoint", "{bc}", "--suite", "stones"],
     "takes observations of size 67 and gives 8 actions; the env of this suite has 167 and 8"),
])
def test_bad_counts_seeds_and_paths_end_in_one_line(argv, needle, tmp_path, capsys, flat_bc_checkpoint,
                                                    no_simulation):
    """Refused before anything is built or allocated (the seeds are a lazy range, the counts
    bounded): one line on stderr naming the option and its range, exit code 2."""
    file = tmp_path / "a_file"
    file.write_text("x")
    fill = {"{file}": str(file), "{bc}": str(flat_bc_checkpoint)}
    argv = [fill.get(a, a) for a in argv]
    for key, value in fill.items():
        needle = needle.replace(key, value)
    rc = main(argv + ["--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and needle in err[0], err
    assert file.read_text() == "x"


@pytest.mark.parametrize("argv, needle", [
    (["evaluate", "--episodes", "abc"], "argument --episodes: invalid int value: 'abc'"),
    (["walk", "--duration", "x"], "argument --duration: invalid float value: 'x'"),
    (["train", "bc", "--epochs", "1.5"], "argument --epochs: invalid int value: '1.5'"),
])
def test_argparse_errors_are_one_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2
    assert len(err) == 1 and needle in err[0] and err[0].startswith("solostep "), err


def test_trust_checkpoint_help_names_every_unpickling_path():
    help_text = " ".join(module_parser("train.evaluate").format_help().split())
    assert "PPO.load" in help_text and ".pkl" in help_text and ".pt" in help_text


def test_notes_go_to_stderr_and_quiet_keeps_only_warnings(capsys):
    """The CLI's logging: plain message lines on stderr, INFO on; --quiet from WARNING on."""
    import logging

    from train.cli import configure_logging

    log = logging.getLogger("train.some_tool")
    try:
        configure_logging(quiet=False)
        configure_logging(quiet=False)   # configured twice: still one handler
        log.info("a note")
        configure_logging(quiet=True)
        log.info("a hidden note")
        log.warning("a warning")
    finally:
        configure_logging()
    out, err = capsys.readouterr()
    assert out == "" and err.splitlines() == ["a note", "a warning"]


#: What the tools may import inside a function: the heavy or optional stacks (agents loads torch).
LAZY_IMPORTS = ("ray", "torch", "stable_baselines3", "minari", "matplotlib", "tqdm", "rich", "agents")
#: The tools held to it (train/ppo.py, checkpoints.py, baselines.py and leaderboard.py have their own rules).
TOOL_MODULES = ("evaluate", "collect", "distributed", "train", "pool", "curves", "plots", "walk", "cli", "checks",
                "jsonio", "provenance", "suites", "stats", "interrupts", "seeds")


def test_tools_import_at_module_level():
    bad = [f"train/{name}.py:{line}: {module}" for name in TOOL_MODULES
           for _, module, line in function_imports_and_prints(ROOT / "train" / f"{name}.py")[0]
           if module.split(".")[0] not in LAZY_IMPORTS]
    assert bad == []

"""``solostep evaluate`` records each finished episode; ``--resume`` after an interruption
runs only the missing seeds and gives the uninterrupted run's results."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

import train.evaluate
from tests.helpers import ROOT, TINY
from train.cli import main


def _argv(out):
    return ["evaluate", "--policy", "random", "--suite", "flat", "pushes", "--episodes", "3", "--seed", "40",
            "--env-kwargs", TINY, "--out", str(out), "--quiet"]


def _without_walls(doc: dict) -> dict:
    for suites in doc["results"].values():
        for m in suites.values():
            m.pop("wall_s")
    for suites in doc["episodes"].values():
        for eps in suites.values():
            for e in eps:
                e.pop("wall_s")
    return doc


def test_interrupted_evaluation_resumes_to_the_same_results(tmp_path, monkeypatch, caplog):
    whole = tmp_path / "whole"
    assert main(_argv(whole)) == 0
    assert not (whole / train.evaluate.PARTIAL_NAME).exists()   # removed once results.json is written
    want = _without_walls(json.loads((whole / "results.json").read_text()))

    real = train.evaluate.run_episodes
    finished = []

    def stop_after_two(spec, seeds, *a, on_episode=None, **k):
        def then_stop(i, res):
            on_episode(i, res)
            finished.append(res["seed"])
            if len(finished) == 2:
                raise KeyboardInterrupt
        return real(spec, seeds, *a, on_episode=then_stop, **k)

    out = tmp_path / "cut"
    monkeypatch.setattr(train.evaluate, "run_episodes", stop_after_two)
    assert main(_argv(out)) == 130   # the CLI's answer to Ctrl-C
    partial = out / train.evaluate.PARTIAL_NAME
    assert not (out / "results.json").exists() and len(partial.read_text().splitlines()) == 2
    with open(partial, "a") as fh:   # a record the interruption cut in the middle
        fh.write('{"key": "x", "epis')

    calls = []
    monkeypatch.setattr(train.evaluate, "run_episodes",
                        lambda spec, seeds, *a, **k: calls.append([s for s in seeds if s not in (k.get("done") or {})])
                        or real(spec, seeds, *a, **k))
    assert main(_argv(out)[:-1] + ["--resume"]) == 0   # without --quiet: its notes
    assert calls == [[42], [40, 41, 42]]   # flat: the third seed only; pushes: all
    assert "random/flat: 2 of 3 episodes taken over" in caplog.text
    assert _without_walls(json.loads((out / "results.json").read_text())) == want
    assert not partial.exists()


def test_a_run_without_resume_replaces_the_records(tmp_path, capsys):
    out = tmp_path / "eval"
    out.mkdir()
    (out / train.evaluate.PARTIAL_NAME).write_text("{}\n")
    assert main(_argv(out)[:-1] + ["--episodes", "1"]) == 0   # later --episodes wins
    assert "--resume takes them over" in capsys.readouterr().err
    assert json.loads((out / "results.json").read_text())["results"]["random"]["flat"]["episodes"] == 1


def test_two_workers_record_every_episode_and_give_the_results_of_one(tmp_path, monkeypatch):
    """The pool writes each episode as it finishes (in any order); the results are those of
    one process, wall times aside."""
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(_argv(one)) == 0
    real = train.evaluate.run_episodes
    recorded = []

    def watch(spec, seeds, *a, on_episode=None, **k):
        def then_count(i, res):
            on_episode(i, res)
            recorded.append(len((two / train.evaluate.PARTIAL_NAME).read_text().splitlines()))
        return real(spec, seeds, *a, on_episode=then_count, **k)

    monkeypatch.setattr(train.evaluate, "run_episodes", watch)
    assert main(_argv(two) + ["--num-workers", "2"]) == 0
    assert recorded == list(range(1, 7))   # on disk as it came back: 3 seeds × 2 suites
    want, got = (_without_walls(json.loads((d / "results.json").read_text())) for d in (one, two))
    assert got == want


@pytest.mark.slow
def test_sigterm_to_workers_and_parent_keeps_the_records_and_resumes(tmp_path):
    """SIGTERM to the whole process group (as a service manager sends it) while two workers
    run: exit code 130, every record whole, and --resume ends with all the episodes."""
    out = tmp_path / "eval"
    argv = ["--policy", "heuristic", "--episodes", "24", "--env-kwargs", TINY, "--out", str(out), "--quiet"]
    proc = subprocess.Popen([sys.executable, "-m", "train.evaluate", *argv, "--num-workers", "2"], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    partial = out / train.evaluate.PARTIAL_NAME
    deadline = time.monotonic() + 120
    while not (partial.is_file() and partial.read_text().count("\n") >= 1):
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    lines = partial.read_text().splitlines()
    assert 1 <= len(lines) < 24 and all(json.loads(line)["episode"]["seed"] in range(24) for line in lines)
    assert main(["evaluate", *argv, "--resume"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert [e["seed"] for e in doc["episodes"]["heuristic"]["flat"]] == list(range(24))

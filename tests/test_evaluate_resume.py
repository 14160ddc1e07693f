"""``solostep evaluate`` records each finished episode; ``--resume`` after an interruption
runs only the missing seeds and gives the uninterrupted run's results."""

from __future__ import annotations

import json

import train.evaluate
from train.cli import main

TINY = '{"episode_seconds": 0.5}'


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


def test_interrupted_evaluation_resumes_to_the_same_results(tmp_path, monkeypatch, capsys):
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
    assert main(_argv(out) + ["--resume"]) == 0
    assert calls == [[42], [40, 41, 42]]   # flat: the third seed only; pushes: all
    assert "2 of 3 episodes taken over" in capsys.readouterr().out
    assert _without_walls(json.loads((out / "results.json").read_text())) == want
    assert not partial.exists()


def test_a_run_without_resume_replaces_the_records(tmp_path, capsys):
    out = tmp_path / "eval"
    out.mkdir()
    (out / train.evaluate.PARTIAL_NAME).write_text("{}\n")
    assert main(_argv(out)[:-1] + ["--episodes", "1"]) == 0   # later --episodes wins
    assert "--resume takes them over" in capsys.readouterr().err
    assert json.loads((out / "results.json").read_text())["results"]["random"]["flat"]["episodes"] == 1

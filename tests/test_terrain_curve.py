"""``benchmarks.terrain_curve``: cells equal ``solostep evaluate`` on the same seeds, the
table and plot are written, bad input exits 2 with one line."""

from __future__ import annotations

import json

import pytest

from benchmarks import terrain_curve


def test_curve_cell_is_the_evaluate_cell(tmp_path, capsys):
    from train.evaluate import aggregate, run_episodes
    from train.suites import suite_kwargs

    js, png = tmp_path / "curve.json", tmp_path / "curve.png"
    assert terrain_curve.main(["--suite", "stones", "--difficulties", "0.9", "--policy", "zero", "--episodes", "2",
                               "--seed", "11", "--num-workers", "1", "--quiet", "--json", str(js), "--plot", str(png)]) == 0
    cell = json.loads(js.read_text())["curve"]["stones"]["zero"][0]
    eps = run_episodes({"name": "zero", "env_kwargs": suite_kwargs("stones", {"terrain_difficulty": 0.9}), "seed": 11},
                       [11, 12], 1, progress=False)
    agg = aggregate(eps, 0.0)
    # blind on hard stones the zero action falls in both: the returns and lengths tell the cells apart
    assert cell["success_rate"] == agg["success_rate"] == 0.0
    assert cell["mean_return"] == agg["mean_return"] and cell["mean_episode_s"] == agg["mean_episode_s"]
    assert 0.5 < cell["mean_episode_s"] < 10.0
    assert cell["d"] == 0.9 and cell["episodes"] == 2
    assert cell["failed_seeds"] == [e["seed"] for e in eps if not e["success"]] == [11, 12]
    assert cell["provenance"]["code"].startswith("solostep==") or "/tree/" in cell["provenance"]["code"]
    assert png.stat().st_size > 1000
    assert "| zero | 0.00 [" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["--difficulties", "1.5"], "--difficulties must be in [0, 1]"),
    (["--learned", "dagger"], "LABEL=PATH"),
    (["--learned", "d=/no/such/model.pt"], "checkpoint not found"),
    (["--learned", "d=gaps:/no/such/model.pt"], "checkpoint not found: /no/such/model.pt"),
    (["--episodes", "0"], "--episodes"),
])
def test_bad_input_exits_2(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        terrain_curve.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_learned_per_suite_runs_on_its_suite_only(tmp_path):
    from agents import BCConfig, BCPolicy
    from envs.footstep.observation import TERRAIN_OBS_SIZE

    model, js = tmp_path / "model.pt", tmp_path / "curve.json"
    BCPolicy(TERRAIN_OBS_SIZE, 8, BCConfig(epochs=0, hidden=(8, 8), action_scale=0.2)).save(model)
    assert terrain_curve.main(["--suite", "stones", "gaps", "--difficulties", "0.9", "--policy", "zero",
                               "--learned", f"student=stones:{model}", "--episodes", "1", "--seed", "3",
                               "--num-workers", "1", "--quiet", "--json", str(js)]) == 0
    result = json.loads(js.read_text())["curve"]
    assert set(result["stones"]) == {"zero", "student"} and set(result["gaps"]) == {"zero"}
    assert result["stones"]["student"][0]["episodes"] == 1


def test_resume_takes_over_the_saved_cells(tmp_path, monkeypatch):
    import train.evaluate

    js = tmp_path / "curve.json"
    argv = ["--suite", "stones", "--policy", "zero", "--episodes", "1", "--seed", "5", "--num-workers", "1",
            "--quiet", "--json", str(js)]
    assert terrain_curve.main(argv + ["--difficulties", "0.9"]) == 0
    first = json.loads(js.read_text())["curve"]["stones"]["zero"][0]
    calls = []
    real = train.evaluate.run_episodes
    monkeypatch.setattr(train.evaluate, "run_episodes", lambda spec, *a, **k: calls.append(spec) or real(spec, *a, **k))
    assert terrain_curve.main(argv + ["--difficulties", "0.9", "0.8", "--resume"]) == 0
    cells = json.loads(js.read_text())["curve"]["stones"]["zero"]
    assert [c["d"] for c in cells] == [0.9, 0.8] and cells[0] == first
    assert len(calls) == 1 and calls[0]["env_kwargs"]["terrain_difficulty"] == 0.8
    with pytest.raises(SystemExit) as exc:   # other seeds: not the same cells
        terrain_curve.main(argv[:6] + ["6"] + argv[7:] + ["--difficulties", "0.9", "--resume"])
    assert exc.value.code == 2


def test_plot_takes_wilson_bounds_that_round_past_the_rate(tmp_path):
    cell = {"d": 0.5, "success_rate": 1.0, "success_ci95": [0.72, 1.0 - 1e-16], "episodes": 10}
    zero = {"d": 0.5, "success_rate": 0.0, "success_ci95": [1e-17, 0.28], "episodes": 10}
    terrain_curve.plot({"stones": {"a": [cell], "b": [zero]}}, str(tmp_path / "p.png"))
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_resume_mid_cell_runs_only_the_missing_seeds(tmp_path, monkeypatch):
    import train.evaluate
    import train.suites

    js = tmp_path / "curve.json"
    argv = ["--suite", "stones", "--policy", "zero", "--episodes", "2", "--seed", "21", "--num-workers", "1",
            "--quiet", "--json", str(js), "--difficulties", "0.9"]
    real = train.evaluate.run_episodes

    def stop_after_one(spec, seeds, *a, on_episode=None, **k):
        def then_stop(i, res):
            on_episode(i, res)
            raise KeyboardInterrupt
        return real(spec, seeds, *a, on_episode=then_stop, **k)

    monkeypatch.setattr(train.evaluate, "run_episodes", stop_after_one)
    with pytest.raises(KeyboardInterrupt):
        terrain_curve.main(argv)
    doc = json.loads(js.read_text())
    assert doc["curve"] == {"stones": {"zero": []}}
    assert [e["seed"] for e in doc["running"]["episodes"]] == [21] and doc["running"]["d"] == 0.9
    first = doc["running"]["episodes"][0]

    calls = []
    monkeypatch.setattr(train.evaluate, "run_episodes",
                        lambda spec, seeds, *a, **k: calls.append([s for s in seeds if s not in (k.get("done") or {})])
                        or real(spec, seeds, *a, **k))
    assert terrain_curve.main(argv + ["--resume"]) == 0
    doc = json.loads(js.read_text())
    cell = doc["curve"]["stones"]["zero"][0]
    assert calls == [[22]] and "running" not in doc
    assert cell["episodes"] == 2 and cell["resumed_episodes"] == 1
    again = real({"name": "zero", "env_kwargs": train.suites.suite_kwargs("stones", {"terrain_difficulty": 0.9}),
                  "seed": 21}, [21, 22], 1, progress=False)
    assert again[0]["return"] == first["return"] and again[0]["decisions"] == first["decisions"]
    assert cell["success_rate"] == train.evaluate.aggregate(again, 0.0)["success_rate"]
    assert cell["failed_seeds"] == [e["seed"] for e in again if not e["success"]]


def test_paired_table_pairs_cells_on_their_failed_seeds():
    def cell(d, failed=None):
        c = {"d": d, "success_rate": 0.0, "success_ci95": [0.0, 1.0], "episodes": 4}
        return c if failed is None else {**c, "failed_seeds": failed}

    result = {"stones": {"mpc": [cell(0.1, [1]), cell(0.5, [])], "a": [cell(0.1, [2, 3]), cell(0.5)]}}
    text = terrain_curve.paired_table(result, "stones", "mpc", [0, 1, 2, 3])
    row = [line for line in text.splitlines() if line.startswith("| a |")][0]
    # seed 1: a only; seeds 2, 3: mpc only -> (1 - 2) / 4, exact McNemar on 1 of 3 discordant pairs
    assert row.startswith("| a | -0.25 [") and "p 1 |" in row and row.endswith("| – |")
    assert terrain_curve.paired_table(result, "stones", "zero", [0, 1, 2, 3]) is None
    assert terrain_curve.paired_table({"stones": {"mpc": [cell(0.1)], "a": [cell(0.1)]}}, "stones", "mpc", [0]) is None


def test_report_prints_the_saved_cells_without_running(tmp_path, monkeypatch, capsys):
    import train.evaluate

    js, png = tmp_path / "curve.json", tmp_path / "curve.png"
    cell = {"d": 0.3, "success_rate": 0.5, "success_ci95": [0.1, 0.9], "episodes": 2, "failed_seeds": [4]}
    js.write_text(json.dumps({"seed": 3, "episodes": 2, "curve": {"stones": {"mpc": [{**cell, "failed_seeds": []}],
                                                                             "a": [cell], "b": []}}}))
    monkeypatch.setattr(train.evaluate, "run_episodes", lambda *a, **k: pytest.fail("--report ran episodes"))
    assert terrain_curve.main(["--report", "--json", str(js), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "| a | 0.50 [0.10, 0.90] |" in out and "| b | – |" in out and "| a | -0.50 [" in out
    assert png.stat().st_size > 1000
    for argv, needle in ((["--report"], "--json PATH"), (["--report", "--json", str(tmp_path / "no.json")], "no.json")):
        with pytest.raises(SystemExit) as exc:
            terrain_curve.main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err


def test_report_merges_a_curve_run_in_parts(tmp_path, monkeypatch, capsys):
    import train.evaluate

    def cell(d, rate):
        return {"d": d, "success_rate": rate, "success_ci95": [rate / 2, 1.0], "episodes": 2}

    a, b, merged = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "merged.json"
    a.write_text(json.dumps({"seed": 3, "episodes": 2, "curve": {"stones": {"mpc": [cell(0.5, 0.5), cell(0.1, 1.0)],
                                                                             "zero": [cell(0.1, 0.0)]}}}))
    b.write_text(json.dumps({"seed": 3, "episodes": 2, "running": {"episodes": []},
                             "curve": {"stones": {"mpc": [cell(0.5, 1.0)]}, "gaps": {"mpc": [cell(0.3, 0.5)]}}}))
    monkeypatch.setattr(train.evaluate, "run_episodes", lambda *a, **k: pytest.fail("--report ran episodes"))
    assert terrain_curve.main(["--report", "--json", str(merged), "--merge", str(a), str(b)]) == 0
    doc = json.loads(merged.read_text())
    assert (doc["seed"], doc["episodes"]) == (3, 2) and "running" not in doc
    # b's cell replaces a's at d = 0.5; cells sorted by d; a's other cells and b's other suite kept
    assert [(c["d"], c["success_rate"]) for c in doc["curve"]["stones"]["mpc"]] == [(0.1, 1.0), (0.5, 1.0)]
    assert list(doc["curve"]) == ["stones", "gaps"] and list(doc["curve"]["stones"]) == ["mpc", "zero"]
    assert "| mpc | 1.00 [0.50, 1.00] | 1.00 [0.50, 1.00] |" in capsys.readouterr().out
    # merging again into the merged file keeps it (the --json file is the first part)
    assert terrain_curve.main(["--report", "--json", str(merged), "--merge", str(b)]) == 0
    assert json.loads(merged.read_text()) == doc
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"seed": 3, "episodes": 5, "curve": {}}))
    for argv, needle in ((["--report", "--json", str(merged), "--merge", str(other)], "other.json has --seed 3 --episodes 5"),
                         (["--json", str(merged), "--merge", str(a)], "--merge needs --report"),
                         (["--report", "--merge", str(a)], "--json PATH")):
        with pytest.raises(SystemExit) as exc:
            terrain_curve.main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err

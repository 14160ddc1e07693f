import json

import pytest

from train.evaluate import wilson
from train.pool import main, pool


def _results(path, successes, suite="flat", seed0=0):
    path.mkdir(parents=True)
    eps = [{"seed": seed0 + i, "success": s} for i, s in enumerate(successes)]
    (path / "results.json").write_text(json.dumps({"episodes": {"bc": {suite: eps}}}))
    return str(path)


def test_pool_counts_every_run(tmp_path):
    a = _results(tmp_path / "a", [True] * 9 + [False])
    b = _results(tmp_path / "b", [True] * 6 + [False] * 4, seed0=10)
    r = pool([a, b], "flat")
    assert (r["successes"], r["episodes"]) == (15, 20)
    assert r["success_rate"] == pytest.approx(0.75)
    assert r["success_ci95"] == pytest.approx(list(wilson(15, 20)))
    assert [x["seeds"] for x in r["runs"]] == [[0, 9], [10, 19]]


def test_pool_errors(tmp_path, capsys):
    a = _results(tmp_path / "a", [True], suite="pushes")
    with pytest.raises(ValueError, match="flat"):
        pool([a], "flat")
    assert main(["--group", "bc", str(tmp_path / "missing")]) == 2
    assert "no results.json" in capsys.readouterr().err

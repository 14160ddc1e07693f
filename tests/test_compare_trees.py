"""benchmarks.compare_trees: paired rounds over source trees, argument errors."""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from benchmarks import compare_trees

ROOT = Path(__file__).resolve().parents[1]


def test_two_workers_on_this_tree_report_paired_rounds():
    """Both workers simulate the same seconds each round (same seeds, same code), and each
    ratio is the median over rounds of the per-round ratio to the first tree."""
    trees = [str(ROOT), str(ROOT) + "/"]          # this tree twice, under two spellings
    res = compare_trees.compare(trees, rounds=3, steps=2, seed=5)
    assert list(res) == trees
    base, other = res[trees[0]], res[trees[1]]
    assert other["sim_s"] == base["sim_s"] and len(base["sim_s"]) == 3
    assert all(s == pytest.approx(0.32, abs=0.05) for s in base["sim_s"])   # two trot steps
    for row in res.values():
        assert len(row["rounds"]) == 3
        assert all(w > 0 and c > 0 for w, c in row["rounds"])
        assert row["sim_per_wall_s"] == statistics.median(w for w, _ in row["rounds"])
    assert base["ratio_wall"] == 1.0 and base["ratio_cpu"] == 1.0
    assert other["ratio_wall"] == statistics.median(w / b for (w, _), (b, _) in zip(other["rounds"], base["rounds"]))
    assert other["ratio_cpu"] == statistics.median(c / b for (_, c), (_, b) in zip(other["rounds"], base["rounds"]))


@pytest.mark.parametrize("argv, message", [([str(ROOT), "--rounds", "0"], "--rounds must be >= 1"),
                                           (["/nonexistent"], "is not a checkout"),
                                           ([str(ROOT), str(ROOT)], "each tree once"),
                                           ([str(ROOT), "--suite", "moon"], "--suite: unknown suite 'moon'")])
def test_bad_arguments_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        compare_trees.run(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_env_kwargs_reach_the_workers():
    """The workers build the env with the kwargs given (a terrain runs; a bad kwarg stops the
    worker before it is ready)."""
    trees = [str(ROOT), str(ROOT) + "/"]
    res = compare_trees.compare(trees, rounds=1, steps=1, seed=5, env_kwargs={"terrain": "stones"})
    assert res[trees[0]]["sim_s"] == res[trees[1]]["sim_s"] and res[trees[0]]["sim_s"][0] > 0
    with pytest.raises(RuntimeError, match="exited before it was ready"):
        compare_trees.compare(trees[:1], rounds=1, steps=1, env_kwargs={"terrain": "moon"})

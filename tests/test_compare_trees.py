"""benchmarks.compare_trees: paired rounds over source trees, argument errors."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import compare_trees  # noqa: E402


def test_two_workers_on_this_tree_report_paired_rounds():
    trees = [str(ROOT), str(ROOT) + "/"]          # this tree twice, under two spellings
    res = compare_trees.compare(trees, rounds=2, steps=1, seed=5)
    assert list(res) == trees
    for row in res.values():
        assert len(row["rounds"]) == 2
        assert all(w > 0 and c > 0 for w, c in row["rounds"])
    assert res[trees[0]]["ratio_wall"] == 1.0 and res[trees[0]]["ratio_cpu"] == 1.0
    assert res[trees[1]]["ratio_wall"] > 0


@pytest.mark.parametrize("argv, message", [([str(ROOT), "--rounds", "0"], "--rounds must be >= 1"),
                                           (["/nonexistent"], "is not a checkout"),
                                           ([str(ROOT), str(ROOT)], "each tree once")])
def test_bad_arguments_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        compare_trees.run(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err

import json
import shutil

import pytest

from train.stats import wilson
from train.pool import main, pool


def _results(path, successes, suite="flat", seed0=0, returns=None):
    path.mkdir(parents=True)
    returns = [60.0 + 20.0 * s for s in successes] if returns is None else returns
    eps = [{"seed": seed0 + i, "success": s, "return": r} for i, (s, r) in enumerate(zip(successes, returns))]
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


def test_paired_counts_discordant_seeds(tmp_path, capsys):
    from train.pool import outcomes
    from train.stats import paired

    # a wins seeds 0-7 and 9, b wins 0-5 and 8: discordant a-only {6, 7, 9}, b-only {8}
    a = _results(tmp_path / "a", [True] * 8 + [False, True])
    b = _results(tmp_path / "b", [True] * 6 + [False, False, True, False])
    r = paired(outcomes([a], "flat"), outcomes([b], "flat"))
    assert (r["episodes"], r["a_only"], r["b_only"]) == (10, 3, 1)
    assert r["diff"] == pytest.approx(0.2)
    assert r["mcnemar_p"] == pytest.approx(2 * (1 + 4) / 16)  # exact binomial, 4 discordant
    lo, hi = r["diff_ci95"]
    assert lo < 0.0 < hi  # 4 discordant pairs cannot separate them
    assert main(["--group", "a", a, "--group", "b", b, "--paired", "a", "b"]) == 0
    assert "a only 3, b only 1" in capsys.readouterr().out
    # identical outcomes: difference 0, p = 1
    same = paired(outcomes([a], "flat"), outcomes([a], "flat"))
    assert same["diff"] == 0.0 and same["mcnemar_p"] == 1.0


def test_paired_errors(tmp_path, capsys):
    a = _results(tmp_path / "a", [True, False])
    b = _results(tmp_path / "b", [True, True], seed0=5)
    assert main(["--group", "a", a, "--group", "b", b, "--paired", "a", "c"]) == 2
    assert "unknown group(s) c" in capsys.readouterr().err
    assert main(["--group", "a", a, "--group", "b", b, "--paired", "a", "b"]) == 2
    assert "share no seeds" in capsys.readouterr().err
    assert main(["--group", "a", a, a, "--group", "b", b, "--paired", "a", "b"]) == 2
    assert "appears twice" in capsys.readouterr().err


def test_paired_picks_a_policy_of_a_folder(tmp_path):
    from train.pool import outcomes

    d = tmp_path / "both"
    d.mkdir()
    eps = {"mpc": {"pushes": [{"seed": 0, "success": True}]}, "heuristic": {"pushes": [{"seed": 0, "success": False}]}}
    (d / "results.json").write_text(json.dumps({"episodes": eps}))
    assert outcomes([f"{d}:mpc"], "pushes") == {0: True}
    assert outcomes([f"{d}:heuristic"], "pushes") == {0: False}
    with pytest.raises(ValueError, match="appears twice"):
        outcomes([str(d)], "pushes")
    with pytest.raises(ValueError, match="no policy 'bc'"):
        outcomes([f"{d}:bc"], "pushes")


def test_wilson_matches_scipy():
    """The hand-written Wilson interval against scipy's (the oracle)."""
    from scipy.stats import binomtest

    for n in (1, 2, 3, 5, 10, 20, 50, 51, 384):
        for k in sorted({0, 1, 2, n // 3, n // 2, n - 2, n - 1, n} & set(range(n + 1))):
            ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
            assert wilson(k, n) == pytest.approx((ci.low, ci.high), rel=0, abs=1e-12), (k, n)
    assert wilson(0, 0) == (0.0, 1.0)


def test_mcnemar_p_is_the_exact_binomial_test():
    import math

    from train.stats import paired

    for a_only in range(8):
        for b_only in range(8):
            seeds = range(a_only + b_only + 3)  # 3 concordant seeds
            a = {s: s < a_only or s >= a_only + b_only for s in seeds}
            b = {s: not (s < a_only) for s in seeds}
            r = paired(a, b)
            assert (r["a_only"], r["b_only"]) == (a_only, b_only)
            m = a_only + b_only
            tail = sum(math.comb(m, k) for k in range(min(a_only, b_only) + 1)) / 2 ** m if m else 0.5
            assert r["mcnemar_p"] == pytest.approx(min(1.0, 2 * tail), rel=1e-12)


def test_paired_metric_is_the_mean_per_seed_difference(tmp_path, capsys):
    from scipy.stats import ttest_rel

    from train.pool import outcomes
    from train.stats import paired_metric

    # both always succeed (McNemar cannot tell them apart); a's return is higher on 4 of 5 seeds
    ra, rb = [80.0, 82.0, 79.0, 85.0, 81.0], [79.0, 80.0, 79.5, 81.0, 80.0]
    a = _results(tmp_path / "a", [True] * 5, returns=ra)
    b = _results(tmp_path / "b", [True] * 5, returns=rb)
    m = paired_metric(outcomes([a], "flat", "return"), outcomes([b], "flat", "return"))
    diffs = [x - y for x, y in zip(ra, rb)]
    assert m["episodes"] == 5 and m["a_higher"] == 4
    assert m["diff"] == pytest.approx(sum(diffs) / 5) and m["mean_a"] == pytest.approx(sum(ra) / 5)
    lo, hi = m["diff_ci95"]
    ci = ttest_rel(ra, rb).confidence_interval(0.95)           # scipy's paired t interval
    assert (lo, hi) == pytest.approx((ci.low, ci.high))
    assert main(["--group", "a", a, "--group", "b", b, "--paired", "a", "b", "--json", str(tmp_path / "p.json")]) == 0
    out = capsys.readouterr().out
    assert "paired a − b, return: 81.4 vs 79.9, difference +1.5" in out and "higher on 4 of 5 seeds" in out
    assert json.loads((tmp_path / "p.json").read_text())["paired"]["metrics"]["return"]["a_higher"] == 4
    assert main(["--group", "a", a, "--group", "b", b, "--paired", "a", "b", "--paired-metric", "nope"]) == 2
    assert "--paired-metric 'nope': not an episode key" in capsys.readouterr().err
    with pytest.raises(ValueError, match="fewer than two"):
        paired_metric({0: 1.0}, {0: 2.0})


def test_fall_overlap_counts_seeds_by_groups_falling(tmp_path, capsys):
    from train.pool import fall_overlap

    # 4 shared seeds (a has a fifth): seed 0 no fall, 1 falls in a only, 2 in a and b, 3 in all three
    a = _results(tmp_path / "a", [True, False, False, False, True])
    b = _results(tmp_path / "b", [True, True, False, False])
    c = _results(tmp_path / "c", [True, True, True, False])
    ov = fall_overlap({"a": [a], "b": [b], "c": [c]}, "flat")
    assert ov["seeds"] == 4 and ov["falls"] == {"a": 3, "b": 2, "c": 1}
    assert ov["observed"] == [1, 1, 1, 1] and ov["only"] == {"a": 1, "b": 0, "c": 0}
    # independent falls at rates 3/4, 1/2, 1/4: the Poisson-binomial counts, summing to the seeds
    p0 = 0.25 * 0.5 * 0.75
    p3 = 0.75 * 0.5 * 0.25
    assert ov["independent"][0] == pytest.approx(4 * p0) and ov["independent"][3] == pytest.approx(4 * p3)
    assert sum(ov["independent"]) == pytest.approx(4.0)
    assert main(["--group", "a", a, "--group", "b", b, "--group", "c", c, "--overlap"]) == 0
    assert "| 3 | 1 | 0.4 |" in capsys.readouterr().out
    with pytest.raises(ValueError, match="at least two groups"):
        fall_overlap({"a": [a]}, "flat")
    assert main(["--group", "a", a, "--overlap"]) == 2
    assert "at least two groups" in capsys.readouterr().err
    # a results file of another name (results/cells/NAME.json) reads like its folder
    cell = tmp_path / "cell.json"
    shutil.copy(tmp_path / "c" / "results.json", cell)
    assert fall_overlap({"a": [a], "c": [f"{cell}:bc"]}, "flat")["falls"] == {"a": 3, "c": 1}
    assert main(["--group", "m", str(tmp_path / "none.json")]) == 2
    assert "no file" in capsys.readouterr().err

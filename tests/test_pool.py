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


def test_paired_counts_discordant_seeds(tmp_path, capsys):
    from train.pool import outcomes, paired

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

    from train.pool import paired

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

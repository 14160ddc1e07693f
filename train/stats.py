"""Statistics of the evaluations, in one place: the Wilson interval of a success rate and the
paired comparisons of two policies on the same seeds (success: Agresti–Min interval and exact
McNemar test; a per-episode number: Student-t interval of the mean difference)."""

from __future__ import annotations

import math
import warnings

from scipy.stats import binomtest, ttest_rel

__all__ = ["paired", "paired_metric", "wilson"]


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of ``k`` successes in ``n`` trials (scipy's
    ``binomtest(...).proportion_ci(method="wilson")``); ``(0, 1)`` when ``n`` is 0."""
    if n == 0:
        return (0.0, 1.0)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def paired(a: dict[int, bool], b: dict[int, bool]) -> dict:
    """Paired comparison of two ``{seed: success}`` maps on their shared seeds.

    :returns: ``{"episodes", "a_only", "b_only", "diff", "diff_ci95", "mcnemar_p"}``:
        ``a_only`` = seeds that ``a`` survived and ``b`` did not; ``diff`` = success rate of
        ``a`` minus ``b``; its interval is Agresti–Min's (0.5 added to every cell of the
        2×2 table); ``mcnemar_p`` is the exact two-sided McNemar p-value.
    :raises ValueError: no shared seeds.
    """
    seeds = sorted(set(a) & set(b))
    n = len(seeds)
    if n == 0:
        raise ValueError("--paired: the two groups share no seeds")
    a_only = sum(a[s] and not b[s] for s in seeds)
    b_only = sum(b[s] and not a[s] for s in seeds)
    n_adj, d_adj = n + 2, (a_only - b_only) / (n + 2)
    se = math.sqrt(max((a_only + b_only + 1) - (a_only - b_only) ** 2 / n_adj, 0.0)) / n_adj
    m = a_only + b_only  # exact McNemar: the discordant pairs are Binomial(m, 1/2) under H0
    p_value = float(binomtest(a_only, m, 0.5).pvalue) if m else 1.0
    return {"episodes": n, "a_only": a_only, "b_only": b_only, "diff": (a_only - b_only) / n,
            "diff_ci95": [max(d_adj - 1.96 * se, -1.0), min(d_adj + 1.96 * se, 1.0)],
            "mcnemar_p": min(1.0, p_value)}


def paired_metric(a: dict[int, float], b: dict[int, float]) -> dict:
    """Paired difference of a per-episode number (``a − b`` seed by seed) on the shared seeds:
    where success saturates (both near 1.0), the return or the tracking error still tells
    policies apart, and pairing removes the scenario-to-scenario spread.

    :returns: ``{"episodes", "mean_a", "mean_b", "diff", "diff_ci95", "a_higher"}``: the mean
        difference with its 95 % Student-t interval, and the seeds on which ``a`` is higher.
    :raises ValueError: fewer than two shared seeds.
    """
    seeds = sorted(set(a) & set(b))
    n = len(seeds)
    if n < 2:
        raise ValueError("--paired: the two groups share fewer than two seeds")
    va, vb = [a[s] for s in seeds], [b[s] for s in seeds]
    with warnings.catch_warnings():   # equal differences on every seed: scipy warns, the interval is exact
        warnings.simplefilter("ignore", RuntimeWarning)
        ci = ttest_rel(va, vb).confidence_interval(0.95)
    return {"episodes": n, "mean_a": sum(va) / n, "mean_b": sum(vb) / n, "diff": (sum(va) - sum(vb)) / n,
            "diff_ci95": [float(ci.low), float(ci.high)], "a_higher": sum(x > y for x, y in zip(va, vb))}

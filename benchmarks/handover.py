"""Which decision decides a fall: hand an episode over from one policy to another.

``python -m benchmarks.handover --policy mpc --other zero --suite pushes-hard --episodes 120 --seed 95000``

Both policies run every seed. On each seed where ``--policy`` falls and ``--other`` walks,
the episode is replayed with ``--policy`` choosing decisions ``0 … k−1`` and ``--other`` from
decision ``k`` on, for ``k`` from the decision before the fall backwards (at most
``--max-back`` decisions). The first ``k`` whose episode walks is the **handover**: the
latest decision from which the other policy still saves the episode. The decisions of the
policy before ``k`` did no lasting harm; its decision ``k`` (or the state it leaves at ``k``)
is where the episode was lost. Episodes are deterministic in their seed, so a replay repeats
the policy's episode exactly up to the handover.

Per seed it records ``fall_t`` and ``fall_decision``, the last push before the fall
(``push_t``, ``push`` in N·s, ``push_decision``: the decision whose step the push hits), the
``handover`` and ``handover_vs_push`` (``handover − push_decision``: 0 the push's own step,
whose footholds were chosen before the push; > 0 a decision after it; < 0 an earlier one),
and the summary counts the seeds by where the handover lies: ``after the push``, ``the
push's step``, ``before the push`` (the state before the push was already fragile), ``no
push`` and ``not found`` (no handover within ``--max-back``).

``--json PATH`` writes the per-seed rows and the summary. Episodes run in ``--num-workers``
processes (:func:`train.evaluate.run_episodes`), so the falls are those of ``solostep
evaluate`` on the same seeds.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from train import evaluate       # the module, so that its run_episodes can be replaced in tests
from train.checks import check_number
from train.suites import parse_env_kwargs, suite_kwargs

from .common import bench_parser, write_json

__all__ = ["HANDOVER_CLASSES", "Handover", "classify", "handover_episode", "main", "summarize"]

#: Where a handover lies against the last push before the fall, in the summary's order.
HANDOVER_CLASSES = ("after the push", "the push's step", "before the push", "no push", "not found")


class Handover:
    """``first`` for decisions ``0 … k−1`` of an episode, ``then`` from decision ``k`` on
    (SB3-style ``predict``; :meth:`start` at each reset).

    :param first: policy of the first ``k`` decisions.
    :param then: policy of the rest.
    :param k: the first decision of ``then`` (``>= 0``).
    """

    def __init__(self, first, then, k: int):
        self.first, self.then, self.k = first, then, int(k)
        self.decisions = 0

    def start(self) -> None:
        self.decisions = 0

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        policy = self.first if self.decisions < self.k else self.then
        self.decisions += 1
        return policy.predict(obs, state, episode_start, deterministic)


def _play(env, policy, seed: int) -> dict:
    """One episode: whether it walks, its decision times and the pushes applied."""
    obs, info = env.reset(seed=int(seed))
    if isinstance(policy, Handover):
        policy.start()
    times = []
    while True:
        times.append(float(info["t"]))
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            return {"success": not term, "decision_t": times, "t": float(info["t"]),
                    "pushes": [tuple(map(float, p)) for p in env.unwrapped.scenario.pushes]}


def classify(handover: int | None, push_decision: int | None) -> str:
    """The :data:`HANDOVER_CLASSES` entry of a handover against the push's decision."""
    if push_decision is None:
        return "no push"
    if handover is None:
        return "not found"
    if handover > push_decision:
        return "after the push"
    return "the push's step" if handover == push_decision else "before the push"


def handover_episode(env, policy, seed: int, other: str = "zero", max_back: int = 12) -> dict:
    """:func:`train.evaluate.run_episodes`' episode: ``policy``'s episode, and where it falls
    and ``other`` walks, the handover search of the module docstring."""
    row = {"seed": int(seed), "mpc_failures": 0}
    mine = _play(env, policy, seed)
    row.update(success=mine["success"], other_success=None)
    if mine["success"]:
        return row
    alt = evaluate.policy_on(other, env, seed)
    row["other_success"] = _play(env, alt, seed)["success"]
    if not row["other_success"]:
        return row
    n = len(mine["decision_t"])                         # the fall comes in the step of decision n − 1
    fall_t, times = mine["t"], np.asarray(mine["decision_t"])
    before = [p for p in mine["pushes"] if p[0] <= fall_t]
    push = before[-1] if before else None
    # on the tick grid (rounded): a push at a decision's time hits the step that decision starts
    push_decision = None if push is None else int(np.searchsorted(np.round(times, 6), round(push[0], 6), side="right") - 1)
    handover = None
    for k in range(n - 1, max(-1, n - 1 - int(max_back)), -1):
        if _play(env, Handover(policy, evaluate.policy_on(other, env, seed), k), seed)["success"]:
            handover = k
            break
    row.update(fall_t=fall_t, fall_decision=n - 1, push_t=None if push is None else push[0],
               push=None if push is None else float(np.hypot(push[1], push[2])), push_decision=push_decision,
               handover=handover,
               handover_vs_push=None if handover is None or push_decision is None else handover - push_decision,
               where=classify(handover, push_decision))
    return row


def summarize(rows: list[dict]) -> dict:
    """Counts of the seeds: ``episodes``, falls of the policy, of those the ones ``other``
    walks, and those by :data:`HANDOVER_CLASSES`."""
    lost = [r for r in rows if not r["success"] and r["other_success"]]
    return {"episodes": len(rows), "falls": sum(not r["success"] for r in rows), "other_walks": len(lost),
            "where": {c: sum(r["where"] == c for r in lost) for c in HANDOVER_CLASSES}}


def _fmt(x: float | None) -> str | None:
    return None if x is None else f"{x:.2f}"


def main(argv: list[str] | None = None) -> dict:
    """Command-line entry point (see the module docstring)."""
    parser = bench_parser(__doc__)
    parser.add_argument("--policy", default="mpc", choices=evaluate.PLANNER_POLICIES)
    parser.add_argument("--other", default="zero", choices=evaluate.PLANNER_POLICIES,
                        help="the policy that takes over (default zero: the heuristic footholds)")
    parser.add_argument("--suite", default="pushes-hard")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0, help="first seed (episode j uses seed + j)")
    parser.add_argument("--env-kwargs", default=None, help="JSON object of env kwargs over the suite's")
    parser.add_argument("--max-back", type=int, default=12, help="decisions searched back from the fall")
    parser.add_argument("--num-workers", type=int, default=2)
    args = parser.parse_args(argv)
    try:
        check_number("--episodes", args.episodes, 1)
        check_number("--max-back", args.max_back, 1)
        check_number("--num-workers", args.num_workers, 1)
        env_kwargs = suite_kwargs(args.suite, parse_env_kwargs(args.env_kwargs))
    except ValueError as exc:
        parser.exit(2, f"handover: error: {exc}\n")
    spec = {"name": args.policy, "env_kwargs": env_kwargs, "seed": args.seed}
    seeds = list(range(args.seed, args.seed + args.episodes))
    episode = partial(handover_episode, other=args.other, max_back=args.max_back)
    rows = evaluate.run_episodes(spec, seeds, num_workers=args.num_workers, episode=episode,
                                 desc=f"handover {args.policy}→{args.other}/{args.suite}")
    summary = summarize(rows)
    print(f"{args.policy} on {args.suite}, seeds {seeds[0]}–{seeds[-1]}: {summary['falls']} falls, "
          f"{summary['other_walks']} of them walked by {args.other}")
    print("| where the handover lies | seeds |\n|---|---|")
    for c, n in summary["where"].items():
        print(f"| {c} | {n} |")
    lost = [r for r in rows if not r["success"] and r["other_success"]]
    if lost:
        print("\n| seed | fall t | push t | push N·s | push decision | handover | vs push |\n|---|---|---|---|---|---|---|")
        for r in lost:
            cells = [r["seed"], f"{r['fall_t']:.2f}", _fmt(r["push_t"]), _fmt(r["push"]), r["push_decision"],
                     r["handover"], r["handover_vs_push"]]
            print("| " + " | ".join("-" if c is None else str(c) for c in cells) + " |")
    result = {"policy": args.policy, "other": args.other, "suite": args.suite, "seeds": seeds,
              "max_back": args.max_back, "summary": summary, "per_seed": rows}
    return write_json(result, args.json)


if __name__ == "__main__":
    main()

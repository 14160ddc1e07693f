"""Why policies fall in ``Solo12Footstep-v0``: run a policy over seeded episodes and record
every fall, then print a table by cause.

``python -m benchmarks.fall_analysis --policy mpc --suite flat --episodes 100 --seed 0``

For every fall it records:

| field | meaning |
|-------|---------|
| ``t`` | simulated time of the fall (s) |
| ``cause`` | :func:`envs.termination.fall_cause`: ``height``, ``roll``, ``pitch`` or ``contact:<link>`` |
| ``phase`` | gait phase of the last decision, in [0, 1) of the period (from the observation) |
| ``since_push`` | seconds since the last push before the fall (``None``: no push yet) |
| ``push`` | magnitude (N·s) of that push |
| ``vs_nominal`` | largest distance (m) of a chosen foothold of the last two decisions from the nominal (the heuristic foothold, what ``solostep walk --planner heuristic`` chooses) |
| ``vs_command`` | the same against the open-loop command footholds (``env.command_footholds()``) |
| ``clipped`` | action entries clipped in the episode |
| ``expert`` | for planner policies: failed expert solves in the episode and the last status |
| ``force_mpc_failures`` | fallbacks of the env controller's force MPC in the episode |
| ``saturation`` | fraction of joint-ticks at the torque limit over the last two decisions |
| ``command`` | the command in effect at the fall |
| ``min_clearance`` | on a terrain: the smallest distance (m) of a chosen landing of the last two decisions from its stone's edge (NaN: one in a pit) |
| ``gap_width`` | on a terrain: the width (m) of the pit beside that landing (or under it), :meth:`envs.terrain.Terrain.gap_width` |
| ``scan_saw_pit`` | on a terrain: whether the foot's height scan in the observation had a pit point within ``SCAN_NEAR`` (3 cm) of that landing |

On a terrain every episode also counts its landings (the chosen footholds of the settable
feet): how many lie in a pit and how many within ``NEAR_EDGE`` (2 cm) of an edge (the MPC
expert keeps 4 cm, its region margin); the summary prints these shares over all episodes.

``--json PATH`` writes every fall and the summary. Episodes run in ``--num-workers``
processes (:func:`train.evaluate.run_episodes`), so the figures are those of
``solostep evaluate`` on the same seeds.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from envs.footstep.observation import scan_points
from envs.footstep_env import OBS_LAYOUT
from envs.kinematics import yaw_from_quat
from train import evaluate       # the module, so that its run_episodes can be replaced in tests
from train.checks import check_number
from train.suites import parse_env_kwargs, suite_kwargs

from .common import bench_parser, write_json

__all__ = ["NEAR_EDGE", "fall_episode", "main", "summarize"]

#: A landing this close (m) to its stone's edge counts as near the edge.
NEAR_EDGE = 0.02
#: Scan points this close (m) to a landing count as showing its surroundings (the nearest
#: points of the 4 cm scan grid lie within 2.8 cm of any point inside it).
SCAN_NEAR = 0.03


def _push_before(pushes, t: float):
    before = [p for p in pushes if p[0] <= t + 1e-9]
    if not before:
        return None, None
    tp, ix, iy = before[-1]
    return float(t - tp), float(math.hypot(ix, iy))


def fall_episode(env, policy, seed: int) -> dict:
    """One episode of ``policy``; returns ``{"seed", "success", "mpc_failures", "fall"}`` where
    ``fall`` is ``None`` or the record of the module docstring."""
    u = env.unwrapped
    obs, info = env.reset(seed=int(seed))
    scenario = info["scenario"]
    before_fail = getattr(policy, "failures", 0)
    recent = []          # (phase, vs_nominal, vs_command, saturation, worst landing) of the last decisions
    total_clipped = 0
    terrain = None if u.terrain.is_flat else u.terrain
    landings = {"n": 0, "pit": 0, "near_edge": 0}
    while True:
        nominal, command_holds = u.nominal_footholds(), u.command_footholds()
        settable = u.settable_feet()
        sin, cos = obs[OBS_LAYOUT["phase"]]
        phase = (math.atan2(sin, cos) / (2 * math.pi)) % 1.0
        action, _ = policy.predict(obs, deterministic=True)
        chosen = u.action_to_footholds(action)
        vs_nom = float(np.max(np.linalg.norm((chosen - nominal)[settable], axis=1), initial=0.0))
        vs_cmd = float(np.max(np.linalg.norm((chosen - command_holds)[settable], axis=1), initial=0.0))
        clearance = terrain.edge_clearance(chosen[settable]) if terrain is not None else np.zeros(0)
        landings["n"] += len(clearance)
        landings["pit"] += int(np.isnan(clearance).sum())
        landings["near_edge"] += int((clearance < NEAR_EDGE).sum())   # NaN compares False
        worst = _worst_landing(obs, u, chosen, settable, clearance) if terrain is not None else None
        obs, _, term, trunc, info = env.step(action)
        total_clipped = int(info["action_clipped_total"])
        recent = (recent + [(phase, vs_nom, vs_cmd, info["torque_saturation"], worst)])[-2:]
        if term or trunc:
            break
    failures = getattr(policy, "failures", 0) - before_fail
    out = {"seed": int(seed), "success": not term, "mpc_failures": 0, "fall": None,
           "landings": landings if terrain is not None else None}
    if term:
        record = getattr(policy, "last_record", None) or {}
        since, mag = _push_before(scenario["pushes"], info["t"])
        out["fall"] = {
            "seed": int(seed), "t": float(info["t"]), "cause": info["fall_cause"] or "unknown",
            "phase": round(recent[-1][0], 3), "since_push": since, "push": mag,
            "vs_nominal": max(r[1] for r in recent), "vs_command": max(r[2] for r in recent),
            "clipped": total_clipped,
            "expert": {"failures": int(failures), "status": record.get("status"),
                       "fallback": record.get("fallback")} if record else None,
            "force_mpc_failures": int(u.controller.stats.mpc_failures),
            "saturation": float(np.mean([r[3] for r in recent])),
            "command": [round(float(c), 3) for c in info["command_in_effect"]],
        }
        if terrain is not None:
            landed = [r[4] for r in recent if r[4] is not None]
            # the landing in a pit (clearance NaN) first, else the one closest to an edge
            worst = min(landed, key=lambda w: -1.0 if math.isnan(w["clearance"]) else w["clearance"], default=None)
            out["fall"]["min_clearance"] = None if worst is None else worst["clearance"]
            out["fall"]["gap_width"] = None if worst is None else float(terrain.gap_width(worst["xy"][None])[0])
            out["fall"]["scan_saw_pit"] = None if worst is None else worst["scan_saw_pit"]
    return out


def _worst_landing(obs, env, chosen, settable, clearance) -> dict | None:
    """The settable foot's landing in a pit, else the one closest to an edge (``xy``, its
    clearance), and whether the foot's scan (in ``obs``) showed a pit point near it."""
    if not settable.any():
        return None
    feet = np.flatnonzero(settable)
    k = int(np.argmin(np.where(np.isnan(clearance), -1.0, clearance)))
    foot, xy = int(feet[k]), chosen[feet[k]]
    points = scan_points(env.nominal_footholds(), yaw_from_quat(env.sim.state().base_quat))[foot]
    pit = obs[OBS_LAYOUT["height_scan"]].reshape(4, -1)[foot] < -0.5
    near = np.linalg.norm(points - xy, axis=1) < SCAN_NEAR
    return {"clearance": float(clearance[k]), "xy": xy, "scan_saw_pit": bool(np.any(pit & near))}


def summarize(falls: list[dict]) -> list[dict]:
    """One row per cause: count, mean time, share after a push, mean saturation and offsets."""
    groups = defaultdict(list)
    for f in falls:
        groups[f["cause"]].append(f)
    rows = []
    for cause, fs in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        pushed = [f for f in fs if f["since_push"] is not None and f["since_push"] < 1.0]
        rows.append({"cause": cause, "falls": len(fs), "mean_t": float(np.mean([f["t"] for f in fs])),
                     "within_1s_of_push": len(pushed), "saturation": float(np.mean([f["saturation"] for f in fs])),
                     "vs_nominal": float(np.mean([f["vs_nominal"] for f in fs])),
                     "vs_command": float(np.mean([f["vs_command"] for f in fs])),
                     "clipped": float(np.mean([f["clipped"] for f in fs]))})
    return rows


def _table(rows: list[dict], columns: list[str]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3f}"
        return "-" if v is None else str(v)
    head = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n"
    return head + "\n".join("| " + " | ".join(fmt(r.get(c)) for c in columns) + " |" for r in rows)


def main(argv: list[str] | None = None) -> dict:
    """Command-line entry point (see the module docstring)."""
    parser = bench_parser(__doc__)
    parser.add_argument("--policy", default="mpc", choices=evaluate.POLICIES)
    parser.add_argument("--checkpoint", default=None, help="for learned policies")
    parser.add_argument("--suite", default="flat")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0, help="first seed (episode j uses seed + j)")
    parser.add_argument("--env-kwargs", default=None, help="JSON object of env kwargs over the suite's")
    parser.add_argument("--num-workers", type=int, default=2)
    args = parser.parse_args(argv)
    try:
        check_number("--episodes", args.episodes, 1)
        env_kwargs = suite_kwargs(args.suite, parse_env_kwargs(args.env_kwargs))
    except ValueError as exc:
        parser.exit(2, f"fall_analysis: error: {exc}\n")
    spec = {"name": args.policy, "env_kwargs": env_kwargs, "checkpoint": args.checkpoint, "seed": args.seed}
    seeds = list(range(args.seed, args.seed + args.episodes))
    eps = evaluate.run_episodes(spec, seeds, num_workers=args.num_workers, desc=f"falls {args.policy}/{args.suite}",
                       episode=fall_episode)
    falls = [e["fall"] for e in eps if e["fall"] is not None]
    rows = summarize(falls)
    n = len(eps)
    print(f"{args.policy} on {args.suite}: {n - len(falls)}/{n} episodes without a fall "
          f"(seeds {seeds[0]}–{seeds[-1]})")
    landings = None
    if eps and eps[0].get("landings") is not None:
        landings = {k: int(sum(e["landings"][k] for e in eps)) for k in ("n", "pit", "near_edge")}
        total = max(landings["n"], 1)
        print(f"landings: {landings['n']}, in a pit {landings['pit'] / total:.3f}, within {NEAR_EDGE * 100:g} cm "
              f"of an edge {landings['near_edge'] / total:.3f}")
    if falls:
        print(_table(rows, ["cause", "falls", "mean_t", "within_1s_of_push", "saturation", "vs_nominal",
                            "vs_command", "clipped"]))
        print()
        print(_table(falls, ["seed", "t", "cause", "phase", "since_push", "push", "vs_nominal", "vs_command",
                             "clipped", "force_mpc_failures", "saturation", "command"]
                     + (["min_clearance", "gap_width", "scan_saw_pit"] if landings is not None else [])))
    result = {"policy": args.policy, "suite": args.suite, "seeds": seeds, "episodes": n,
              "falls": falls, "by_cause": rows, "landings": landings}
    return write_json(result, args.json)


if __name__ == "__main__":
    main()

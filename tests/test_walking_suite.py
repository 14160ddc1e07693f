"""benchmarks.walking_suite: the heuristic planner's force cost of ``--force-cost``."""

from dataclasses import replace
from types import SimpleNamespace

import envs.walking
from benchmarks import walking_suite


def test_force_cost_picks_the_heuristic_planners_force_mpc(monkeypatch):
    """``shared`` runs the footstep MPC's cost with the footholds fixed (the env's choice);
    ``plain`` the force MPC's own weights (run_walk's default config)."""
    seen = []
    monkeypatch.setattr(envs.walking, "run_walk", lambda **job: seen.append(job) or SimpleNamespace(summary={}))
    walking_suite._walk({"planner": "heuristic", "force_cost": "shared"})
    walking_suite._walk({"planner": "heuristic", "force_cost": "plain"})
    cfg = seen[0]["config"]
    assert cfg.force_params is None
    assert cfg.force_mpc_params == replace(cfg.mpc_params, optimize_footsteps=False)
    assert "config" not in seen[1] and "force_cost" not in seen[1]


def test_the_default_is_the_shared_cost():
    parser = walking_suite.build_parser()
    assert parser.parse_args(["push-grid"]).force_cost == "shared"
    assert parser.parse_args(["push-grid", "--force-cost", "plain"]).force_cost == "plain"

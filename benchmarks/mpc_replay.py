"""Record the MPC problems of a closed-loop walk, and replay them through a fresh planner.

Replaying makes MPC timings comparable across changes: the same sequence of problems,
the same warm starts, no simulator in the loop.
"""

from __future__ import annotations

import inspect
from dataclasses import replace

import numpy as np

from envs.walking import run_walk
from mpc.footstep_mpc import FootstepMPC


def record_problems(planner: str = "heuristic", command=(0.3, 0.0, 0.0), duration: float = 3.0) -> tuple:
    """Run a walk and return ``(params, [solve kwargs, ...])`` of every MPC call (the arrays
    copied; ``regions`` only where given)."""
    calls = []
    original = FootstepMPC.solve
    signature = inspect.signature(original)

    def recording(self, *args, **kwargs):
        bound = signature.bind(self, *args, **kwargs)
        bound.apply_defaults()
        call = {name: value if value is None or name == "max_iterations" else
                list(value) if name == "regions" else np.array(value)
                for name, value in bound.arguments.items() if name != "self"}
        if call["regions"] is None:
            del call["regions"]
        calls.append(call)
        recording.params = self.params
        return original(self, *args, **kwargs)

    FootstepMPC.solve = recording
    try:
        run_walk(planner=planner, command=command, duration=duration)
    finally:
        FootstepMPC.solve = original
    return recording.params, calls


def replay(params, calls, skip: int = 32, **param_changes) -> dict:
    """Solve the recorded problems in order; medians over the calls after ``skip``."""
    mpc = FootstepMPC(replace(params, **param_changes) if param_changes else params)
    wall, osqp_t, iters, flagged = [], [], [], []
    for j, kwargs in enumerate(calls):
        plan = mpc.solve(**kwargs)
        if j >= skip:
            wall.append(plan.wall_time)
            osqp_t.append(plan.osqp_time)
            iters.append(plan.osqp_iterations)
            flagged.append(plan.region_flagged)
    wall, osqp_t = np.array(wall), np.array(osqp_t)
    out = {"wall_ms": float(np.median(wall) * 1e3), "osqp_ms": float(np.median(osqp_t) * 1e3),
           "ratio": float(np.median(wall / osqp_t)), "osqp_iterations": float(np.median(iters)),
           "failures": mpc.stats["failures"], "n": len(wall)}
    if any(kw.get("regions") is not None for kw in calls):
        out["region_flagged_fraction"] = float(np.mean(flagged))     # slack above 1 mm
    return out

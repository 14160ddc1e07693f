"""Policies of the footstep env: the MPC expert, the heuristic, baselines, residual
actions and imitation (behaviour cloning, DAgger). All offer SB3's ``predict``."""

from .bc import BCConfig, BCPolicy, DAggerConfig, dagger
from .policies import (HeuristicPolicy, HeuristicSnapPolicy, MPCExpert, NominalPolicy, PlannerPolicy, RandomPolicy,
                       ScanSnapPolicy, ZeroPolicy)
from .residual import ResidualWrapper

__all__ = ["BCConfig", "BCPolicy", "DAggerConfig", "HeuristicPolicy", "HeuristicSnapPolicy", "MPCExpert",
           "NominalPolicy", "PlannerPolicy", "RandomPolicy", "ResidualWrapper", "ScanSnapPolicy", "ZeroPolicy", "dagger"]

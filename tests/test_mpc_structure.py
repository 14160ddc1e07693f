"""Structure of mpc/, the planner policies and benchmarks/: imports at module level, logging
instead of print, one definition of the constant-twist arc, no checked/unchecked twins."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.helpers import function_imports_and_prints

ROOT = Path(__file__).resolve().parents[1]

#: What may be imported inside a function: the learning, cluster, plotting, progress-bar
#: and oracle stacks (heavy, and not every user of the MPC has them loaded).
LAZY_IMPORTS = ("ray", "torch", "stable_baselines3", "minari", "matplotlib", "crocoddyl", "tqdm", "rich")
#: (file, function, module) imports that must stay inside their function: the worker of
#: compare_trees imports the compared tree's envs after changing sys.path, and runs this file
#: as a script inside that tree, where this tree's benchmarks and train are not importable.
LAZY_BY_DESIGN = {("benchmarks/compare_trees.py", "_worker", "envs"),
                  ("benchmarks/compare_trees.py", "run", "benchmarks.common"),
                  ("benchmarks/compare_trees.py", "run", "train.suites")}
AGENT_FILES = ("agents/__init__.py", "agents/planning.py", "agents/policies.py", "agents/residual.py",
               "agents/scan.py")


def _sources(*patterns: str) -> list[Path]:
    return sorted(path for pattern in patterns for path in ROOT.glob(pattern))


@pytest.mark.parametrize("group", ["mpc/*.py", "agents", "benchmarks/*.py"])
def test_imports_at_module_level(group):
    files = _sources(*AGENT_FILES) if group == "agents" else _sources(group)
    assert files
    bad = []
    for path in files:
        rel = str(path.relative_to(ROOT))
        imports, _ = function_imports_and_prints(path)
        bad += [f"{rel}:{line}: {module} in {func}" for func, module, line in imports
                if module.split(".")[0] not in LAZY_IMPORTS and (rel, func, module) not in LAZY_BY_DESIGN]
    assert not bad, bad


def test_lazy_imports_by_design_exist():
    """The exceptions above name imports that are there (a stale entry would hide nothing)."""
    found = set()
    for rel in {rel for rel, _, _ in LAZY_BY_DESIGN}:
        imports, _ = function_imports_and_prints(ROOT / rel)
        found |= {(rel, func, module) for func, module, _ in imports}
    assert LAZY_BY_DESIGN <= found


def test_mpc_and_policies_log_without_print():
    bad = [f"{path.relative_to(ROOT)}:{line}" for path in _sources("mpc/*.py", *AGENT_FILES)
           for line in function_imports_and_prints(path)[1]]
    assert not bad, bad


def test_one_constant_twist_arc_and_no_unchecked_twins():
    """The arc ``t·sin(h)/h·R(yaw0 + h)·v`` is written once, in mpc/_native.c; Python reaches it
    through :func:`mpc.references.arc_displacement`. No ``*_unchecked`` function is left."""
    c_source = (ROOT / "mpc" / "_native.c").read_text(encoding="utf-8")
    assert c_source.count("static void arc(") == 1 and c_source.count("sin(half) / half") == 1
    python = [path for package in ("mpc", "envs", "agents", "train", "benchmarks")
              for path in (ROOT / package).rglob("*.py")]
    holders = [str(path.relative_to(ROOT)) for path in python if "np.sinc(" in path.read_text(encoding="utf-8")]
    assert holders == [], holders
    twins = [f"{path.relative_to(ROOT)}: {node.name}" for path in python
             for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
             if isinstance(node, ast.FunctionDef) and node.name.endswith("_unchecked")]
    assert twins == [], twins

"""Where a result came from: the code, the installed packages and the host.

Datasets (:mod:`train.collect`), ``results.json`` (:mod:`train.evaluate`), training runs'
``config.json`` and the terrain curve's cells (:mod:`benchmarks.terrain_curve`) record
:func:`provenance`, so that two results can be compared knowing whether the code or the
machine differed. The host matters: numpy's BLAS and torch choose their kernels by the CPU's
instruction set, and a last-bit rounding difference can change an episode (README, "Run on a
cluster"). The record holds no time stamp, so that the same code on the same machine writes
the same record (results of ``--backend local`` and ``ray`` compare equal).
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

__all__ = ["REQUIREMENT_NAMES", "RUN_REQUIREMENT_NAMES", "code_permalink", "git", "host", "package_version",
           "provenance", "requirements"]

#: packages needed to rebuild the env and rerun the expert (a dataset's requirements)
REQUIREMENT_NAMES = ("solostep", "numpy", "scipy", "pybullet", "example-robot-data", "pin", "osqp",
                     "gymnasium", "minari")
#: ... and those of the learned policies and the Ray backend (a run's or an evaluation's)
RUN_REQUIREMENT_NAMES = REQUIREMENT_NAMES + ("torch", "stable-baselines3", "ray")
_ROOT = Path(__file__).resolve().parents[1]


def git(*argv: str) -> str | None:
    """``git -C <this checkout> *argv``'s stripped output; ``None`` when git fails or is absent."""
    try:
        out = subprocess.run(["git", "-C", str(_ROOT), *argv], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@functools.lru_cache(maxsize=None)
def package_version() -> str:
    """The installed ``solostep`` version (``"unknown"`` when it is not installed)."""
    try:
        return version("solostep")
    except PackageNotFoundError:
        return "unknown"


#: committed evaluation results, which ``evaluate --out`` rewrites: changes there are not code changes
_NOT_CODE = (":(exclude)results", ":(exclude)baselines/*/results.json")


@functools.lru_cache(maxsize=None)
def code_permalink() -> str:
    """The code that runs: ``<repo URL>/tree/<commit>`` or ``solostep==<version> git <commit>``
    (``+ uncommitted changes`` when the checkout's tracked code differs from it, the committed
    results under ``results/`` and ``baselines/*/results.json`` aside); ``solostep==<version>``
    outside a git checkout."""
    plain = f"solostep=={package_version()}"
    top = git("rev-parse", "--show-toplevel")
    sha = git("rev-parse", "HEAD")
    if not top or not sha or Path(top).resolve() != _ROOT:
        return plain
    url = (git("remote", "get-url", "origin") or "").removesuffix(".git")
    if url.startswith("git@github.com:"):
        url = "https://github.com/" + url[len("git@github.com:"):]
    link = f"{url}/tree/{sha}" if url.startswith("https://") else f"{plain} git {sha}"
    changed = git("status", "--porcelain", "--untracked-files=no", "--", ".", *_NOT_CODE)
    return link + (" + uncommitted changes" if changed else "")


def requirements(names: tuple[str, ...] = REQUIREMENT_NAMES) -> list[str]:
    """``name==version`` of the installed packages among ``names`` (absent ones left out)."""
    out = []
    for name in names:
        try:
            out.append(f"{name}=={version(name)}")
        except PackageNotFoundError:
            pass
    return out


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@functools.lru_cache(maxsize=None)
def host() -> dict:
    """The machine that writes the record: ``cpu`` (model name), ``machine`` (architecture),
    ``cpu_count``, ``torch_cpu_capability`` (the instruction set torch's kernels use, e.g.
    ``AVX512``; ``None`` without torch) and ``python``. With ``--backend ray`` the episodes
    may run on other nodes: it is the driver's machine, and the cluster should be of one CPU
    type where results must match."""
    try:
        import torch   # heavy: only when a record is written

        capability = torch.backends.cpu.get_cpu_capability()
    except ImportError:  # pragma: no cover - torch is a dependency
        capability = None
    return {"cpu": _cpu_model(), "machine": platform.machine(), "cpu_count": os.cpu_count(),
            "torch_cpu_capability": capability, "python": platform.python_version()}


def provenance() -> dict:
    """``{"code": code_permalink(), "requirements": [...], "host": host()}`` of this process
    (:data:`RUN_REQUIREMENT_NAMES`)."""
    return {"code": code_permalink(), "requirements": requirements(RUN_REQUIREMENT_NAMES), "host": dict(host())}

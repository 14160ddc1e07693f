"""Helpers shared by the test modules (tests import this module, never each other)."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace

#: The repository's root folder.
ROOT = Path(__file__).resolve().parents[1]
#: Env kwargs of half-second episodes, for CLI runs that only need to finish.
TINY = '{"episode_seconds": 0.5}'


def load_dataset(root, dataset_id):
    """``minari.load_dataset`` from the datasets folder ``root``."""
    import minari

    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        return minari.load_dataset(dataset_id)
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH")
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def start_until_first_episode(cmd: list, env: dict, wait_s: float, **popen) -> subprocess.Popen:
    """Start a ``collect`` command line without ``--quiet`` (``env`` added to the environment;
    ``popen``: more ``subprocess.Popen`` arguments) and return it once it has written its first
    episode (its note on stderr, within ``wait_s``), else kill it and fail with its stderr."""
    assert "--quiet" not in cmd, "--quiet hides the note of the first episode"
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, **env}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **popen)
    deadline, line = time.monotonic() + wait_s, ""
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if "episode 1 written" in line or not line:
            break
    if "episode 1 written" not in line:
        proc.kill()
        raise AssertionError(line + proc.communicate()[1])
    return proc


def interrupt_after_first_episode(cmd: list, env: dict, sig: int, wait_s: float) -> tuple[int, str, str]:
    """Run a ``collect`` command line (:func:`start_until_first_episode`) and send ``sig`` once it
    has written its first episode; ``(returncode, stdout, the rest of stderr)``."""
    # the child handles the signal as a terminal's Ctrl-C would, also where this test runs in
    # the background (a shell's background job starts with SIGINT ignored, which collect keeps)
    proc = start_until_first_episode(cmd, env, wait_s,
                                     preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, err


def osqp_info_copy(info, **changes):
    """OSQP's info as a namespace, with some fields changed (the compiled object is read-only)."""
    fields = ("status", "status_val", "iter", "setup_time", "solve_time", "update_time", "polish_time")
    return SimpleNamespace(**{k: getattr(info, k) for k in fields} | changes)


def function_imports_and_prints(path: Path) -> tuple[list[tuple[str, str, int]], list[int]]:
    """``(imports, prints)`` of a source file: ``(function, module, line)`` of every import
    inside a function (relative imports with their dots), ``line`` of every call of ``print``."""
    tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    imports, prints = [], []
    for func in ast.walk(tree):
        if not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(func):
            if isinstance(node, ast.Import):
                imports += [(func.name, alias.name, node.lineno) for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                imports.append((func.name, "." * node.level + (node.module or ""), node.lineno))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
            prints.append(node.lineno)
    return imports, prints

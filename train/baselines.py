"""Shipped baselines: trained policies as small, data-only folders ``baselines/NAME/``.

Examples::

    python -m train.baselines export out/residual_mpc_pushes_hard_s0 baselines/residual_mpc_pushes_hard_s0
    python -m train.baselines export RUN baselines/NAME --best --results out/eval_run/results.json
    python -m train.baselines export out/bc_flat baselines/bc_flat --command "solostep train bc ..."
    solostep evaluate --checkpoint baselines/NAME --suite pushes-hard --episodes 200 --seed 200000 --out baselines/NAME
    solostep train residual-ppo --timesteps 50000 --resume baselines/NAME --out out/more
    python -m train.baselines verify baselines/NAME
    python -m train.baselines evaluate --episodes 3        # every baseline on its own suite

A baseline folder is a pruned ``solostep train`` run folder, so the loaders that read a run
(``solostep evaluate --checkpoint``, ``solostep train ppo|residual-ppo ... --resume``) read it
as they are. Every file is data; none is unpickled when it is read. Of a ``ppo`` /
``residual-ppo`` run:

- ``model.zip``: a zip of ``policy.pth`` (the policy's state dict), ``policy.optimizer.pth``
  (Adam's state, when it loads with ``weights_only``, so that training continues from it)
  and ``data`` (the plain JSON values of SB3's ``data`` entry: step count, hyper-parameters;
  SB3's cloudpickled entries are left out). Each ``.pth`` loads with
  ``torch.load(zipfile.ZipFile("model.zip").open("policy.pth"), weights_only=True)``;
- ``model_vecnormalize.npz``: the observation and return statistics
  (:class:`train.checkpoints.VecNormStats`, ``np.load(allow_pickle=False)``);
- ``residual.json`` (residual-ppo): base policy and scale;
- ``eval/evaluations.npz``, ``eval/tracking.npz``: the training run's evaluation curve up to
  the exported step (returns, episode lengths, tracking terms; what a resumed run continues).

Of a ``bc`` / ``dagger`` run (a student of the MPC expert):

- ``model.pt``: the student (:meth:`agents.BCPolicy.save`: weights, normalisation and
  config as tensors and plain values), checked to load with ``torch.load(weights_only=True)``
  and copied byte for byte;
- ``history.json``: the run's losses, rounds and expert-label count.

Both kinds have:

- ``config.json``: the run's configuration, with a ``"baseline"`` record: suite, budget,
  wall-clock seconds, cores, core-hours, training seed, the training command, host (CPU
  model, cores) and commit, the source checkpoint, and the SHA-256 of every exported file.
  A resumed run (``--resume baselines/NAME`` or ``--resume out/RUN``) adds ``resumed_from``:
  the env steps, core-hours, training commands and commits of the baseline or run (and all
  it grew from) it went on from; its ``core_hours`` then counts all the training behind the
  model (``wall_s`` only the last run's).
  The budget of a PPO run is ``env_steps``; that of a student is ``expert_labels`` (the
  expert-labelled decisions it was fitted on) and ``expert_episodes`` (the episodes they come
  from: ``dataset_episodes`` of ``--dataset-id`` plus the DAgger rounds' ``rollout_episodes``),
  with ``env_steps`` null;
- ``results.json`` (``--results``, or ``solostep evaluate --out baselines/NAME``): evaluation
  results with their provenance, read by the leaderboard (:mod:`train.leaderboard`).

``export`` writes into a temporary folder beside the destination and renames it into place,
so an interrupted export leaves no half folder. Of a PPO run it copies from the run's
``checkpoints/`` (or ``best/`` with ``--best``, or its ``model.zip``): the zip with the most
steps whose zip reads whole and whose statistics file is there (a checkpoint being written
is passed over); of a student, its final ``model.pt``. The core-hours are wall-clock hours
times the training host's cores. For PPO the hours are the run's ``config.json`` ``wall_s``
when the exported model is its final one, else the time from the run's first TensorBoard
event file to the checkpoint's modification time. For a student they are its ``wall_s`` (the
fits and the DAgger rounds' expert labelling), plus that of the DAgger run whose
``labels.npz`` a ``train bc --initial-labels`` run refitted; collecting the ``--dataset-id``
episodes is not in them (their count is in the budget).
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import logging
import os
import re
import shlex
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from .checkpoints import (SB3Archive, VecNormStats, find_vecnormalize, read_json_object, read_residual_meta,
                          read_sb3_zip, resolve_checkpoint, steps_from_name)
from .checks import check_episodes, check_seeds
from .cli import module_parser, run_module
from .jsonio import json_default
from .ppo import PPOConfig, config_options, eval_history, log_std_field
from .suites import SUITES, suite_kwargs

logger = logging.getLogger(__name__)

__all__ = ["BASELINE_FORMAT", "SOURCE_KINDS", "STUDENTS", "export", "find_baselines", "student_command",
           "core_hours", "resumed_baseline", "training_cores", "training_command", "verify", "write_data_only_zip"]

#: ``config.json["baseline"]["format"]`` of a folder written by :func:`export`
BASELINE_FORMAT = "solostep-baseline-v1"
#: where :func:`export` takes the model of a run folder from
SOURCE_KINDS = ("newest", "best")
#: the algorithms of ``solostep train`` whose run folder holds a ``model.pt`` (students of the expert)
STUDENTS = ("bc", "dagger")
#: the algorithms :func:`export` takes
ALGORITHMS = ("ppo", "residual-ppo", *STUDENTS)
#: a tensorboard event file's name holds its creation time: ``events.out.tfevents.<unix s>.<host>...``
_TFEVENTS_TIME = re.compile(r"^events\.out\.tfevents\.(\d+(?:\.\d+)?)\.")


# ============================================================================ reading a run
def _candidates(run: Path, source: str) -> list[Path]:
    if source == "best":
        return [run / "best" / "best_model.zip"]
    return [run / "model.zip", *sorted((run / "checkpoints").glob("*_steps.zip"))]


def _zip_steps(path: Path, archive: SB3Archive) -> int | None:
    steps = archive.data.get("num_timesteps")
    if isinstance(steps, int) and not isinstance(steps, bool) and steps >= 0:
        return steps
    return steps_from_name(path)


def pick_checkpoint(run: Path, source: str = "newest") -> tuple[Path, SB3Archive, VecNormStats, int]:
    """The model of run folder ``run`` to export and what is read of it.

    :param source: ``newest``: of ``model.zip`` and ``checkpoints/*_steps.zip`` the one saved
        at the most env steps; ``best``: ``best/best_model.zip``.
    :returns: ``(zip path, archive, statistics, env steps)``.
    :raises FileNotFoundError: no model of known step count that reads whole with its
        ``.npz`` statistics (one line naming the folder).
    :raises ValueError: ``source`` is not one of :data:`SOURCE_KINDS`.
    """
    if source not in SOURCE_KINDS:
        raise ValueError(f"source must be one of {', '.join(SOURCE_KINDS)}, got {source!r}")
    found, skipped = [], []
    for path in _candidates(run, source):
        if not path.is_file():
            continue
        stats_file = find_vecnormalize(path)
        if stats_file is None or stats_file.suffix != ".npz":
            skipped.append(f"{path.name} (no .npz statistics)")
            continue
        try:  # a zip being written fails here (truncated: no central directory, or a CRC error)
            archive = read_sb3_zip(path)
            stats = VecNormStats.load(stats_file)
        except ValueError as exc:
            skipped.append(f"{path.name} ({exc})")
            continue
        steps = _zip_steps(path, archive)
        if steps is None:
            skipped.append(f"{path.name} (step count unknown)")
            continue
        found.append((steps, path.name == "model.zip", path, archive, stats))
    if skipped:
        logger.warning("passed over in %s: %s", run, "; ".join(skipped))
    if not found:
        where = "best/best_model.zip" if source == "best" else "model.zip or checkpoints/*_steps.zip"
        raise FileNotFoundError(f"{run}: no {where} that reads whole with its _vecnormalize.npz statistics")
    steps, _, path, archive, stats = max(found, key=lambda f: (f[0], f[1]))
    return path, archive, stats, steps


def _env_kwargs_options(suite: str, env_kwargs: dict | None) -> list[str]:
    """``["--env-kwargs", JSON]`` when a run's env kwargs differ from those of its suite, else ``[]``."""
    try:
        default_env = json.loads(json.dumps(suite_kwargs(suite)))
    except ValueError:
        default_env = None
    if env_kwargs and env_kwargs != default_env:
        return ["--env-kwargs", json.dumps(env_kwargs, separators=(",", ":"))]
    return []


def training_command(cfg: dict) -> str:
    """A ``solostep train`` command that trains the run of ``config.json`` ``cfg``: its
    algorithm, suite, env kwargs (when they differ from the suite's), envs, seed, budget,
    resume source and every :class:`train.ppo.PPOConfig` field that differs from its default
    (the others are the defaults the command then takes). A resumed run's exploration std is
    its checkpoint's, so its command has no ``--log-std-init``."""
    algorithm = str(cfg.get("algorithm"))
    suite = str(cfg.get("suite", "flat"))
    argv = ["solostep", "train", algorithm, "--suite", suite, *_env_kwargs_options(suite, cfg.get("env_kwargs"))]
    for key, flag in (("timesteps", "--timesteps"), ("num_envs", "--num-envs"), ("seed", "--seed"),
                      ("resume", "--resume")):
        if cfg.get(key) is not None:
            argv += [flag, str(cfg[key])]
    if cfg.get("backend") not in (None, "local"):
        argv += ["--backend", str(cfg["backend"])]
    ppo = cfg.get("ppo") or {}
    defaults = PPOConfig()
    log_std = log_std_field(algorithm)   # the field --log-std-init sets for this algorithm
    for flag, group in config_options().items():
        f = group[0] if len(group) == 1 else next((x for x in group if x.name == log_std), group[0])
        if f.name not in ppo or (algorithm != "residual-ppo" and f.name.startswith("residual_")):
            continue
        if cfg.get("resume") is not None and f.name == log_std:
            continue  # recorded as the std the resumed policy had; --resume continues it, takes no flag
        value = ppo[f.name]
        if value == getattr(defaults, f.name):
            continue
        if isinstance(value, bool):
            argv.append(flag if value else "--no-" + flag[2:])
        elif isinstance(value, list):
            argv += [flag, *map(str, value)]
        else:
            argv += [flag, str(value)]
    if cfg.get("model"):
        argv += ["--out", str(Path(str(cfg["model"])).parent)]
    return shlex.join(argv)


def student_command(cfg: dict, run=None) -> str:
    """A ``solostep train bc|dagger`` command that trains the run of ``config.json`` ``cfg``:
    its data (``--dataset-id``, ``--initial-labels``), suite and env kwargs (dagger), DAgger
    rounds, seed and every :class:`agents.bc.BCConfig` field with a flag that differs from its
    default (``action_scale`` comes from the data or the env, not from a flag); ``--out``
    is ``run`` (the run folder), else the folder of ``cfg["model"]``."""
    from agents.bc import BCConfig, DAggerConfig   # loads torch

    algorithm = str(cfg.get("algorithm"))
    argv = ["solostep", "train", algorithm]
    for key, flag in (("dataset_id", "--dataset-id"), ("initial_labels", "--initial-labels")):
        if cfg.get(key):
            argv += [flag, str(cfg[key])]
    bc = dict(cfg.get("bc") or {})
    if algorithm == "dagger":
        dagger = dict(cfg.get("dagger") or {})
        bc = dict(dagger.get("bc") or {})
        suite = str(cfg.get("suite", "flat"))
        argv += ["--suite", suite, *_env_kwargs_options(suite, cfg.get("env_kwargs"))]
        defaults = DAggerConfig()
        for key in ("iterations", "episodes_per_iteration", "beta0", "beta_decay"):
            if key in dagger and dagger[key] != getattr(defaults, key):
                argv += ["--" + key.replace("_", "-"), str(dagger[key])]
    defaults = BCConfig()
    for key in ("epochs", "head", "ensemble", "edge_margin"):
        if key in bc and bc[key] != getattr(defaults, key):
            argv += ["--" + key.replace("_", "-"), str(bc[key])]
    for key in ("skip_off_grid", "walkable_cells"):
        if bc.get(key):
            argv.append("--" + key.replace("_", "-"))
    if bc.get("seed") is not None:
        argv += ["--seed", str(bc["seed"])]
    if cfg.get("backend") not in (None, "local"):
        argv += ["--backend", str(cfg["backend"])]
    out = run if run is not None else (Path(str(cfg["model"])).parent if cfg.get("model") else None)
    if out is not None:
        argv += ["--out", str(out)]
    return shlex.join(argv)


def _commit(code: str | None) -> str | None:
    """The commit in a provenance ``code`` entry (``... git <sha>`` or ``.../tree/<sha>``)."""
    m = re.search(r"(?:git |/tree/)([0-9a-f]{7,40})", str(code or ""))
    if not m:
        return None
    return m.group(1) + (" + uncommitted changes" if "uncommitted" in str(code) else "")


def _wall_seconds(run: Path, cfg: dict, path: Path, steps: int) -> tuple[float | None, str]:
    """Wall-clock seconds the run took to reach the exported model, and how it is known."""
    # a finished or an interrupted run records its wall-clock time at the step it reached
    if isinstance(cfg.get("wall_s"), (int, float)) and cfg.get("num_timesteps") == steps:
        return float(cfg["wall_s"]), "config.json wall_s"
    starts = [float(m.group(1)) for p in (run / "tb").rglob("events.out.tfevents.*")
              if (m := _TFEVENTS_TIME.match(p.name))]
    if starts:
        return max(path.stat().st_mtime - min(starts), 0.0), "first tensorboard event file to the checkpoint's mtime"
    return None, "not recorded"


# ============================================================================ writing
def write_data_only_zip(archive: SB3Archive, path: Path) -> None:
    """An SB3-layout model zip of data only: ``policy.pth`` and ``policy.optimizer.pth``
    (``torch.save`` of state dicts of tensors) and ``data`` (plain JSON), what
    :func:`train.checkpoints.read_sb3_zip` reads."""
    import torch

    def saved(obj) -> bytes:
        buf = io.BytesIO()
        torch.save(obj, buf)
        return buf.getvalue()

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("data", json.dumps(archive.data, indent=2, sort_keys=True, default=json_default))
        zf.writestr("policy.pth", saved(archive.policy))
        if archive.optimizer is not None:
            zf.writestr("policy.optimizer.pth", saved(archive.optimizer))


def _write_curve(run: Path, steps: int, dest: Path) -> bool:
    """The run's evaluation curve up to ``steps`` as ``dest/eval/{evaluations,tracking}.npz``."""
    hist = eval_history(run, steps)
    if hist is None:
        return False
    (dest / "eval").mkdir(parents=True, exist_ok=True)
    np.savez(dest / "eval" / "evaluations.npz", timesteps=np.asarray(hist["timesteps"], dtype=np.int64),
             results=np.asarray(hist["results"], dtype=np.float64),
             ep_lengths=np.asarray(hist["ep_lengths"], dtype=np.int64))
    if hist["tracking"] is not None:
        np.savez(dest / "eval" / "tracking.npz",
                 **{k: np.asarray(v, dtype=np.int64 if k == "timesteps" else np.float64)
                    for k, v in hist["tracking"].items()})
    return True


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _int_or_none(value) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def _seconds_or_none(value) -> float | None:
    """A recorded ``wall_s`` as a float, None when it is not a number."""
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def _infer_suite(cfg: dict) -> str | None:
    """The suite of a run: its ``config.json`` ``suite``, else the suite of train/suites.py
    whose env kwargs are the run's (a ``train bc`` run records its data's env kwargs only)."""
    if isinstance(cfg.get("suite"), str):
        return cfg["suite"]
    env_kwargs = cfg.get("env_kwargs")
    if not isinstance(env_kwargs, dict):
        return None
    env_kwargs = {k: v for k, v in env_kwargs.items() if k != "render_mode"}   # a Minari env spec's
    for name, kwargs in SUITES.items():
        if json.loads(json.dumps(kwargs)) == env_kwargs:
            return name
    return None


def _dataset_episodes(dataset_id) -> int | None:
    """Episodes of Minari dataset ``dataset_id`` when it is on this machine, else None."""
    if not dataset_id:
        return 0
    try:
        import minari
        from minari.storage.datasets_root_dir import get_dataset_path

        if not os.path.exists(get_dataset_path(dataset_id)):
            return None
        return int(minari.load_dataset(dataset_id).total_episodes)
    except Exception:  # noqa: BLE001 - the count is then "not recorded"
        return None


def _student_history(run: Path) -> tuple[dict, int, int | None, int]:
    """``(history.json, expert labels, dataset episodes or None, rollout episodes)`` of a
    ``train bc|dagger`` run folder; the dataset episodes of a dagger run are counted in its
    Minari dataset (when it is on this machine: the run does not record them)."""
    path = run / "history.json"
    if not path.is_file():
        raise FileNotFoundError(f"{run}: no history.json (a finished solostep train bc|dagger run writes it)")
    history = read_json_object(path)
    labels = _int_or_none(history.get("labels"))
    if labels is None:
        raise ValueError(f"{path}: labels must be a count of expert labels, got {history.get('labels')!r}")
    cfg = read_json_object(run / "config.json")
    if cfg.get("algorithm") == "dagger":
        rounds = history.get("rounds")
        if not isinstance(rounds, list) or not all(isinstance(r, dict) and _int_or_none(r.get("episodes")) is not None
                                                   for r in rounds):
            raise ValueError(f"{path}: rounds must be a list of rounds with their episodes")
        return history, labels, _dataset_episodes(cfg.get("dataset_id")), sum(r["episodes"] for r in rounds)
    return history, labels, _int_or_none(history.get("episodes")), 0


def _upstream(cfg: dict) -> dict | None:
    """The DAgger run whose ``labels.npz`` a ``train bc --initial-labels`` run fitted (its
    ``config.json`` and ``history.json`` beside the labels): its folder, wall-clock seconds
    and episodes; None for other runs or when those files are not there."""
    labels = cfg.get("initial_labels")
    if not labels:
        return None
    folder = Path(str(labels)).parent
    if not (folder / "config.json").is_file() or not (folder / "history.json").is_file():
        return None
    up = read_json_object(folder / "config.json")
    if up.get("algorithm") != "dagger":
        return None
    _, up_labels, dataset_eps, rollout_eps = _student_history(folder)
    return {"run": str(folder), "algorithm": "dagger", "expert_labels": up_labels, "dataset_episodes": dataset_eps,
            "rollout_episodes": rollout_eps, "wall_s": _seconds_or_none(up.get("wall_s")),
            "training_command": student_command(up, folder)}


def resumed_baseline(cfg: dict) -> dict | None:
    """The training a ``--resume`` run grew from: a baseline folder (``--resume baselines/NAME``,
    read before an export ``--force`` replaces that folder) or a training run's folder (``--resume
    out/RUN``, itself perhaps resumed): its env steps, core-hours (all of its training, its own
    lineage included; None when a part is unknown) and the training commands and commits of
    every run behind it, so that a baseline grown over several runs counts all of its training.
    None when the run did not resume."""
    if isinstance(cfg.get("resumed_from"), dict):
        return cfg["resumed_from"]   # taken when the run started, while what it resumed was there
    resume = cfg.get("resume")
    if not resume:
        return None
    folder = Path(str(resume))
    folder = folder if folder.is_dir() else folder.parent
    if not (folder / "config.json").is_file() and (folder.parent / "config.json").is_file():
        folder = folder.parent   # a checkpoint in a run's checkpoints/ or best/
    if not (folder / "config.json").is_file():
        return None
    earlier_cfg = read_json_object(folder / "config.json")
    prev = earlier_cfg.get("baseline")
    if isinstance(prev, dict) and prev.get("format") == BASELINE_FORMAT:
        earlier = prev.get("resumed_from") or {}
        hours = prev.get("core_hours")      # all of its training: its own lineage included
        return {"baseline": str(folder), "env_steps": prev.get("env_steps"),
                "core_hours": hours if isinstance(hours, (int, float)) else None,
                "training_commands": [*(earlier.get("training_commands") or []), prev.get("training_command")],
                "commits": [*(earlier.get("commits") or []), prev.get("commit")]}
    if earlier_cfg.get("algorithm") not in ("ppo", "residual-ppo"):
        return None
    if all(earlier_cfg.get(k) == cfg.get(k) for k in ("resume", "start_timesteps", "model")):
        # resumed into its own folder before runs recorded their lineage: the earlier config is gone
        return {"run": str(folder), "env_steps": cfg.get("start_timesteps"), "core_hours": None,
                "training_commands": [], "commits": []}
    # a training run: its hours are known when this run went on from the step it stopped at
    # (finished or interrupted: either records its wall time there)
    earlier = resumed_baseline(earlier_cfg) or {}
    steps = cfg.get("start_timesteps")
    last = earlier_cfg.get("num_timesteps") == steps
    hours = core_hours(earlier_cfg.get("wall_s"), training_cores(earlier_cfg), earlier or None) if last else None
    return {"run": str(folder), "env_steps": steps, "core_hours": hours,
            "training_commands": [*(earlier.get("training_commands") or []), training_command(earlier_cfg)],
            "commits": [*(earlier.get("commits") or []), _commit((earlier_cfg.get("provenance") or {}).get("code"))]}


def _sb3_parts(run: Path, cfg: dict, source: str, command: str | None):
    """The baseline record (without ``files``), the writer of the folder's files and the
    ``config.json`` entries of a ppo / residual-ppo run."""
    path, archive, stats, steps = pick_checkpoint(run, source)
    wall_s, wall_source = _wall_seconds(run, cfg, path, steps)
    if cfg.get("start_timesteps"):   # the steps before the resume were trained elsewhere
        wall_source += f" (this run only: it resumed at {cfg['start_timesteps']} env steps)"
    lineage = resumed_baseline(cfg)
    algorithm = cfg["algorithm"]
    record = {
        "policy": "residual" if algorithm == "residual-ppo" else "ppo", "algorithm": algorithm,
        "suite": cfg.get("suite"), "budget_unit": "env steps", "env_steps": int(steps),
        "wall_s": wall_s, "wall_source": wall_source, "training_seed": cfg.get("seed"),
        "training_command": command or training_command(cfg),
        "source": {"run": str(run), "checkpoint": str(path.relative_to(run)), "selection": source},
        "optimizer": archive.optimizer is not None,
    }
    if lineage is not None:
        record["resumed_from"] = lineage
    if archive.optimizer is None:
        logger.warning("the optimizer state of %s does not load with weights_only; the baseline has none "
                       "(a resumed run starts Adam afresh)", path)

    def write(tmp: Path) -> None:
        archive.data["num_timesteps"] = int(steps)
        write_data_only_zip(archive, tmp / "model.zip")
        stats.save(tmp / "model_vecnormalize.npz")
        if (run / "residual.json").is_file():
            meta = read_residual_meta(run / "residual.json")   # checked: a bad one is not shipped
            (tmp / "residual.json").write_text(json.dumps(meta) + "\n")
        _write_curve(run, steps, tmp)

    return record, write, {"model": "model.zip", "num_timesteps": int(steps)}


def _student_parts(run: Path, cfg: dict, command: str | None, suite: str | None):
    """The baseline record (without ``files``), the writer of the folder's files and the
    ``config.json`` entries of a bc / dagger run."""
    model = run / "model.pt"
    if not model.is_file():
        raise FileNotFoundError(f"{run}: no model.pt (a solostep train {cfg['algorithm']} run writes DIR/model.pt "
                                f"when it finishes)")
    from agents.bc import BCPolicy   # loads torch

    BCPolicy.load(model)   # weights_only: a file that needs pickle, or a malformed one, raises ValueError
    history, labels, dataset_eps, rollout_eps = _student_history(run)
    suite = suite or _infer_suite(cfg)
    if suite is None:
        raise ValueError(f"{run / 'config.json'}: its env kwargs are none of train/suites.py's suites "
                         f"(pass --suite SUITE, the suite its data was collected on)")
    wall_s = _seconds_or_none(cfg.get("wall_s"))
    what = "the DAgger rounds' expert labelling and fits" if cfg["algorithm"] == "dagger" else "the BC fit"
    wall_source = (f"config.json wall_s ({what}; collecting the dataset's episodes is not in it)"
                   if wall_s is not None else "not recorded")
    up = _upstream(cfg)
    if up is not None:
        rollout_eps += up["rollout_episodes"]
        dataset_eps = None if dataset_eps is None or up["dataset_episodes"] is None \
            else dataset_eps + up["dataset_episodes"]
        wall_s = None if wall_s is None or up["wall_s"] is None else wall_s + up["wall_s"]
        wall_source = (f"config.json wall_s of this fit plus that of the dagger run {up['run']} whose labels it "
                       f"fitted; collecting the dataset's episodes is not in it" if wall_s is not None
                       else "not recorded")
    seed = (cfg.get("dagger") or {}).get("seed") if cfg["algorithm"] == "dagger" else (cfg.get("bc") or {}).get("seed")
    record = {
        "policy": cfg["algorithm"], "algorithm": cfg["algorithm"], "suite": suite,
        "budget_unit": "expert labels", "env_steps": None, "expert_labels": labels,
        "expert_episodes": None if dataset_eps is None else dataset_eps + rollout_eps,
        "dataset_episodes": dataset_eps, "rollout_episodes": rollout_eps,
        "wall_s": wall_s, "wall_source": wall_source, "training_seed": seed,
        "training_command": command or student_command(cfg, run),
        "source": {"run": str(run), "checkpoint": "model.pt", "selection": "final"},
        "upstream": up,
    }

    def write(tmp: Path) -> None:
        shutil.copyfile(model, tmp / "model.pt")
        (tmp / "history.json").write_text(json.dumps(history, indent=2, default=json_default) + "\n")

    return record, write, {"model": "model.pt", "suite": suite}


def training_cores(cfg: dict) -> int | None:
    """The cores of the host that trained the run of ``config.json`` ``cfg`` (its provenance)."""
    return ((cfg.get("provenance") or {}).get("host") or {}).get("cpu_count")


def core_hours(wall_s, cores, lineage: dict | None) -> float | None:
    """Core-hours of all the training behind the exported model: this run's (wall-clock ×
    the host's cores) plus those of the baseline it was resumed from; None when a part is unknown."""
    before = 0.0 if lineage is None else lineage.get("core_hours")
    if wall_s is None or not isinstance(cores, int) or before is None:
        return None
    return before + wall_s * cores / 3600


def export(run, dest, source: str = "newest", results=None, command: str | None = None,
           force: bool = False, suite: str | None = None) -> dict:
    """Write baseline folder ``dest`` from run folder ``run`` (see the module docstring).

    :param source: ppo / residual-ppo: ``newest`` or ``best`` (:func:`pick_checkpoint`);
        a bc / dagger run has one model, its final ``model.pt`` (``newest``).
    :param results: an evaluation ``results.json`` to ship with it, or None.
    :param command: the training command, when known exactly (else :func:`training_command`
        or :func:`student_command`).
    :param force: replace an existing ``dest``.
    :param suite: bc / dagger: the suite, when the run's ``config.json`` neither names it nor
        has the env kwargs of one (default: read from it).
    :returns: the ``"baseline"`` record written into ``dest/config.json``.
    :raises FileNotFoundError: ``run`` is not a run folder, or holds no readable model.
    :raises ValueError: ``dest`` exists (without ``force``), or a file of the run is unsafe or
        malformed (one line naming it).
    """
    run, dest = Path(run), Path(dest)
    if not (run / "config.json").is_file():
        raise FileNotFoundError(f"run folder {run} has no config.json (a solostep train "
                                f"{'|'.join(ALGORITHMS)} output)")
    cfg = read_json_object(run / "config.json")
    if cfg.get("algorithm") not in ALGORITHMS:
        raise ValueError(f"{run / 'config.json'}: algorithm must be one of {', '.join(ALGORITHMS)}, "
                         f"got {cfg.get('algorithm')!r}")
    student = cfg["algorithm"] in STUDENTS
    if student and source != "newest":
        raise ValueError(f"{run}: a {cfg['algorithm']} run has one model, its model.pt (--best is for ppo runs)")
    if suite is not None and suite not in SUITES:
        raise ValueError(f"--suite: unknown suite {suite!r}; known: {', '.join(SUITES)}")
    if dest.exists() and not force:
        raise ValueError(f"destination {dest} exists (pass --force to replace it)")
    results_doc = None
    if results is not None:
        results_doc = read_json_object(results)
        if not isinstance(results_doc.get("results"), dict):
            raise ValueError(f"{results}: not a solostep evaluate results.json (no 'results' object)")
    if student:
        parts, write, entries = _student_parts(run, cfg, command, suite)
    else:
        parts, write, entries = _sb3_parts(run, cfg, source, command)
    prov = cfg.get("provenance") or {}
    host = prov.get("host") or {}
    cores = training_cores(cfg)
    wall_s = parts["wall_s"]
    record = {
        "format": BASELINE_FORMAT, "name": dest.name, **parts, "cores": cores,
        "core_hours": core_hours(wall_s, cores, parts.get("resumed_from")),
        "command_source": "given" if command else "rebuilt from the run's config.json",
        "host": {"cpu": host.get("cpu"), "cores": cores, "torch_cpu_capability": host.get("torch_cpu_capability")},
        "commit": _commit(prov.get("code")),
    }
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent))
    try:
        write(tmp)
        if results_doc is not None:
            (tmp / "results.json").write_text(json.dumps(results_doc, indent=2, default=json_default))
        record["files"] = {p.relative_to(tmp).as_posix(): _sha256(p) for p in sorted(tmp.rglob("*")) if p.is_file()}
        run_cfg = {**cfg, **entries, "model": str(dest / entries["model"]), "baseline": record}
        (tmp / "config.json").write_text(json.dumps(run_cfg, indent=2, default=json_default) + "\n")
        tmp.chmod(0o755)   # mkdtemp's folder is private
        if dest.exists():   # --force: the old folder goes only once the new one is whole
            old = dest.with_name(f".{dest.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(dest, old)
            os.replace(tmp, dest)
            shutil.rmtree(old)
        else:
            os.replace(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return record


# ============================================================================ checking
def _check_zip(path: Path) -> list[str]:
    """Problems of a baseline ``model.zip``: entries other than the data-only ones."""
    import torch

    problems = []
    with zipfile.ZipFile(path) as zf:
        for name in zf.namelist():
            raw = zf.read(name)
            if name == "data":
                try:
                    json.loads(raw.decode())
                except (UnicodeDecodeError, json.JSONDecodeError):
                    problems.append(f"{path}: its data entry is not JSON")
            elif name.endswith(".pth"):
                try:
                    torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
                except Exception as exc:  # noqa: BLE001 - any failure means "not plain tensors"
                    problems.append(f"{path}: {name} does not load with weights_only ({str(exc).splitlines()[0][:80]})")
            else:
                problems.append(f"{path}: unexpected entry {name!r}")
    return problems


def _check_student(path: Path) -> list[str]:
    """Problems of a baseline ``model.pt``: it must load with ``weights_only`` (nothing in it is
    unpickled) and be a :meth:`agents.BCPolicy.save` file."""
    import torch

    try:
        torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure means "not plain tensors"
        return [f"{path}: does not load with weights_only ({str(exc).splitlines()[0][:80]})"]
    from agents.bc import BCPolicy

    try:
        BCPolicy.load(path)
    except ValueError as exc:
        return [f"{path}: not a BC student ({str(exc).splitlines()[0][:120]})"]
    return []


def verify(folder) -> list[str]:
    """Problems of baseline folder ``folder`` (empty when it is whole and data-only): every
    file listed in ``config.json``'s ``baseline.files`` is there with its SHA-256, and every
    file loads as data (zip entries and ``model.pt`` with ``weights_only``, ``.npz`` without
    pickles, JSON); any other ``.pt`` / ``.pth`` / pickle is refused."""
    folder = Path(folder)
    try:
        record = read_json_object(folder / "config.json").get("baseline")
    except ValueError as exc:
        return [str(exc)]
    if not isinstance(record, dict) or not isinstance(record.get("files"), dict):
        return [f"{folder / 'config.json'} has no baseline record (not written by python -m train.baselines export)"]
    problems = []
    for name, digest in sorted(record["files"].items()):
        p = folder / name
        if not p.is_file():
            problems.append(f"{p}: missing")
        elif _sha256(p) != digest:
            problems.append(f"{p}: changed since export (SHA-256 differs)")
    for p in sorted(folder.rglob("*")):
        if not p.is_file():
            continue
        if p.suffix == ".zip":
            try:
                problems += _check_zip(p)
            except zipfile.BadZipFile as exc:
                problems.append(f"{p}: {exc}")
        elif p.suffix == ".npz":
            try:
                with np.load(p, allow_pickle=False) as z:
                    for k in z.files:
                        z[k]
            except Exception as exc:  # noqa: BLE001
                problems.append(f"{p}: not a plain .npz ({str(exc).splitlines()[0][:80]})")
        elif p.suffix == ".json":
            try:
                json.loads(p.read_text(encoding="utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                problems.append(f"{p}: not JSON ({exc})")
        elif p.relative_to(folder).as_posix() == "model.pt":
            problems += _check_student(p)
        elif p.suffix in (".pkl", ".pickle", ".pt", ".pth"):
            problems.append(f"{p}: a file kind a baseline does not hold")
    return problems


def find_baselines(root) -> list[Path]:
    """The baseline folders under ``root`` (``NAME/config.json`` with a baseline record), sorted."""
    out = []
    for cfg in sorted(Path(root).glob("*/config.json")):
        try:
            if isinstance(read_json_object(cfg).get("baseline"), dict):
                out.append(cfg.parent)
        except ValueError:
            continue
    return out


# ============================================================================ command line
def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="{export,verify,evaluate}")
    p = sub.add_parser("export", help="write a baseline folder from a ppo / residual-ppo / bc / dagger run folder")
    p.add_argument("run", metavar="RUN_DIR", help="the run folder (solostep train ... --out RUN_DIR)")
    p.add_argument("dest", metavar="DEST", help="the baseline folder to write (baselines/NAME)")
    p.add_argument("--best", action="store_true", help="ppo / residual-ppo: export best/best_model.zip (default: "
                   "the checkpoint with the most env steps; bc / dagger: the run's model.pt)")
    p.add_argument("--results", metavar="RESULTS_JSON", help="an evaluation results.json to ship with it")
    p.add_argument("--command", metavar="TEXT", help="the exact training command (default: rebuilt from the "
                   "run's config.json)")
    p.add_argument("--force", action="store_true", help="replace DEST if it exists")
    p.add_argument("--suite", default=None, metavar="SUITE", help="bc / dagger: the suite of its data, when the "
                   "run's config.json neither names it nor has one suite's env kwargs (default: read from it)")
    p = sub.add_parser("verify", help="check that baseline folders are whole and data-only")
    p.add_argument("folders", nargs="+", metavar="DIR")
    p = sub.add_parser("evaluate", help="evaluate every baseline under --root on its own suite")
    p.add_argument("--root", default="baselines", help="folder of baselines (default baselines)")
    p.add_argument("--episodes", type=int, default=3, help="episodes per baseline (default 3)")
    p.add_argument("--seed", type=int, default=200_000, help="first evaluation seed (default 200000)")
    p.add_argument("--out", default="out/baselines", help="output folder, one sub-folder each (default out/baselines)")


def run(args: argparse.Namespace) -> int:
    if args.action == "export":
        record = export(args.run, args.dest, "best" if args.best else "newest", args.results, args.command,
                        args.force, args.suite)
        size = sum(p.stat().st_size for p in Path(args.dest).rglob("*") if p.is_file())
        hours = "unknown" if record["core_hours"] is None else f"{record['core_hours']:.2f}"
        if record["env_steps"] is not None:
            budget = f"{record['env_steps']} env steps"
        else:
            eps = "unknown" if record["expert_episodes"] is None else record["expert_episodes"]
            budget = f"{record['expert_labels']} expert labels from {eps} episodes"
        print(f"{args.dest}: {record['algorithm']} on {record['suite']}, {budget}, "
              f"{hours} core-hours, from {record['source']['checkpoint']} ({size / 1e6:.2f} MB)")
        return 0
    if args.action == "verify":
        bad = 0
        for folder in args.folders:
            problems = verify(folder)
            bad += bool(problems)
            print("\n".join(problems) if problems else f"{folder}: ok")
        return 1 if bad else 0
    episodes = check_episodes(args.episodes)
    check_seeds("--seed", args.seed, episodes)
    folders = find_baselines(args.root) if Path(args.root).is_dir() else []
    if not folders:
        print(f"no baselines in {args.root}/: nothing to evaluate")
        return 0
    from . import evaluate   # loads the simulator: only when something is evaluated

    for folder in folders:
        record = read_json_object(folder / "config.json")["baseline"]
        print(f"{folder.name}: {record.get('algorithm')} on {record.get('suite')}, {episodes} episodes")
        ev_args = module_parser("train.evaluate").parse_args(
            ["--checkpoint", str(resolve_checkpoint(folder)), "--suite", str(record.get("suite")),
             "--episodes", str(episodes), "--seed", str(args.seed), "--quiet", "--out", str(Path(args.out) / folder.name)])
        rc = evaluate.run(ev_args)
        if rc:
            return rc
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_module("train.baselines", argv)


if __name__ == "__main__":
    sys.exit(main())

"""Checkpoints that load without running code from the file.

A pickle can run arbitrary code when it is loaded, so no checkpoint is unpickled here:

- **VecNormalize statistics** are an ``.npz`` of plain arrays (:class:`VecNormStats`,
  ``<model stem>_vecnormalize.npz`` beside each model zip), read with
  ``np.load(allow_pickle=False)``;
- **SB3 PPO zips** (written by SB3's ``save``) are read with :mod:`zipfile`: only the
  ``policy.pth`` (and ``policy.optimizer.pth``) state dicts, with
  ``torch.load(weights_only=True)``, and the plain JSON values of the ``data`` entry;
  the cloudpickled ``:serialized:`` values of ``data`` are never decoded. The policy is
  rebuilt as an SB3 ``ActorCriticPolicy`` from the layer sizes in the state dict, the
  activation in the run's ``config.json`` and the spaces of the env;
- **BC models** load with ``torch.load(weights_only=True)`` (:meth:`agents.BCPolicy.load`).

Files from before this format (a ``.pkl`` VecNormalize, a BC ``.pt`` that needs pickle)
are refused with a one-line error naming :data:`TRUST_FLAG`, which allows the old unsafe
load for files you trust. ``python -m train.checkpoints OLD_vecnormalize.pkl`` converts a
trusted pickle into the ``.npz`` beside it.
"""

from __future__ import annotations

import io
import json
import math
import re
import sys
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

#: the flag (of ``solostep evaluate`` and ``solostep train ... --resume``) that allows unpickling
TRUST_FLAG = "--trust-checkpoint"
#: ``format`` entry of a :class:`VecNormStats` file
STATS_FORMAT = "solostep-vecnormalize-v1"
#: allowed ``base`` values of a ``residual.json`` (training writes mpc or heuristic)
RESIDUAL_BASES = ("mpc", "heuristic", "zero")

__all__ = ["RESIDUAL_BASES", "SB3Archive", "TRUST_FLAG", "VecNormStats", "add_trust_argument", "build_actor_critic",
           "check_residual_base", "student_checkpoint",
           "find_run_config", "find_vecnormalize", "infer_kind", "load_vecnormalize", "read_json_object",
           "read_residual_meta", "read_sb3_zip", "resolve_checkpoint", "stats_path"]


def add_trust_argument(parser, allows: str) -> None:
    """Add :data:`TRUST_FLAG` to a command's ``parser`` (or argument group): it allows
    ``allows``, files whose loading unpickles, which can run code."""
    parser.add_argument(TRUST_FLAG, action="store_true",
                        help=f"allow {allows}: unpickling can run code, so only for files you trust")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# ============================================================================ VecNormalize
@dataclass
class VecNormStats:
    """The statistics of an SB3 ``VecNormalize`` as plain arrays and numbers.

    :param obs_mean: running mean of the observations, shape ``(obs_dim,)``.
    :param obs_var: running variance of the observations, same shape.
    :param obs_count: number of observations counted.
    :param ret_mean: running mean of the discounted returns (a scalar).
    :param ret_var: running variance of the discounted returns.
    :param ret_count: number of returns counted.
    :param clip_obs: normalised observations are clipped to ``±clip_obs``.
    :param clip_reward: normalised rewards are clipped to ``±clip_reward``.
    :param gamma: discount of the return statistics.
    :param epsilon: added to the variances before the square root.
    :param norm_obs: whether observations are normalised.
    :param norm_reward: whether rewards are normalised.
    """

    obs_mean: np.ndarray
    obs_var: np.ndarray
    obs_count: float
    ret_mean: float
    ret_var: float
    ret_count: float
    clip_obs: float
    clip_reward: float
    gamma: float
    epsilon: float
    norm_obs: bool
    norm_reward: bool

    @classmethod
    def from_vecnormalize(cls, vn) -> "VecNormStats":
        """The statistics of a ``VecNormalize`` (or an unpickled one without its venv)."""
        return cls(obs_mean=np.asarray(vn.obs_rms.mean, dtype=np.float64).copy(),
                   obs_var=np.asarray(vn.obs_rms.var, dtype=np.float64).copy(),
                   obs_count=float(vn.obs_rms.count), ret_mean=float(np.asarray(vn.ret_rms.mean)),
                   ret_var=float(np.asarray(vn.ret_rms.var)), ret_count=float(vn.ret_rms.count),
                   clip_obs=float(vn.clip_obs), clip_reward=float(vn.clip_reward), gamma=float(vn.gamma),
                   epsilon=float(vn.epsilon), norm_obs=bool(vn.norm_obs), norm_reward=bool(vn.norm_reward))

    def apply(self, vn) -> None:
        """Copy the statistics and settings into ``vn`` (a ``VecNormalize``).

        :raises ValueError: the observation size differs from ``vn``'s.
        """
        shape = tuple(np.shape(vn.obs_rms.mean))
        if shape != self.obs_mean.shape:
            raise ValueError(f"VecNormalize statistics of observations of shape {self.obs_mean.shape}, "
                             f"the env's are {shape}")
        vn.obs_rms.mean = self.obs_mean.copy()
        vn.obs_rms.var = self.obs_var.copy()
        vn.obs_rms.count = self.obs_count
        vn.ret_rms.mean = np.float64(self.ret_mean)
        vn.ret_rms.var = np.float64(self.ret_var)
        vn.ret_rms.count = self.ret_count
        vn.clip_obs, vn.clip_reward, vn.gamma, vn.epsilon = self.clip_obs, self.clip_reward, self.gamma, self.epsilon
        vn.norm_obs, vn.norm_reward = self.norm_obs, self.norm_reward

    def normalize_obs(self, obs) -> np.ndarray:
        """``VecNormalize.normalize_obs``: ``clip((obs - mean) / sqrt(var + epsilon), ±clip_obs)``
        (the observation unchanged when ``norm_obs`` is False)."""
        o = np.asarray(obs, dtype=np.float32)
        if not self.norm_obs:
            return o
        return np.clip((o - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon),
                       -self.clip_obs, self.clip_obs).astype(np.float32)

    def save(self, path) -> None:
        """Write an ``.npz`` of plain arrays (written aside, then renamed over ``path``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, format=np.array(STATS_FORMAT),
                     **{f.name: np.asarray(getattr(self, f.name)) for f in fields(self)})
        tmp.replace(path)

    @classmethod
    def load(cls, path) -> "VecNormStats":
        """Read a :meth:`save` file with ``np.load(allow_pickle=False)``.

        :raises ValueError: unreadable, not such a file, or a missing / malformed entry
            (one line naming the file).
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except AttributeError:  # a plain .npy array, not an archive
            raise ValueError(f"cannot read VecNormalize statistics {path}: not an .npz archive") from None
        except Exception as exc:
            raise ValueError(f"cannot read VecNormalize statistics {path}: {_first_line(exc)}") from None
        if str(data.get("format", "")) != STATS_FORMAT:
            raise ValueError(f"{path} is not a VecNormalize statistics file (no format {STATS_FORMAT!r})")
        kw = {}
        for f in fields(cls):
            if f.name not in data:
                raise ValueError(f"VecNormalize statistics {path} lack the entry {f.name!r}")
            a = data[f.name]
            if a.dtype.kind not in "biuf":
                raise ValueError(f"VecNormalize statistics {path}: {f.name!r} must be numeric, got {a.dtype}")
            if f.name in ("obs_mean", "obs_var"):
                if a.ndim != 1 or not np.all(np.isfinite(a)):
                    raise ValueError(f"VecNormalize statistics {path}: {f.name!r} must be a finite vector")
                kw[f.name] = a.astype(np.float64)
            elif a.shape != () or not np.isfinite(a):
                raise ValueError(f"VecNormalize statistics {path}: {f.name!r} must be one finite number")
            else:
                kw[f.name] = bool(a) if f.name.startswith("norm_") else float(a)
        if kw["obs_var"].shape != kw["obs_mean"].shape or np.any(kw["obs_var"] < 0):
            raise ValueError(f"VecNormalize statistics {path}: 'obs_var' must be >= 0 and shaped as 'obs_mean'")
        return cls(**kw)


def stats_path(model_path) -> Path:
    """Where the statistics of ``model_path`` (``DIR/NAME.zip``) go: ``DIR/NAME_vecnormalize.npz``."""
    p = Path(model_path)
    return p.with_name(p.stem + "_vecnormalize.npz")


def find_vecnormalize(model_path) -> Path | None:
    """The statistics file of a model zip, first found of ``<stem>_vecnormalize.npz``,
    ``vecnormalize.npz``, ``<stem>.npz`` and then the old pickles ``<stem>_vecnormalize.pkl``,
    ``vecnormalize.pkl``, ``<stem>.pkl``; None when there is none."""
    p = Path(model_path)
    for ext in (".npz", ".pkl"):
        for cand in (p.with_name(p.stem + "_vecnormalize" + ext), p.with_name("vecnormalize" + ext),
                     p.with_suffix(ext)):
            if cand.is_file():
                return cand
    return None


def load_vecnormalize(model_path, trust: bool = False) -> tuple[VecNormStats | None, Path | None]:
    """``(statistics, file)`` of a model zip (:func:`find_vecnormalize`), ``(None, None)``
    when there is no file.

    :param trust: allow an old ``.pkl`` (unpickled: it can run code).
    :raises ValueError: unreadable file, or a ``.pkl`` without ``trust`` (one line naming it
        and :data:`TRUST_FLAG`).
    """
    path = find_vecnormalize(model_path)
    if path is None:
        return None, None
    if path.suffix == ".npz":
        return VecNormStats.load(path), path
    if not trust:
        raise ValueError(f"{path} holds pickled VecNormalize statistics (unpickling can run code): pass "
                         f"{TRUST_FLAG} if you trust the file, or convert it once with "
                         f"python -m train.checkpoints {path}")
    return _unpickle_vecnormalize(path), path


def _unpickle_vecnormalize(path: Path) -> VecNormStats:
    import pickle

    try:
        with open(path, "rb") as fh:
            obj = pickle.load(fh)  # noqa: S301 - only with the trust flag
        return VecNormStats.from_vecnormalize(obj)
    except Exception as exc:
        raise ValueError(f"cannot read VecNormalize pickle {path}: {_first_line(exc)}") from None


# ============================================================================ run folders
def read_json_object(path) -> dict:
    """A JSON file holding an object; anything else → ValueError naming the file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {_first_line(exc)}") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path} must hold a JSON object, got {type(doc).__name__} {json.dumps(doc)[:40]}")
    return doc


def _run_folders(checkpoint: Path) -> tuple[Path, Path]:
    """The checkpoint's folder and its parent (``checkpoints/`` and ``best/`` sit in the run folder)."""
    d = Path(checkpoint).resolve().parent
    return d, d.parent


#: the model file a folder given as a checkpoint stands for, first found (a run or a baseline folder)
FOLDER_MODELS = ("model.zip", "model.pt")


def resolve_checkpoint(path) -> Path:
    """The model file of a checkpoint given as a file or as a folder: a run folder of
    ``solostep train`` or a baseline (``baselines/NAME``) stands for its ``model.zip``
    (else ``model.pt``).

    :raises FileNotFoundError: no such file, or a folder without one of :data:`FOLDER_MODELS`.
    """
    p = Path(path)
    if p.is_dir():
        for name in FOLDER_MODELS:
            if (p / name).is_file():
                return p / name
        raise FileNotFoundError(f"checkpoint folder {p} holds none of {', '.join(FOLDER_MODELS)}")
    if not p.is_file():
        raise FileNotFoundError(f"checkpoint not found: {p}")
    return p


def find_run_config(checkpoint) -> tuple[Path | None, dict | None]:
    """``(path, doc)`` of the ``config.json`` written by ``solostep train`` for the run of
    ``checkpoint`` (its folder or the parent folder; a ``config.json`` without an
    ``"algorithm"`` is not a run's); ``(None, None)`` when there is none.

    :raises ValueError: a ``config.json`` there is unreadable (naming it).
    """
    for d in _run_folders(checkpoint):
        cand = d / "config.json"
        if cand.is_file():
            doc = read_json_object(cand)
            if isinstance(doc.get("algorithm"), str):
                return cand, doc
    return None, None


def student_checkpoint(base) -> Path:
    """The ``model.pt`` of a BC/DAgger student given as a residual base (the file, or its folder)."""
    path = Path(base)
    return path if path.suffix == ".pt" else path / "model.pt"


def check_residual_base(flag: str, base, bases=RESIDUAL_BASES) -> str:
    """``base`` when it is one of ``bases`` or a BC/DAgger student's checkpoint (a ``.pt``
    file, or a folder with ``model.pt``, e.g. ``baselines/dagger_stones``): a residual over the
    student fine-tunes it with the student itself as the starting behaviour.

    :raises ValueError: anything else (one line naming ``flag``).
    """
    if isinstance(base, str) and (base in bases or student_checkpoint(base).is_file()):
        return base
    raise ValueError(f"{flag} must be one of {', '.join(bases)} or a BC/DAgger checkpoint (a .pt file or a "
                     f"folder with model.pt), got {base!r}")


def read_residual_meta(path, bases=RESIDUAL_BASES) -> dict:
    """``{"base": str, "scale": float}`` of a ``residual.json``.

    :param bases: the allowed bases.
    :raises ValueError: unreadable, not an object, or a bad base / scale (naming the file).
    """
    doc = read_json_object(path)
    base = check_residual_base(f"{path}: base", doc.get("base"), bases)
    scale = doc.get("scale", 0.3)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale < 0:
        raise ValueError(f"{path}: scale must be a finite number >= 0, got {scale!r}")
    return {"base": base, "scale": float(scale)}


def find_residual_meta(checkpoint) -> Path | None:
    """The ``residual.json`` of a residual model: in its folder, else the parent folder."""
    for d in _run_folders(checkpoint):
        if (d / "residual.json").is_file():
            return d / "residual.json"
    return None


def infer_kind(checkpoint) -> str:
    """Policy kind of a checkpoint: ``bc`` / ``dagger`` for a ``.pt`` (``dagger`` when its
    ``config.json`` says so), and for a ``.zip`` ``residual`` when the run's ``config.json``
    says ``residual-ppo`` or a ``residual.json`` is beside it (or in the parent folder),
    else ``ppo``.

    :raises ValueError: an unreadable ``config.json`` on the way (naming it).
    """
    path = Path(checkpoint)
    _, cfg = find_run_config(path)
    algorithm = cfg.get("algorithm") if cfg else None
    if path.suffix != ".zip":
        return "dagger" if algorithm == "dagger" else "bc"
    if algorithm in ("ppo", "residual-ppo"):
        return "residual" if algorithm == "residual-ppo" else "ppo"
    return "residual" if find_residual_meta(path) is not None else "ppo"


def steps_from_name(path) -> int | None:
    """``N`` of a checkpoint named ``..._<N>_steps.zip``, else None."""
    m = re.search(r"_(\d+)_steps$", Path(path).stem)
    return int(m.group(1)) if m else None


# ============================================================================ SB3 zips
@dataclass
class SB3Archive:
    """What is read of an SB3 model zip, without unpickling anything.

    :param data: the plain JSON values of its ``data`` entry (the ``:serialized:``
        values, cloudpickles, are left out).
    :param policy: the ``policy.pth`` state dict.
    :param optimizer: the ``policy.optimizer.pth`` state dict, or None when it is absent
        or not loadable with ``weights_only=True``.
    """

    data: dict
    policy: dict
    optimizer: dict | None


def read_sb3_zip(path) -> SB3Archive:
    """Read an SB3 model zip with :mod:`zipfile` and ``torch.load(weights_only=True)``.

    :raises ValueError: not a zip, no ``policy.pth``, or a ``policy.pth`` that needs pickle
        (one line naming the file).
    """
    import torch

    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "policy.pth" not in names:
                raise ValueError(f"cannot load checkpoint {path}: it has no policy.pth")
            raw_policy = zf.read("policy.pth")
            raw_opt = zf.read("policy.optimizer.pth") if "policy.optimizer.pth" in names else None
            raw_data = zf.read("data") if "data" in names else b"{}"
    except ValueError:
        raise
    except Exception as exc:
        raise ValueError(f"cannot load checkpoint {path}: {_first_line(exc)}") from None
    try:
        policy = torch.load(io.BytesIO(raw_policy), map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ValueError(f"cannot load checkpoint {path}: its policy.pth is not a plain state dict "
                         f"({_first_line(exc)})") from None
    if not isinstance(policy, dict) or not all(isinstance(v, torch.Tensor) for v in policy.values()):
        raise ValueError(f"cannot load checkpoint {path}: its policy.pth is not a state dict of tensors")
    optimizer = None
    if raw_opt is not None:
        try:
            optimizer = torch.load(io.BytesIO(raw_opt), map_location="cpu", weights_only=True)
        except Exception:
            optimizer = None
    try:
        data = json.loads(raw_data.decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        data = {}
    if not isinstance(data, dict):
        data = {}
    data = {k: v for k, v in data.items() if not (isinstance(v, dict) and ":serialized:" in v)}
    return SB3Archive(data=data, policy=policy, optimizer=optimizer)


def net_arch_from_state_dict(state_dict: dict, path=None) -> tuple[dict, int, int]:
    """``(dict(pi=[...], vf=[...]), obs_dim, act_dim)`` of an SB3 ``MlpPolicy`` state dict.

    :raises ValueError: not an ``MlpPolicy`` (naming ``path``).
    """
    where = f"SB3 checkpoint {path}" if path is not None else "SB3 state dict"
    need = ("action_net.weight", "value_net.weight", "log_std")
    for key in need:
        if key not in state_dict:
            raise ValueError(f"{where} is not an SB3 MlpPolicy with a Gaussian action "
                             f"(no {key!r} in policy.pth)")
    arch = {}
    for name, prefix in (("pi", "mlp_extractor.policy_net."), ("vf", "mlp_extractor.value_net.")):
        layers = sorted((int(k[len(prefix):].split(".")[0]), v) for k, v in state_dict.items()
                        if k.startswith(prefix) and k.endswith(".weight"))
        arch[name] = [int(w.shape[0]) for _, w in layers]
    obs_dim = next((int(v.shape[1]) for k, v in sorted(state_dict.items())
                    if k == "mlp_extractor.policy_net.0.weight"), None)
    if obs_dim is None:  # no hidden layer
        obs_dim = int(state_dict["action_net.weight"].shape[1])
    return arch, obs_dim, int(state_dict["action_net.weight"].shape[0])


def build_actor_critic(state_dict: dict, observation_space=None, action_space=None, activation: str = "tanh",
                       path=None):
    """An SB3 ``ActorCriticPolicy`` (evaluation mode, CPU) with ``state_dict`` loaded.

    :param state_dict: ``policy.pth`` of the zip (:func:`read_sb3_zip`).
    :param observation_space: the env's (default: an unbounded ``Box`` of the state dict's size).
    :param action_space: the env's (default: ``Box(-1, 1)`` of the state dict's size).
    :param activation: ``"tanh"`` (SB3's default) or ``"relu"`` (``config.json``'s ``ppo.activation``).
    :param path: the zip, named in errors.
    :raises ValueError: the state dict does not fit the spaces (one line naming ``path``).
    """
    import torch
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy

    where = f"SB3 checkpoint {path}" if path is not None else "SB3 state dict"
    arch, obs_dim, act_dim = net_arch_from_state_dict(state_dict, path)
    if observation_space is None:
        observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
    if action_space is None:
        action_space = spaces.Box(-1.0, 1.0, shape=(act_dim,), dtype=np.float32)
    env_obs = int(np.prod(observation_space.shape))
    if env_obs != obs_dim:
        raise ValueError(f"{where} expects observations of size {obs_dim}, the env gives {env_obs} "
                         f"(a residual model has the env's size + 8: use --policy residual, or ppo for the other)")
    if int(np.prod(action_space.shape)) != act_dim:
        raise ValueError(f"{where} gives actions of size {act_dim}, the env takes {action_space.shape}")
    act_fn = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}.get(activation)
    if act_fn is None:
        raise ValueError(f"activation must be tanh or relu, got {activation!r}")
    policy = ActorCriticPolicy(observation_space, action_space, lambda _: 0.0, net_arch=arch, activation_fn=act_fn)
    try:
        policy.load_state_dict(state_dict)
    except RuntimeError as exc:
        raise ValueError(f"{where}: policy.pth does not fit an MlpPolicy of {arch}: {_first_line(exc)}") from None
    policy.set_training_mode(False)
    return policy


# ============================================================================ conversion
def main(argv: list[str] | None = None) -> int:
    """``python -m train.checkpoints OLD.pkl [...]``: write each trusted VecNormalize pickle
    as the ``.npz`` beside it (``X_vecnormalize.pkl`` → ``X_vecnormalize.npz``). Unpickles
    the files: only for files you trust."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or any(a.startswith("-") for a in argv):
        print("usage: python -m train.checkpoints OLD_vecnormalize.pkl [...] (unpickles: trusted files only)",
              file=sys.stderr)
        return 2
    for name in argv:
        src = Path(name)
        try:
            if not src.is_file():
                raise FileNotFoundError(f"not found: {src}")
            stats = _unpickle_vecnormalize(src)
        except (ValueError, FileNotFoundError) as exc:
            print(f"python -m train.checkpoints: error: {exc}", file=sys.stderr)
            return 2
        dst = src.with_suffix(".npz")
        stats.save(dst)
        print(f"{src} -> {dst}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

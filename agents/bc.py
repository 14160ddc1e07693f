"""Behaviour cloning and DAgger with the MPC expert as oracle (plain torch; the
``imitation`` library pins gymnasium 0.29, so it is not used)."""

from __future__ import annotations

import json
import math
import os
import pickle
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from envs.footstep.observation import OBS_SIZE, SCAN_GRID, SCAN_OFFSETS, SCAN_SPACING, TERRAIN_OBS_SIZE
from train.seeds import training_seeds

from .policies import BasePolicy, MPCExpert
from .scan import keep_inside, walkable_points

#: ``format`` entry of a :meth:`BCPolicy.save` file of one network
BC_FORMAT = "solostep-bc-v1"
#: ``format`` entry of an ensemble's file (:attr:`BCConfig.ensemble` > 1: the state-dict keys
#: are the members' under ``members.<i>.``); :meth:`BCPolicy.load` reads both formats
BC_FORMAT_ENSEMBLE = "solostep-bc-v2"
#: Largest accepted :attr:`BCConfig.ensemble`.
MAX_ENSEMBLE = 32
#: Accepted values of :attr:`BCConfig.head`.
HEADS = ("auto", "mlp", "heatmap")
#: Hidden widths per head when :attr:`BCConfig.hidden` is None.
_DEFAULT_HIDDEN = {"mlp": (256, 256), "heatmap": (128, 128)}

__all__ = ["BCConfig", "BCPolicy", "DAggerConfig", "dagger", "label_episode", "load_labels", "rollout_labels",
           "save_labels", "stack_labels"]


@dataclass
class BCConfig:
    """Hyper-parameters of behaviour cloning.

    :param hidden: hidden layer widths (default ``None``: two layers of 256 for the mlp head,
        two of 128 for the heatmap head's cell network, which runs once per scan cell).
    :param activation: ``"tanh"`` or ``"relu"`` (default tanh, as SB3's MLP policies).
    :param lr: Adam learning rate (default 1e-3).
    :param weight_decay: Adam weight decay (default 0).
    :param epochs: passes over the data (default 100).
    :param batch_size: minibatch size (default 256).
    :param masked_loss: compute the MSE only on the entries of the feet whose footholds the
        decision applies (``settable``; ignored entries are 0 in expert data) when the mask
        is given (default True).
    :param seed: torch seed of the initialisation and the minibatch order (default 0).
    :param head: ``"mlp"`` (one MLP ``obs → action``), ``"heatmap"`` (a foothold heatmap
        over each foot's height-scan grid, :class:`_FootholdHeatmap`; needs the terrain
        observation) or ``"auto"`` (default: heatmap when the observation has the height
        scan, mlp on flat ground). The policy stores the resolved head.
    :param action_scale: metres per action unit of the env the data comes from (its
        ``action_scale``; default 0.1, the env default). The heatmap head places its grid
        in action units with it; the mlp head ignores it.
    :param skip_off_grid: heatmap head: leave out of the loss each foot whose label lies
        beyond the scan grid by more than half a cell (default False; measured on the
        terrain suites: no gain, docs/results.md).
    :param ensemble: number of networks fitted on the same data, member ``i`` with the seed
        ``seed + i`` (its initialisation and minibatch order), in 1..:data:`MAX_ENSEMBLE`
        (default 1: one network). The policy acts on the members' mean: the heatmap head
        averages their cell logits (the argmax of the mean) and their corrections, the mlp
        head their actions (:class:`_Ensemble`).
    :param edge_margin: heatmap head, decode only: keep each landing this far (m) inside
        the outermost walkable scan points of its stone, per axis, where a pit point lies
        beyond them (the edge is between the two, on average half a spacing out), or at the
        middle of a run too short for it (:func:`agents.scan.keep_inside`; default 0: off). In
        [0, ``SCAN_SPACING``]. The mlp head ignores it.
    :param walkable_cells: heatmap head, decode only: choose the best cell among those whose
        scan point is walkable, when the foot's scan shows one (default False: the best cell
        of all). Without it a student facing a scan of few walkable points can pick a pit
        cell at the scan's border and correct outward, towards a stone it cannot see; the
        expert's labels do that in under 1 % of landings (docs/results.md). The mlp head
        ignores it.
    """

    hidden: tuple | None = None
    activation: str = "tanh"
    lr: float = 1e-3
    weight_decay: float = 0.0
    epochs: int = 100
    batch_size: int = 256
    masked_loss: bool = True
    seed: int = 0
    head: str = "auto"
    action_scale: float = 0.1
    skip_off_grid: bool = False
    ensemble: int = 1
    edge_margin: float = 0.0
    walkable_cells: bool = False

    def __post_init__(self):
        if self.hidden is not None:
            self.hidden = tuple(int(h) for h in self.hidden)
        if self.activation not in ("tanh", "relu"):
            raise ValueError(f"activation must be 'tanh' or 'relu', got {self.activation!r}")
        if self.head not in HEADS:
            raise ValueError(f"head must be one of {', '.join(map(repr, HEADS))}, got {self.head!r}")
        if not (isinstance(self.action_scale, (int, float)) and 0.0 < self.action_scale <= 0.5):
            raise ValueError(f"action_scale must be a number in (0, 0.5] (m), got {self.action_scale!r}")
        if (not isinstance(self.ensemble, int) or isinstance(self.ensemble, bool)
                or not 1 <= self.ensemble <= MAX_ENSEMBLE):
            raise ValueError(f"ensemble must be an integer in [1, {MAX_ENSEMBLE}], got {self.ensemble!r}")
        if not (isinstance(self.edge_margin, (int, float)) and not isinstance(self.edge_margin, bool)
                and 0.0 <= self.edge_margin <= SCAN_SPACING):
            raise ValueError(f"edge_margin must be a number in [0, {SCAN_SPACING:g}] (m), got {self.edge_margin!r}")
        if not isinstance(self.walkable_cells, bool):
            raise ValueError(f"walkable_cells must be True or False, got {self.walkable_cells!r}")
        if self.epochs < 0 or self.batch_size < 1 or not self.lr > 0:
            raise ValueError("epochs must be >= 0, batch_size >= 1 and lr > 0")

    @classmethod
    def from_dict(cls, d: dict) -> "BCConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def _activation(name: str) -> type[nn.Module]:
    return nn.Tanh if name == "tanh" else nn.ReLU


def _mlp(sizes, activation: str) -> nn.Sequential:
    """Linear layers of ``sizes`` with ``activation`` between them (none after the last)."""
    layers = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(_activation(activation)())
    return nn.Sequential(*layers)


class _MLP(nn.Module):
    """``obs → action``; the loss is the (masked) MSE."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple, activation: str):
        super().__init__()
        self.net = _mlp((obs_dim, *hidden, act_dim), activation)
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net((obs - self.obs_mean) / self.obs_std)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """Per-entry weighted squared errors ``(B, 8)``."""
        return (self(obs) - actions) ** 2 * weights


#: Each heatmap cell sees the 3 × 3 scan points around it (outside the scan counts as a pit).
_PATCH = 3
#: Half-width of the scan grid (m): its outermost points' offset.
_SCAN_REACH = float(np.abs(SCAN_OFFSETS).max())




class _FootholdHeatmap(nn.Module):
    """A foothold heatmap per foot over the points of its height scan (the grid of
    ``envs.footstep.observation.SCAN_OFFSETS`` around the nominal foothold).

    Regressing the offset (``_MLP``) averages the modes of a multi-modal choice (a stone
    on the left or on the right), and the average lands in the pit between them. Here one
    small network, shared by every cell of every foot, scores each grid cell ``k`` from
    the foot's embedding (normalised proprioception and the foot's one-hot), the cell's
    offset and the 3 × 3 scan patch around the cell, and predicts a fine correction
    ``r_k`` within the cell; the action is the best cell's offset plus its correction.
    Training: cross-entropy against a Gaussian soft target around the expert's offset
    (σ = half the scan spacing) plus the squared error of the nearest cell's corrected
    offset (in action units); with ``skip_off_grid`` a foot whose label lies beyond the grid
    by more than half a cell (3–4 % of the expert's landings on ``stones``) is left out.
    With ``edge_margin`` > 0 (m) the decode keeps the landing that far inside the walkable
    scan points of its stone (:func:`agents.scan.keep_inside`); with ``walkable_cells`` it chooses
    among the walkable cells only (when there is one). Training uses neither.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple, activation: str, action_scale: float,
                 skip_off_grid: bool = False, edge_margin: float = 0.0, walkable_cells: bool = False):
        super().__init__()
        self.skip_off_grid = bool(skip_off_grid)
        self.edge_margin = float(edge_margin)
        self.walkable_cells = bool(walkable_cells)
        if obs_dim != TERRAIN_OBS_SIZE or act_dim != 8:
            raise ValueError(f"the heatmap head needs the terrain observation ({TERRAIN_OBS_SIZE},) and 8 actions, "
                             f"got ({obs_dim},) and {act_dim}")
        self.action_scale = float(action_scale)
        embed = 64
        self.trunk = _mlp((OBS_SIZE + 4, hidden[0] if hidden else embed, embed), activation)
        self.trunk.append(_activation(activation)())
        self.cell = _mlp((embed + 2 + _PATCH ** 2, *hidden, 3), activation)
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        self.register_buffer("grid", torch.as_tensor(SCAN_OFFSETS / self.action_scale, dtype=torch.float32))

    def heatmap(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(logits (B, 4, G²), corrections (B, 4, G², 2))`` in action units."""
        B, G2 = obs.shape[0], SCAN_GRID ** 2
        proprio = (obs[:, :OBS_SIZE] - self.obs_mean[:OBS_SIZE]) / self.obs_std[:OBS_SIZE]
        feet = torch.eye(4, dtype=obs.dtype).expand(B, 4, 4)
        e = self.trunk(torch.cat([proprio[:, None].expand(B, 4, OBS_SIZE), feet], -1))        # (B, 4, embed)
        scan = obs[:, OBS_SIZE:].reshape(B * 4, 1, SCAN_GRID, SCAN_GRID)
        pad = _PATCH // 2
        patch = nn.functional.unfold(nn.functional.pad(scan, (pad,) * 4, value=-1.0), _PATCH)  # (B·4, 9, G²)
        patch = patch.transpose(1, 2).reshape(B, 4, G2, _PATCH ** 2)
        where = (self.grid * (self.action_scale / _SCAN_REACH)).expand(B, 4, G2, 2)           # in [-1, 1]
        out = self.cell(torch.cat([e[:, :, None].expand(B, 4, G2, e.shape[-1]), where, patch], -1))
        return out[..., 0], out[..., 1:] * (SCAN_SPACING / self.action_scale)

    @staticmethod
    def _pick(corrections: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        return corrections.gather(2, k[..., None, None].expand(*k.shape, 1, 2)).squeeze(2)

    def decode(self, obs: torch.Tensor, logits: torch.Tensor, corrections: torch.Tensor) -> torch.Tensor:
        """Actions ``(B, 8)``: the best cell's offset plus its correction (the best walkable
        cell with ``walkable_cells``), moved inside the walkable points by ``edge_margin``
        when it is > 0.

        :param obs: ``(B, obs_dim)`` observations (their height scan).
        :param logits: ``(B, 4, G²)`` cell logits.
        :param corrections: ``(B, 4, G², 2)`` corrections in action units.
        """
        walk = walkable_points(obs) if self.walkable_cells or self.edge_margin > 0 else None
        if self.walkable_cells:
            cells = walk.flatten(2)
            logits = logits.masked_fill(~cells & cells.any(-1, keepdim=True), -math.inf)
        k = logits.argmax(-1)
        p = self.grid[k] + self._pick(corrections, k)
        if self.edge_margin > 0:
            p = keep_inside(p, walk, k, self.edge_margin / self.action_scale, SCAN_SPACING / self.action_scale)
        return p.reshape(obs.shape[0], 8)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.decode(obs, *self.heatmap(obs))

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """Per-entry losses ``(B, 8)`` (each foot's loss on both of its entries, halved)."""
        logits, corr = self.heatmap(obs)
        y = actions.reshape(-1, 4, 2)
        d2 = ((self.grid - y[:, :, None]) ** 2).sum(-1) * self.action_scale ** 2      # (B, 4, G²), m²
        target = torch.softmax(-d2 / (2 * (SCAN_SPACING / 2) ** 2), -1)
        ce = -(target * torch.log_softmax(logits, -1)).sum(-1)
        k = d2.argmin(-1)
        se = ((self.grid[k] + self._pick(corr, k) - y) ** 2).sum(-1)
        loss = ce + se
        if self.skip_off_grid:   # a label beyond the grid is no cell's choice (the correction would span it)
            loss = loss * (y.abs().amax(-1) * self.action_scale <= _SCAN_REACH + SCAN_SPACING / 2).to(loss.dtype)
        return (loss / 2)[..., None].expand(-1, 4, 2).reshape(-1, 8) * weights


class _Ensemble(nn.Module):
    """The mean of ``members`` fitted on the same data (:attr:`BCConfig.ensemble`).

    Heatmap members: the cell logits and the corrections are averaged, and the action is the
    best cell of the mean logits plus the mean correction there (a cell that only one member
    likes does not win; the corrections of the chosen cell are averaged, not those of each
    member's own best cell). Mlp members: the actions are averaged. Each member keeps its own
    normalisation buffers (all set from the same data). Training is per member
    (:meth:`BCPolicy.fit`), so member ``i`` is the single network of seed ``seed + i``.
    """

    def __init__(self, members: list[nn.Module]):
        super().__init__()
        self.members = nn.ModuleList(members)

    def heatmap(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The members' mean ``(logits (B, 4, G²), corrections (B, 4, G², 2))``."""
        maps = [m.heatmap(obs) for m in self.members]
        return torch.stack([m[0] for m in maps]).mean(0), torch.stack([m[1] for m in maps]).mean(0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        first = self.members[0]
        if not isinstance(first, _FootholdHeatmap):
            return torch.stack([m(obs) for m in self.members]).mean(0)
        return first.decode(obs, *self.heatmap(obs))


class BCPolicy(BasePolicy):
    """Imitation policy ``obs → action`` with the observation normalisation stored in the
    model: an MLP on flat ground, a foothold heatmap over the height scan on a terrain
    (:attr:`BCConfig.head`).

    ``predict`` is SB3-compatible (single ``(67,)`` or batched ``(n, 67)``; actions clipped
    to ``[-1, 1]``). With :attr:`BCConfig.ensemble` > 1 the model is an :class:`_Ensemble`
    of that many networks (:attr:`members`). ``save(path)`` writes one data-only
    ``torch.save`` file with the weights, the normalisation and the config;
    ``BCPolicy.load(path)`` restores it exactly with ``torch.load(weights_only=True)`` (no
    code from the file runs).
    """

    def __init__(self, obs_dim: int, act_dim: int = 8, config: BCConfig | None = None):
        config = config or BCConfig()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        if config.head == "auto":
            config = replace(config, head="heatmap" if self.obs_dim == TERRAIN_OBS_SIZE else "mlp")
        if config.hidden is None:
            config = replace(config, hidden=_DEFAULT_HIDDEN[config.head])
        self.config = config
        members = [self._network(config.seed + i) for i in range(config.ensemble)]
        self.model = members[0] if len(members) == 1 else _Ensemble(members)
        self.model.eval()

    def _network(self, seed: int) -> nn.Module:
        """One network of the config's head, initialised from ``torch.manual_seed(seed)``."""
        cfg = self.config
        torch.manual_seed(seed)
        if cfg.head == "heatmap":
            return _FootholdHeatmap(self.obs_dim, self.act_dim, cfg.hidden, cfg.activation, cfg.action_scale,
                                    cfg.skip_off_grid, cfg.edge_margin, cfg.walkable_cells)
        return _MLP(self.obs_dim, self.act_dim, cfg.hidden, cfg.activation)

    @property
    def members(self) -> list[nn.Module]:
        """The fitted networks: ``[model]``, or an ensemble's members in seed order."""
        return list(self.model.members) if isinstance(self.model, _Ensemble) else [self.model]

    # ------------------------------------------------------------------ acting
    def _act(self, obs, single):
        with torch.no_grad():
            out = self.model(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        return np.clip(out, -1.0, 1.0)

    # ------------------------------------------------------------------ training
    def set_normalization(self, obs: np.ndarray) -> None:
        obs = np.asarray(obs, dtype=np.float64)
        mean = obs.mean(axis=0)
        std = obs.std(axis=0)
        std = np.where(std < 1e-6, 1.0, std)   # constant entries (e.g. flags) pass through
        for net in self.members:
            net.obs_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
            net.obs_std.copy_(torch.as_tensor(std, dtype=torch.float32))

    def fit(self, obs, actions, mask=None, writer=None, progress: bool = False, tag: str = "bc",
            global_step0: int = 0) -> list[float]:
        """Fit on ``(obs (M, 67), actions (M, 8))`` with optional ``mask (M, 4)`` or ``(M, 8)``
        of applied entries; recomputes the normalisation. Returns the per-epoch losses."""
        cfg = self.config
        obs = np.asarray(obs, dtype=np.float32)
        actions = np.clip(np.asarray(actions, dtype=np.float32), -1.0, 1.0)
        if obs.ndim != 2 or actions.shape != (obs.shape[0], self.act_dim) or obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs {obs.shape} / actions {actions.shape} do not match "
                             f"({self.obs_dim}, {self.act_dim})")
        if len(obs) == 0:
            raise ValueError("no training samples")
        if mask is not None and cfg.masked_loss:
            m = np.asarray(mask, dtype=np.float32)
            if m.shape[1] == 4:
                m = np.repeat(m, 2, axis=1)
        else:
            m = np.ones_like(actions)
        self.set_normalization(obs)
        X, Y, W = (torch.as_tensor(a) for a in (obs, actions, m))
        nets = self.members
        per_member = []
        for i, net in enumerate(nets):
            name = tag if len(nets) == 1 else f"{tag}/member{i}"
            per_member.append(self._fit_network(net, X, Y, W, cfg.seed + i, writer, progress, name, global_step0))
        self.model.eval()
        losses = np.mean(per_member, axis=0).tolist() if cfg.epochs else []
        if writer is not None and len(nets) > 1:
            for epoch, value in enumerate(losses):
                writer.add_scalar(f"{tag}/loss", value, global_step0 + epoch)
        return losses

    def _fit_network(self, net: nn.Module, X: torch.Tensor, Y: torch.Tensor, W: torch.Tensor, seed: int,
                     writer=None, progress: bool = False, tag: str = "bc", global_step0: int = 0) -> list[float]:
        """Adam on one network's weighted loss, minibatches drawn from ``torch.Generator``
        seeded with ``seed``.

        :param net: a :class:`_MLP` or :class:`_FootholdHeatmap` (normalisation already set).
        :param X: observations ``(M, obs_dim)``.
        :param Y: actions ``(M, 8)``, clipped to [-1, 1].
        :param W: per-entry weights ``(M, 8)`` (the mask).
        :param seed: the minibatch order's seed.
        :param writer: optional TensorBoard writer (``{tag}/loss`` per epoch).
        :param progress: a tqdm bar per epoch.
        :param tag: the bar's and the scalar's name.
        :param global_step0: the first epoch's TensorBoard step.
        :returns: the per-epoch mean loss per weighted entry.
        """
        cfg = self.config
        gen = torch.Generator().manual_seed(seed)
        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        losses = []
        it = range(cfg.epochs)
        if progress:
            from tqdm import tqdm
            it = tqdm(it, desc=tag, unit="epoch")
        net.train()
        for epoch in it:
            perm = torch.randperm(len(X), generator=gen)
            total, count = 0.0, 0.0
            for start in range(0, len(X), cfg.batch_size):
                idx = perm[start:start + cfg.batch_size]
                w = W[idx]
                err = net.loss(X[idx], Y[idx], w)
                loss = err.sum() / w.sum().clamp(min=1.0)
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(err.detach().sum())
                count += float(w.sum())
            losses.append(total / max(count, 1.0))
            if writer is not None:
                writer.add_scalar(f"{tag}/loss", losses[-1], global_step0 + epoch)
            if progress:
                it.set_postfix(loss=f"{losses[-1]:.4g}")
        net.eval()
        return losses

    # ------------------------------------------------------------------ persistence
    def save(self, path) -> None:
        """Write the weights, the normalisation and the config to ``path`` as data only
        (tensors, ints, strings, lists, dicts): it loads with ``torch.load(weights_only=True)``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        config = json.loads(json.dumps(asdict(self.config)))  # plain lists/numbers/strings
        fmt = BC_FORMAT if self.config.ensemble == 1 else BC_FORMAT_ENSEMBLE
        torch.save({"format": fmt, "obs_dim": self.obs_dim, "act_dim": self.act_dim,
                    "config": config, "state_dict": self.model.state_dict()}, path)

    @classmethod
    def load(cls, path, trust: bool = False) -> "BCPolicy":
        """Restore a :meth:`save` file with ``torch.load(weights_only=True)``: loading never
        runs code from the file.

        :param path: the ``model.pt``.
        :param trust: allow a checkpoint that needs full unpickling (an old or foreign file;
            unpickling can run arbitrary code, so only for files you trust).
        :raises FileNotFoundError: no such file.
        :raises ValueError: unreadable, needs pickle (without ``trust``), or a missing or
            malformed entry (the message names the file and the entry).
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"BC checkpoint not found: {path}")
        try:
            blob = torch.load(path, map_location="cpu", weights_only=not trust)
        except pickle.UnpicklingError as exc:
            if trust:
                raise ValueError(f"cannot read BC checkpoint {path}: {_first_line(exc)}") from None
            raise ValueError(f"BC checkpoint {path} is not data-only (loading it would unpickle objects, "
                             f"which can run code); re-save it with BCPolicy.save, or pass "
                             f"--trust-checkpoint (trust=True) if you trust the file") from None
        except Exception as exc:
            raise ValueError(f"cannot read BC checkpoint {path}: {_first_line(exc)}") from None
        if not isinstance(blob, dict) or blob.get("format") not in (BC_FORMAT, BC_FORMAT_ENSEMBLE):
            raise ValueError(f"{path} is not a solostep BC checkpoint (no format {BC_FORMAT!r} "
                             f"or {BC_FORMAT_ENSEMBLE!r})")
        for key, kind in (("obs_dim", int), ("act_dim", int), ("config", dict), ("state_dict", dict)):
            if key not in blob:
                raise ValueError(f"BC checkpoint {path} lacks the key {key!r}")
            if not isinstance(blob[key], kind) or (kind is int and (isinstance(blob[key], bool) or blob[key] < 1)):
                raise ValueError(f"BC checkpoint {path}: {key!r} must be a{'' if kind is dict else ' positive'} "
                                 f"{kind.__name__}, got {blob[key]!r:.60}")
        try:
            # files written before the heatmap head existed are mlp policies whatever their obs_dim
            pol = cls(blob["obs_dim"], blob["act_dim"], BCConfig.from_dict({"head": "mlp", **blob["config"]}))
            if (blob["format"] == BC_FORMAT_ENSEMBLE) != (pol.config.ensemble > 1):
                raise ValueError(f"format {blob['format']!r} does not match ensemble={pol.config.ensemble}")
            pol.model.load_state_dict(blob["state_dict"])
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"BC checkpoint {path}: bad config or weights: {_first_line(exc)}") from None
        pol.model.eval()
        return pol


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# ============================================================================== DAgger
@dataclass
class DAggerConfig:
    """Hyper-parameters of DAgger.

    :param iterations: learner rollouts + relabel + retrain rounds (default 4).
    :param episodes_per_iteration: episodes rolled out per round (default 5).
    :param beta0: probability of executing the expert's action in round 0 (default 1.0:
        the first round is expert data when no initial dataset is given).
    :param beta_decay: ``β_i = beta0 · beta_decay**i`` (default 0.5); per decision the expert
        acts with probability β_i, the learner otherwise; the expert labels every state.
    :param seed: seed of the episodes (round r, episode e resets with the training seed
        ``training_seed(seed + r·episodes + e)`` of :mod:`train.seeds`, never an evaluation
        seed), the mixing draws (each episode's own generator, seeded with ``(seed, reset
        seed)``) and the BC fits (default 0).
    :param bc: the :class:`BCConfig` of every retraining (from scratch each round).
    """

    iterations: int = 4
    episodes_per_iteration: int = 5
    beta0: float = 1.0
    beta_decay: float = 0.5
    seed: int = 0
    bc: BCConfig = field(default_factory=BCConfig)

    def __post_init__(self):
        if isinstance(self.bc, dict):
            self.bc = BCConfig.from_dict(self.bc)
        if self.iterations < 1 or self.episodes_per_iteration < 1:
            raise ValueError("iterations and episodes_per_iteration must be >= 1")
        if not 0.0 <= self.beta0 <= 1.0 or not 0.0 <= self.beta_decay <= 1.0:
            raise ValueError("beta0 and beta_decay must be in [0, 1]")

    def beta(self, i: int) -> float:
        return float(self.beta0 * self.beta_decay ** i)


def label_episode(env, expert, learner, beta: float, seed: int, mix_seed: int = 0):
    """One episode of the β-mixture on ``env`` from ``reset(seed=seed)``; the expert labels
    every visited state.

    Per decision the expert's action is executed with probability ``beta`` (always when
    ``learner`` is None), the learner's otherwise; the draws come from a generator seeded
    with ``(mix_seed, seed)``, so the episode depends on its seed alone, not on the episodes
    run before it (local and Ray rollouts give the same labels).

    :returns: ``obs (n, 67)``, ``labels (n, 8)``, ``masks (n, 4)`` and ``(seed, n, fell)``.
    """
    rng = np.random.default_rng([int(mix_seed), int(seed)])
    O, A, K = [], [], []
    obs, info = env.reset(seed=int(seed))
    n, fell = 0, False
    while True:
        a_exp, _ = expert.predict(obs)
        O.append(np.asarray(obs, dtype=np.float32))
        A.append(a_exp)
        K.append(np.asarray(expert.last_record["settable"], dtype=bool))
        if learner is None or rng.random() < beta:
            a = a_exp
        else:
            a, _ = learner.predict(obs)
        obs, _, term, trunc, info = env.step(a)
        n += 1
        if term or trunc:
            fell = bool(term)
            break
    return np.array(O), np.array(A), np.array(K), (int(seed), n, fell)


def stack_labels(episodes) -> tuple:
    """:func:`label_episode` results (in seed order) → ``obs``, ``labels``, ``masks`` of all
    their steps and the list of ``(seed, decisions, fell)``."""
    episodes = list(episodes)
    return (np.concatenate([e[0] for e in episodes]), np.concatenate([e[1] for e in episodes]),
            np.concatenate([e[2] for e in episodes]), [e[3] for e in episodes])


def rollout_labels(env, expert, learner, beta: float, seeds, mix_seed: int = 0,
                   progress: bool = False, desc: str = "rollouts"):
    """:func:`label_episode` for each of ``seeds`` in turn on ``env``, stacked
    (:func:`stack_labels`): ``obs (M, 67)``, ``labels (M, 8)``, ``masks (M, 4)`` and the
    per-episode ``(seed, decisions, fell)``."""
    if progress:
        from tqdm import tqdm
        seeds = tqdm(list(seeds), desc=desc, unit="ep")
    return stack_labels(label_episode(env, expert, learner, beta, seed, mix_seed) for seed in seeds)


def save_labels(path, obs: np.ndarray, actions: np.ndarray, masks: np.ndarray) -> None:
    """Write expert-labelled data to ``path`` (npz: ``obs``, ``actions``, ``masks``)
    atomically: a temporary file is renamed over the old one, so an interrupted write
    leaves the previous file intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, obs=obs, actions=actions, masks=masks)
    os.replace(tmp, path)


def load_labels(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a :func:`save_labels` file back as ``(obs, actions, masks)`` (numpy arrays only:
    ``allow_pickle=False``, so no code from the file runs).

    :raises FileNotFoundError: no such file.
    :raises ValueError: unreadable, or an array missing or of inconsistent shape (named).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"labels file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in ("obs", "actions", "masks") if key in data}
    except Exception as exc:
        raise ValueError(f"cannot read labels file {path}: {_first_line(exc)}") from None
    for key in ("obs", "actions", "masks"):
        if key not in arrays:
            raise ValueError(f"labels file {path} lacks the array {key!r}")
    obs, actions, masks = arrays["obs"], arrays["actions"], arrays["masks"]
    n = len(obs)
    if obs.ndim != 2 or actions.shape != (n, 8) or masks.shape != (n, 4):
        raise ValueError(f"labels file {path}: obs (n, d), actions (n, 8) and masks (n, 4) expected, got "
                         f"{obs.shape}, {actions.shape}, {masks.shape}")
    return obs.astype(np.float32), actions.astype(np.float32), masks.astype(bool)


def dagger(env, expert=None, config: DAggerConfig | None = None, initial=None, writer=None,
           progress: bool = False, log=None, labels_path=None, rollout=None):
    """DAgger (Ross et al. 2011) with the MPC expert as oracle.

    :param env: a single footstep env (the expert is built on it if ``expert`` is None).
    :param expert: an :class:`agents.policies.MPCExpert` on ``env``.
    :param config: :class:`DAggerConfig`.
    :param initial: optional ``(obs, actions, masks)`` expert data aggregated before round 0.
    :param writer: optional TensorBoard ``SummaryWriter``.
    :param labels_path: optional ``.npz`` path; the aggregated labels (expert queries are the
        costly part) are written there after every round (:func:`save_labels`), so an
        interrupted run keeps them.
    :param rollout: ``rollout(learner, beta, seeds, desc) -> (obs, labels, masks, episodes)``,
        a round's rollouts (default :func:`rollout_labels` on ``env``, one after the other;
        ``solostep train dagger --backend ray`` runs :func:`label_episode` as Ray tasks).
    :returns: ``(learner BCPolicy, history list of per-round dicts)``.
    """
    cfg = config or DAggerConfig()
    expert = expert if expert is not None else MPCExpert(env)
    obs_dim = env.observation_space.shape[0]
    O = [] if initial is None else [np.asarray(initial[0], dtype=np.float32)]
    A = [] if initial is None else [np.asarray(initial[1], dtype=np.float32)]
    K = [] if initial is None else [np.asarray(initial[2], dtype=bool)]
    learner = None
    if initial is not None and len(initial[0]):
        learner = BCPolicy(obs_dim, 8, cfg.bc)
        learner.fit(O[0], A[0], K[0])
    history = []
    for i in range(cfg.iterations):
        beta = cfg.beta(i) if learner is not None else 1.0
        seeds = list(training_seeds(cfg.seed + i * cfg.episodes_per_iteration, cfg.episodes_per_iteration))
        desc = f"dagger/iter{i} rollouts (beta {beta:.3g})"
        if rollout is None:
            o, a, k, eps = rollout_labels(env, expert, learner, beta, seeds, cfg.seed, progress=progress, desc=desc)
        else:
            o, a, k, eps = rollout(learner, beta, seeds, desc)
        O.append(o), A.append(a), K.append(k)
        obs_all, act_all, mask_all = np.concatenate(O), np.concatenate(A), np.concatenate(K)
        if labels_path is not None:
            save_labels(labels_path, obs_all, act_all, mask_all)
        learner = BCPolicy(obs_dim, 8, cfg.bc)
        losses = learner.fit(obs_all, act_all, mask_all, writer=writer, progress=progress,
                             tag=f"dagger/iter{i}")
        falls = sum(f for _, _, f in eps)
        rec = {"iteration": i, "beta": beta, "episodes": len(eps), "falls": int(falls),
               "labels": int(len(obs_all)), "final_loss": float(losses[-1]) if losses else math.nan}
        history.append(rec)
        if writer is not None:
            writer.add_scalar("dagger/labels", rec["labels"], i)
            writer.add_scalar("dagger/rollout_fall_rate", falls / len(eps), i)
            writer.add_scalar("dagger/beta", beta, i)
        if log is not None:
            log(json.dumps(rec))
    return learner, history

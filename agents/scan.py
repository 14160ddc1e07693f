"""The height scan's walkable points as the learned and hand-written terrain policies read
them: which scan points are on a stone, the walkable run through a point, and the decode that
keeps a landing a margin inside its stone (``BCConfig.edge_margin``, ``ScanSnapPolicy``)."""

from __future__ import annotations

import math

import torch

from envs.footstep.observation import OBS_SIZE, SCAN_GRID

__all__ = ["keep_inside", "walkable_points", "walkable_run"]


def walkable_points(obs):
    """``(B, 4, G, G)`` bool: the walkable points of each foot's height scan in ``obs``
    (``(B, TERRAIN_OBS_SIZE)``, numpy or torch), x-major (0 on a top, −1 in a pit)."""
    return obs[:, OBS_SIZE:].reshape(-1, 4, SCAN_GRID, SCAN_GRID) > -0.5


def walkable_run(line: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The first and last index of the walkable run through index ``c`` of each scan line.

    :param line: ``(..., G)`` bool, the walkable points of one row or column of a scan.
    :param c: ``(...)`` long, an index into it (a walkable point).
    :returns: ``(lo, hi)``, both ``(...)`` long: ``line[lo..hi]`` is walkable, and
        ``lo - 1``, ``hi + 1`` are pit points or lie outside the scan.
    """
    G = line.shape[-1]
    lo, hi = c.clone(), c.clone()
    for _ in range(G - 1):
        lo = lo - ((lo > 0) & line.gather(-1, (lo - 1).clamp(min=0)[..., None]).squeeze(-1)).long()
        hi = hi + ((hi < G - 1) & line.gather(-1, (hi + 1).clamp(max=G - 1)[..., None]).squeeze(-1)).long()
    return lo, hi


def keep_inside(p: torch.Tensor, walk: torch.Tensor, k: torch.Tensor, margin: float, spacing: float) -> torch.Tensor:
    """Move each landing at least ``margin`` inside the walkable scan points of its cell's
    stone, per axis (the edge-margin decode, :attr:`BCConfig.edge_margin`).

    Along x, the run of walkable points through the chosen cell's row is ``[x_lo, x_hi]``;
    where a pit point lies beyond ``x_lo`` (the edge is between them, on average half a
    spacing out), the landing's x is kept ``≥ x_lo + margin``, and likewise below
    ``x_hi - margin``; a run end at the scan's border bounds nothing. A run too short for
    both bounds puts x at its middle. The same along y. A chosen cell in a pit is left as it is.

    :param p: ``(B, 4, 2)`` landings (grid units: the ``grid`` buffer's).
    :param walk: ``(B, 4, G, G)`` bool walkable scan points, x-major (``[..., i, j]`` is ``(x_i, y_j)``).
    :param k: ``(B, 4)`` chosen cells, ``k = i·G + j``.
    :param margin: in the units of ``p``.
    :param spacing: the scan spacing in the units of ``p``.
    :returns: ``(B, 4, 2)`` landings.
    """
    B, F, G, _ = walk.shape
    i, j = k // G, k % G
    rows = walk.gather(3, j[..., None, None].expand(B, F, G, 1)).squeeze(-1)   # (B, 4, G) along x at y_j
    cols = walk.gather(2, i[..., None, None].expand(B, F, 1, G)).squeeze(2)    # (B, 4, G) along y at x_i
    on = rows.gather(-1, i[..., None]).squeeze(-1)

    def at(n: torch.Tensor) -> torch.Tensor:   # a scan index's coordinate
        return (n.to(p.dtype) - (G - 1) / 2) * spacing

    out = []
    for axis, (line, c) in enumerate(((rows, i), (cols, j))):
        lo, hi = walkable_run(line, c)
        lower = torch.where(lo > 0, at(lo) + margin, torch.full_like(p[..., axis], -math.inf))
        upper = torch.where(hi < G - 1, at(hi) - margin, torch.full_like(p[..., axis], math.inf))
        short = lower > upper
        middle = (at(lo) + at(hi)) / 2
        lower, upper = torch.where(short, middle, lower), torch.where(short, middle, upper)
        out.append(torch.where(on, torch.minimum(torch.maximum(p[..., axis], lower), upper), p[..., axis]))
    return torch.stack(out, -1)

"""Seeded terrains for footstep placement: flat ground, stepping stones and gaps.

One :class:`Terrain` object serves the simulator (:meth:`Terrain.build` puts its collision
body into a PyBullet client), the planners (:attr:`Terrain.regions`,
:meth:`Terrain.regions_near`, :meth:`Terrain.halfspaces`: the walkable convex polygons of
``docs/formulation.md`` §11), sensing (:meth:`Terrain.height_at`, which agrees with
PyBullet's ray tests) and plots (:meth:`Terrain.draw`). Build one with
:func:`make_terrain`; it is a pure function of ``(kind, difficulty, seed)``.

Geometry. Every walkable surface is an axis-aligned rectangle with its top at z = 0; between
them are pits whose floor is at z = −:data:`PIT_DEPTH`. The robot starts on a solid platform
around the origin (:data:`PLATFORM_HALF`), the terrain fills the field
:data:`FIELD_X` × :data:`FIELD_Y` around it (8 m × 6 m: a 10 s episode at 0.5 m/s forward,
and the sideways drift of a curved walk); beyond the field is pit floor.

* ``"flat"``: today's ground. No regions (``regions``, ``regions_near`` and ``halfspaces``
  return ``None``: the planners' "no foothold constraint"), ``height_at`` is 0 everywhere,
  ``build`` adds nothing (the simulator keeps its infinite plane), ``draw`` draws nothing.
* ``"stones"``: square stones on a grid, one at each grid site whose centre lies in the
  field, each moved by a uniform position jitter. The platform takes the place of a block
  of grid sites (it is grown from :data:`PLATFORM_HALF` to fill whole sites: 0.73–0.98 m
  a side), so one gap separates it from the grid on all four sides and the layout is
  symmetric about both axes before the jitter.
* ``"gaps"``: strips across the walking direction (full field width), separated by pits,
  laid forward from the platform's front edge and backward from its rear edge; each strip
  depth and gap width gets its own uniform jitter. The platform spans the field width.

Difficulty ``d`` in [0, 1] interpolates linearly between the two ends of each range (the
constants ``STONE_SIDE``, ``STONE_GAP``, ``STONE_JITTER``, ``STRIP_DEPTH``, ``STRIP_GAP``,
``STRIP_JITTER``; re-calibrate there). Sizes in metres; the Solo-12 foot is a sphere of
radius 0.0171 m, a step reaches ~0.2 m, a trot step at 0.2–0.5 m/s is ~0.03–0.08 m:

========  ================================  =======  =======  =======
kind      quantity (m)                      d = 0    d = 0.5  d = 1
========  ================================  =======  =======  =======
stones    stone side                        0.20     0.155    0.11
stones    gap between neighbours            0.02     0.055    0.09
stones    position jitter (±, x and y)      0        0.01     0.02
gaps      strip depth along x               0.30     0.20     0.10
gaps      gap width along x                 0.03     0.09     0.15
gaps      jitter (±) of each depth, width   0        0.01     0.02
========  ================================  =======  =======  =======

The jitter stays below half the gap (neighbouring stones never touch or overlap) and the
widest gap (0.15 m at d = 1, the strips') below a step's reach. The stone sizes are calibrated
for the suites' U(0.3, 0.7) (see ``docs/results.md``): at 0.08 m stones with 0.12 m gaps (the
first d = 1) no foothold the leg reaches lay on a stone once shrunk by the planner's 4 cm
margin, and the expert fell from d ≈ 0.6 on.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import pybullet as p

from envs.validation import check_scalar

__all__ = [
    "FIELD_X",
    "FIELD_Y",
    "KINDS",
    "PIT_DEPTH",
    "PLATFORM_HALF",
    "Terrain",
    "TerrainParams",
    "make_terrain",
    "terrain_params",
]

#: Terrain kinds accepted by :func:`make_terrain`.
KINDS = ("flat", "stones", "gaps")

#: Depth (m) of the pit floor below the walkable tops (z = 0): a missed foot drops the base
#: below the fall height (standing base height ≈ 0.24 m).
PIT_DEPTH = 0.25
#: Smallest half sizes (x, y) of the start platform centred at the origin: the standing feet
#: are at (±0.195, ±0.147), so 0.2 m of margin ahead/behind and ~0.2 m sideways.
PLATFORM_HALF = (0.40, 0.35)
#: x and y extent (m) of the field the terrain fills; outside it is pit floor. Forward: a
#: 10 s episode at 0.5 m/s. Sideways: the terrain suites' commands (vy ±0.05 m/s, wz
#: ±0.1 rad/s) curve a 10 s walk at 0.5 m/s up to 2.3 m + 0.5 m off its start line (at
#: ±1 m the expert walked off the field's side into the pit floor).
FIELD_X = (-1.0, 7.0)
FIELD_Y = (-3.0, 3.0)
#: Half size (m) of the pit floor square (the robot never gets that far).
FLOOR_HALF = 50.0

#: (value at d = 0, value at d = 1) of each difficulty-dependent size, interpolated linearly.
STONE_SIDE = (0.20, 0.11)
STONE_GAP = (0.02, 0.09)
STONE_JITTER = (0.0, 0.02)
STRIP_DEPTH = (0.30, 0.10)
STRIP_GAP = (0.03, 0.15)
STRIP_JITTER = (0.0, 0.02)

#: Edge of the square cells of the lookup grid behind ``height_at`` and ``regions_near`` (m).
_CELL = 0.25
#: unit directions +x, −x, +y, −y (the order of the rays of Terrain.gap_width)
_AXES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
#: the two diagonals, each both ways (opposite rays in pairs): across a crossing of two pit
#: channels the rays along x and y run down the channels, the diagonal ones cross it
_DIAGONALS = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]]) / math.sqrt(2.0)


@dataclass(frozen=True, slots=True)
class TerrainParams:
    """The sizes a difficulty stands for (m), see the table of :mod:`envs.terrain`."""

    stone_side: float  #: side of a square stone
    stone_gap: float  #: gap between neighbouring stones (before jitter)
    stone_jitter: float  #: ± uniform jitter of each stone's x and y
    strip_depth: float  #: strip depth along x (before jitter)
    strip_gap: float  #: gap between strips along x (before jitter)
    strip_jitter: float  #: ± uniform jitter of each strip depth and gap width


def _lerp(ends: tuple[float, float], d: float) -> float:
    return ends[0] + (ends[1] - ends[0]) * d


def terrain_params(difficulty: float) -> TerrainParams:
    """The sizes of difficulty ``difficulty`` (monotone, linear between the table's ends).

    :param difficulty: finite number in [0, 1].
    """
    d = check_scalar("difficulty", difficulty, 0.0, 1.0)
    return TerrainParams(_lerp(STONE_SIDE, d), _lerp(STONE_GAP, d), _lerp(STONE_JITTER, d),
                         _lerp(STRIP_DEPTH, d), _lerp(STRIP_GAP, d), _lerp(STRIP_JITTER, d))


def make_terrain(kind: str = "flat", difficulty: float = 0.0, seed: int = 0) -> "Terrain":
    """The terrain ``kind`` of difficulty ``difficulty`` drawn with ``seed``.

    :param kind: ``"flat"``, ``"stones"`` or ``"gaps"``.
    :param difficulty: finite number in [0, 1] (see the module's table; ignored by flat).
    :param seed: non-negative integer seeding a ``numpy.random.Generator``.
    :raises ValueError: on an unknown kind, a difficulty outside [0, 1] or NaN, a bad seed.
    """
    return Terrain(kind, difficulty, seed)


def _check_seed(seed) -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _rect_vertices(rects: np.ndarray) -> np.ndarray:
    """(R, 4, 2) counter-clockwise corners of rectangles ``[xmin, ymin, xmax, ymax]``."""
    x0, y0, x1, y1 = rects.T
    return np.stack([np.c_[x0, y0], np.c_[x1, y0], np.c_[x1, y1], np.c_[x0, y1]], axis=1)


def _stone_platform_half(par: TerrainParams) -> np.ndarray:
    """Platform half sizes for stones: at least :data:`PLATFORM_HALF`, grown so that the
    platform plus one gap on each side spans a whole number of grid pitches, which puts one
    gap between the platform and the grid on all four sides."""
    pitch = par.stone_side + par.stone_gap
    edge = par.stone_gap + par.stone_side / 2  # platform edge → centre of the first site
    sites = np.ceil((2 * (np.asarray(PLATFORM_HALF) + edge)) / pitch - 1e-9)
    return sites * pitch / 2 - edge


def _stone_rects(par: TerrainParams, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(stones, platform half sizes) of a stones terrain."""
    side, gap = par.stone_side, par.stone_gap
    pitch = side + gap
    px, py = _stone_platform_half(par)
    # The grid sites one gap off the platform's edges; symmetric about both axes.
    x_first = px + gap + side / 2
    y_first = py + gap + side / 2
    # Every grid site whose centre lies in the field (a stone may stick out by half a side).
    # (1e-9: a centre exactly on the field's edge counts as inside despite rounding.)
    kx = np.arange(math.ceil((FIELD_X[0] - x_first) / pitch - 1e-9),
                   math.floor((FIELD_X[1] - x_first) / pitch + 1e-9) + 1)
    ky = np.arange(math.ceil((FIELD_Y[0] - y_first) / pitch - 1e-9),
                   math.floor((FIELD_Y[1] - y_first) / pitch + 1e-9) + 1)
    cx, cy = np.meshgrid(x_first + kx * pitch, y_first + ky * pitch, indexing="ij")
    sites = np.c_[cx.ravel(), cy.ravel()]
    # Drawn for every grid site (kept or not) so the draws do not depend on the filtering.
    jitter = rng.uniform(-par.stone_jitter, par.stone_jitter, sites.shape)
    outside_platform = np.any(np.abs(sites) > np.array([px, py]), axis=1)
    centers = (sites + jitter)[outside_platform]
    half = side / 2
    return np.c_[centers - half, centers + half], np.array([px, py])


def _strip_rects(par: TerrainParams, rng: np.random.Generator) -> np.ndarray:
    px = PLATFORM_HALF[0]
    n_max = int(math.ceil(max(FIELD_X[1] - px, -FIELD_X[0] - px) / (par.strip_depth + par.strip_gap
                                                                         - 2 * par.strip_jitter))) + 1
    rects = []
    for direction, start, end in ((1.0, px, FIELD_X[1]), (-1.0, px, -FIELD_X[0])):
        gaps = par.strip_gap + rng.uniform(-par.strip_jitter, par.strip_jitter, n_max)
        depths = par.strip_depth + rng.uniform(-par.strip_jitter, par.strip_jitter, n_max)
        near = start + np.cumsum(gaps) + np.r_[0.0, np.cumsum(depths)[:-1]]  # edge nearer the platform
        far = near + depths
        keep = far <= end + 1e-9
        lo, hi = (near[keep], far[keep]) if direction > 0 else (-far[keep], -near[keep])
        rects.append(np.c_[lo, np.full(lo.size, FIELD_Y[0]), hi, np.full(lo.size, FIELD_Y[1])])
    return np.concatenate(rects)


class Terrain:
    """A seeded terrain: walkable convex regions at z = 0 and pits between them.

    Cheap to construct (a few hundred rectangles, vectorised), deterministic in
    ``(kind, difficulty, seed)`` and picklable (as that recipe; the record of the PyBullet
    clients it was built into stays behind). Prefer :func:`make_terrain`. The regions are
    axis-aligned rectangles; everything that hands them out speaks of convex polygons
    (vertices, halfspaces), so other shapes would not change the interface.

    :param kind: ``"flat"``, ``"stones"`` or ``"gaps"``.
    :param difficulty: finite number in [0, 1] (see :mod:`envs.terrain`).
    :param seed: non-negative integer.
    :raises ValueError: on an unknown kind, a difficulty outside [0, 1] or NaN, a bad seed.
    """

    def __init__(self, kind: str = "flat", difficulty: float = 0.0, seed: int = 0) -> None:
        if kind not in KINDS:
            raise ValueError(f"terrain kind must be one of {{'flat', 'stones', 'gaps'}}, got {kind!r}")
        self.kind = kind
        self.params = terrain_params(difficulty)
        self.difficulty = float(difficulty)
        self.seed = _check_seed(seed)
        self.pit_depth = PIT_DEPTH
        self._bodies: dict[tuple[int, int], int] = {}
        if kind == "flat":
            self._rects = np.zeros((0, 4))
            return
        # Seeded by (seed, kind) but not the difficulty: one seed gives the same draws at
        # every difficulty, scaled (common random numbers for difficulty sweeps).
        rng = np.random.default_rng([self.seed, KINDS.index(kind)])
        if kind == "stones":
            field, (px, py) = _stone_rects(self.params, rng)
        else:
            field = _strip_rects(self.params, rng)
            px, py = PLATFORM_HALF[0], (FIELD_Y[1] - FIELD_Y[0]) / 2  # the platform is a strip too
        platform = np.array([[-px, -py, px, py]])
        #: (R, 4) walkable rectangles ``[xmin, ymin, xmax, ymax]``, the platform first.
        self._rects = np.concatenate([platform, field])
        self._prepare_lookup()

    # ------------------------------------------------------------------ construction
    def _prepare_lookup(self) -> None:
        """Vertices, halfspaces, inradii and the cell → candidate-regions grid."""
        verts = _rect_vertices(self._rects)
        edges = np.roll(verts, -1, axis=1) - verts
        normals = np.stack([edges[..., 1], -edges[..., 0]], axis=-1)  # outward for CCW
        normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
        self._vertices = verts
        self._A = normals
        self._b = np.einsum("rkj,rkj->rk", normals, verts)
        half = (self._rects[:, 2:] - self._rects[:, :2]) / 2
        self._inradius = half.min(axis=1)
        # Grid of cells over the regions' bounding box; each cell lists the regions whose
        # bounding box touches it, padded with the index R of a region that contains nothing.
        lo = self._rects[:, :2].min(axis=0)
        hi = self._rects[:, 2:].max(axis=0)
        self._grid_lo = lo
        shape = np.maximum(np.ceil((hi - lo) / _CELL).astype(int), 1)
        self._grid_shape = shape
        c0 = np.clip(np.floor((self._rects[:, :2] - lo) / _CELL).astype(int), 0, shape - 1)
        c1 = np.clip(np.floor((self._rects[:, 2:] - lo) / _CELL).astype(int), 0, shape - 1)
        cells: list[list[int]] = [[] for _ in range(int(shape[0] * shape[1]))]
        for r, (a, b) in enumerate(zip(c0.tolist(), c1.tolist())):  # construction only
            for i in range(a[0], b[0] + 1):
                for j in range(a[1], b[1] + 1):
                    cells[i * shape[1] + j].append(r)
        n_regions = len(self._rects)
        width = max(len(c) for c in cells)
        table = np.full((len(cells), width), n_regions, dtype=np.intp)
        for k, c in enumerate(cells):
            table[k, :len(c)] = c
        self._cell_table = table
        # The rectangles padded with an empty one (contains nothing) for the padding index.
        self._rects_pad = np.concatenate([self._rects, [[np.inf, np.inf, -np.inf, -np.inf]]])

    # ------------------------------------------------------------------ description
    @property
    def is_flat(self) -> bool:
        """Whether this is the flat terrain (no regions, nothing to build)."""
        return self.kind == "flat"

    @property
    def regions(self) -> list[np.ndarray] | None:
        """Walkable convex polygons: ``(4, 2)`` counter-clockwise world-xy vertices each,
        the start platform first; ``None`` for flat (no foothold constraint)."""
        if self.is_flat:
            return None
        return list(self._vertices.copy())

    @property
    def rectangles(self) -> np.ndarray:
        """(R, 4) walkable rectangles ``[xmin, ymin, xmax, ymax]`` (the platform first)."""
        return self._rects.copy()

    @property
    def platform(self) -> np.ndarray | None:
        """(4, 2) vertices of the start platform (region 0); ``None`` for flat."""
        return None if self.is_flat else self._vertices[0].copy()

    def __len__(self) -> int:
        """Number of walkable regions (0 for flat)."""
        return len(self._rects)

    def __repr__(self) -> str:
        return (f"Terrain(kind={self.kind!r}, difficulty={self.difficulty:g}, seed={self.seed}, "
                f"regions={len(self)})")

    def __eq__(self, other) -> bool:
        return (isinstance(other, Terrain) and (self.kind, self.difficulty, self.seed)
                == (other.kind, other.difficulty, other.seed) and np.array_equal(self._rects, other._rects))

    def __hash__(self) -> int:
        return hash((self.kind, self.difficulty, self.seed))

    def __reduce__(self):
        # Pickled as its recipe (a few bytes; rebuilt in milliseconds, identically): the
        # record of PyBullet clients stays behind, their ids mean nothing in another process.
        return (Terrain, (self.kind, self.difficulty, self.seed))

    # ------------------------------------------------------------------ planners
    def halfspaces(self, margin: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """Every region as ``(A, b)``: ``A`` (4, 2) outward unit normals, ``A p ≤ b − margin``.

        :param margin: inward shrink (m), finite in [0, 1]; regions with nothing left
            (inradius < margin) are dropped.
        :returns: a list of ``(A, b)``, ``None`` for flat.
        """
        if self.is_flat:
            check_scalar("margin", margin, 0.0, 1.0)
            return None
        return self._halfspace_list(np.arange(len(self)), margin)

    def _halfspace_list(self, idx: np.ndarray, margin: float) -> list[tuple[np.ndarray, np.ndarray]]:
        m = check_scalar("margin", margin, 0.0, 1.0)
        idx = idx[self._inradius[idx] >= m]
        # Row views of two fresh arrays: no per-region copies, nothing shared with self.
        return list(zip(self._A[idx], self._b[idx] - m))

    def indices_near(self, xy, radius: float = 0.6) -> np.ndarray:
        """Indices of the regions (into :attr:`regions`) at most ``radius`` from ``xy``
        (distance 0 inside a region), in increasing order; empty for flat.

        :param xy: (2,) world point, e.g. the base position.
        :param radius: finite, >= 0 (m).
        """
        point = _point(xy)
        radius = check_scalar("radius", radius, 0.0, 1e6)
        if self.is_flat:
            return np.zeros(0, dtype=np.intp)
        # Distance to an axis-aligned rectangle: the norm of how far the point lies outside
        # its x and y intervals; all regions at once (a few hundred) beats any prefilter.
        rects = self._rects
        outside = np.maximum(np.maximum(rects[:, :2] - point, point - rects[:, 2:]), 0.0)
        return np.flatnonzero(np.einsum("rj,rj->r", outside, outside) <= radius * radius)

    def regions_near(self, xy, radius: float = 0.6,
                     margin: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """The regions within ``radius`` of ``xy`` as ``(A, b)`` halfspaces, what a planner
        takes each cycle (``FootstepMPC.solve(..., regions=...)``).

        :param xy: (2,) world point (the base xy: a step reaches ~0.2 m from a shoulder,
            the shoulders are ~0.2 m from the base, hence the 0.6 m default).
        :param radius: finite, >= 0 (m).
        :param margin: inward shrink (m), in [0, 1]; regions with nothing left are dropped.
        :returns: a list of ``(A, b)`` in increasing region order; ``None`` for flat (the
            planners then solve exactly their unconstrained problem).
        """
        idx = self.indices_near(xy, radius)
        if self.is_flat:
            check_scalar("margin", margin, 0.0, 1.0)
            return None
        return self._halfspace_list(idx, margin)

    # ------------------------------------------------------------------ sensing
    def region_at(self, xy) -> np.ndarray:
        """Index of the region containing each point (edges included), −1 in a pit.

        :param xy: (..., 2) world points.
        :returns: (...) int array.
        """
        pts = np.asarray(xy, dtype=float)
        if pts.shape[-1:] != (2,):
            raise ValueError(f"xy must have shape (..., 2), got {pts.shape}")
        flat = pts.reshape(-1, 2)
        if self.is_flat:
            return np.full(pts.shape[:-1], -1, dtype=np.intp)
        cell = np.floor((flat - self._grid_lo) / _CELL).astype(np.intp)
        shape = self._grid_shape
        inside_grid = np.all((cell >= 0) & (cell < shape), axis=1)
        cell = np.clip(cell, 0, shape - 1)
        cand = self._cell_table[cell[:, 0] * shape[1] + cell[:, 1]]      # (N, M)
        cand[~inside_grid] = len(self)
        box = self._rects_pad[cand]                                       # (N, M, 4)
        p = flat[:, None, :]
        hit = np.all((box[..., :2] <= p) & (p <= box[..., 2:]), axis=-1)  # (N, M)
        found = hit.any(axis=1)
        out = np.where(found, cand[np.arange(len(flat)), hit.argmax(axis=1)], -1)
        return out.reshape(pts.shape[:-1])

    def edge_clearance(self, xy) -> np.ndarray:
        """Distance (m) from each point to the nearest edge of the walkable rectangle it lies
        in; NaN in a pit (and everywhere on flat ground, which has no edges).

        :param xy: (..., 2) world points.
        :returns: (...) float array.
        """
        return self._measure_off_flat(xy, lambda pts, region: np.where(
            region >= 0, self._to_sides(pts, region).min(axis=-1), np.nan))

    def _measure_off_flat(self, xy, measure) -> np.ndarray:
        """``measure(points, regions)`` of the points ``xy`` (float array) and their
        :meth:`region_at`; NaN everywhere on flat ground, which has no edges or pits."""
        pts = np.asarray(xy, dtype=float)
        region = self.region_at(pts)
        if self.is_flat:
            return np.full(region.shape, np.nan)
        return measure(pts, region)

    def _to_sides(self, pts: np.ndarray, region: np.ndarray) -> np.ndarray:
        """(..., 4) distances from each point to the sides of its region's rectangle, in the
        order of ``_AXES`` (+x, −x, +y, −y sides); meaningless where ``region`` is −1."""
        rect = self._rects[np.maximum(region, 0)]                                     # (..., 4)
        return np.stack([rect[..., 2] - pts[..., 0], pts[..., 0] - rect[..., 0],
                         rect[..., 3] - pts[..., 1], pts[..., 1] - rect[..., 1]], axis=-1)

    def gap_width(self, xy) -> np.ndarray:
        """Width (m) of the pit a foot at each point meets: on a walkable rectangle, the pit
        beyond the rectangle's nearest edge, along that edge's normal through the point; in a
        pit, the shortest way across it through the point along x, y or a diagonal (at a
        crossing of two channels between stones the diagonal one).
        ``inf`` where no walkable rectangle lies beyond; NaN everywhere on flat ground.

        :param xy: (..., 2) world points.
        :returns: (...) float array.
        """
        return self._measure_off_flat(xy, self._gap_width)

    def _gap_width(self, pts: np.ndarray, region: np.ndarray) -> np.ndarray:
        """:meth:`gap_width` of points ``pts`` in regions ``region`` of a non-flat terrain."""
        flat, own = pts.reshape(-1, 2), region.reshape(-1)
        rows = np.arange(len(flat))
        # from a stone, the ray starts on its nearest edge and leaves along that edge's normal
        to_side = self._to_sides(flat, own)
        side = to_side.argmin(axis=1)
        start = flat + np.where((own >= 0)[:, None], to_side[rows, side][:, None] * _AXES[side], 0.0)
        ray = self._ray_to_walkable(start, own)                                        # (N, 4)
        width = ray[rows, side]
        pit = own < 0           # in a pit: the shortest way across, the diagonals included
        if pit.any():
            diag = self._diagonal_ray_to_walkable(flat[pit])
            width[pit] = np.minimum(np.minimum(ray[pit, 0] + ray[pit, 1], ray[pit, 2] + ray[pit, 3]),
                                    np.minimum(diag[:, 0] + diag[:, 1], diag[:, 2] + diag[:, 3]))
        return width.reshape(region.shape)

    def _diagonal_ray_to_walkable(self, start: np.ndarray) -> np.ndarray:
        """(N, 4) distance from each start point along each of :data:`_DIAGONALS` to the
        nearest walkable rectangle the ray meets (slab test); inf if none."""
        lo, hi = self._rects[None, :, None, :2], self._rects[None, :, None, 2:]      # (1, R, 1, 2)
        p, d = start[:, None, None, :], _DIAGONALS[None, None]                       # (N, 1, 1, 2), (1, 1, 4, 2)
        t_lo, t_hi = (lo - p) / d, (hi - p) / d
        t_enter = np.minimum(t_lo, t_hi).max(axis=-1)                                # (N, R, 4)
        t_exit = np.maximum(t_lo, t_hi).min(axis=-1)
        hit = (t_enter <= t_exit) & (t_exit >= 0.0)
        return np.where(hit, np.maximum(t_enter, 0.0), np.inf).min(axis=1)

    def _ray_to_walkable(self, start: np.ndarray, own: np.ndarray) -> np.ndarray:
        """(N, 4) distance from each start point along +x, −x, +y, −y to the nearest walkable
        rectangle other than ``own`` (−1: none excluded) that the ray meets; inf if none."""
        lo, hi = self._rects[None, :, :2], self._rects[None, :, 2:]
        x, y = start[:, None, 0], start[:, None, 1]
        other = np.arange(len(self._rects))[None, :] != own[:, None]
        across_x = other & (lo[..., 1] <= y) & (y <= hi[..., 1])       # rectangles a ray along x meets
        across_y = other & (lo[..., 0] <= x) & (x <= hi[..., 0])
        return np.stack([np.where(across_x & (lo[..., 0] >= x), lo[..., 0] - x, np.inf).min(axis=1),
                         np.where(across_x & (hi[..., 0] <= x), x - hi[..., 0], np.inf).min(axis=1),
                         np.where(across_y & (lo[..., 1] >= y), lo[..., 1] - y, np.inf).min(axis=1),
                         np.where(across_y & (hi[..., 1] <= y), y - hi[..., 1], np.inf).min(axis=1)], axis=1)

    def height_at(self, xy) -> np.ndarray:
        """Ground height under each point: 0 on a walkable region (edges included),
        −:data:`PIT_DEPTH` in a pit (what a downward ray test in PyBullet returns).

        :param xy: (..., 2) world points.
        :returns: (...) float array.
        """
        if self.is_flat:
            pts = np.asarray(xy, dtype=float)
            if pts.shape[-1:] != (2,):
                raise ValueError(f"xy must have shape (..., 2), got {pts.shape}")
            return np.zeros(pts.shape[:-1])
        return np.where(self.region_at(xy) >= 0, 0.0, -self.pit_depth)

    # ------------------------------------------------------------------ PyBullet
    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Collision triangle mesh: (V, 3) vertices and (T, 3) vertex indices. Each region
        is its top (two triangles at z = 0) and four vertical walls down to the pit floor;
        one square of pit floor closes it (no bottoms: nothing gets under a stone).

        The platform's top is eight triangles instead (see :func:`_platform_top`): a sphere
        within the contact threshold of an interior edge gets a second, idle contact point
        from the neighbouring triangle, and the two-triangle diagonal of the platform passes
        millimetres from two of the standing feet (measured: 6 contacts instead of 4, and
        that costs the standing lean robot ~20 % of its step time)."""
        verts = self._vertices
        n = len(verts)
        top = np.concatenate([verts, np.zeros((n, 4, 1))], axis=2)
        bottom = top.copy()
        bottom[..., 2] = -self.pit_depth
        per_region = np.concatenate([top, bottom], axis=1).reshape(-1, 3)
        tpl = [[0, 1, 2], [0, 2, 3]]  # top, counter-clockwise seen from above
        for k in range(4):
            a, c = k, (k + 1) % 4
            tpl += [[a, a + 4, c + 4], [a, c + 4, c]]  # wall, facing outward
        tris = (np.asarray(tpl)[None] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)
        tris = tris[2:]  # region 0 is the platform: its top comes next
        extra, platform_tris = _platform_top(verts[0], len(per_region))
        h = FLOOR_HALF
        floor = np.array([[-h, -h, -self.pit_depth], [h, -h, -self.pit_depth],
                          [h, h, -self.pit_depth], [-h, h, -self.pit_depth]])
        vertices = np.concatenate([per_region, extra, floor])
        base = len(per_region) + len(extra)
        triangles = np.concatenate([platform_tris, tris, np.array([[0, 1, 2], [0, 2, 3]]) + base])
        return vertices, triangles

    def build(self, client: int, visuals: bool = True) -> int | None:
        """Put the terrain's collision body (and its visual) into PyBullet client ``client``.

        One static body: a concave triangle mesh of the tops, walls and pit floor (the
        measured cheapest exact representation, see ``docs/architecture.md``), which takes
        the place of the ground plane. Idempotent per client: a second call returns the
        same body while it still exists there.

        :param client: PyBullet physics client id.
        :param visuals: add the visual meshes (tops, walls and pit floor); without them the
            body is the same for the physics, and nothing is drawn.
        :returns: the body id; ``None`` for flat (nothing to add: keep the plane).
        """
        if self.is_flat:
            return None
        key = (os.getpid(), int(client))
        body = self._bodies.get(key)
        if body is not None and self._still_built(client, body):
            return body
        vertices, triangles = self.mesh()
        shape = p.createCollisionShape(p.GEOM_MESH, vertices=vertices.tolist(),
                                       indices=triangles.ravel().tolist(), physicsClientId=client)
        if shape < 0:
            raise RuntimeError("PyBullet refused the terrain mesh")
        visual, floor_visual = self._visual_shapes(client) if visuals else (-1, -1)
        body = p.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=shape, baseVisualShapeIndex=visual,
            # The pit floor's darker visual rides on one fixed, collision-free link.
            linkMasses=[0.0], linkCollisionShapeIndices=[-1], linkVisualShapeIndices=[floor_visual],
            linkPositions=[[0.0, 0.0, 0.0]], linkOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkInertialFramePositions=[[0.0, 0.0, 0.0]],
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkParentIndices=[0], linkJointTypes=[p.JOINT_FIXED], linkJointAxis=[[0.0, 0.0, 1.0]],
            physicsClientId=client)
        self._bodies[key] = body
        return body

    load_into = build  #: alias of :meth:`build`

    def _still_built(self, client: int, body: int) -> bool:
        """Whether ``body`` in ``client`` is still this terrain (a closed client's id may
        come back for a new world): same AABB as the mesh."""
        if not p.isConnected(physicsClientId=client):
            return False
        bodies = {p.getBodyUniqueId(i, physicsClientId=client) for i in range(p.getNumBodies(physicsClientId=client))}
        if body not in bodies:
            return False
        lo, hi = p.getAABB(body, -1, physicsClientId=client)
        vertices = self.mesh()[0]
        return bool(np.allclose(lo, vertices.min(axis=0), atol=0.1)
                    and np.allclose(hi, vertices.max(axis=0), atol=0.1))

    def _visual_shapes(self, client: int) -> tuple[int, int]:
        """Tops (light) and pit floor + walls (dark) as two visual meshes with normals."""
        verts = self._vertices
        n = len(verts)
        top = np.concatenate([verts, np.zeros((n, 4, 1))], axis=2).reshape(-1, 3)
        top_tris = (np.array([[0, 1, 2], [0, 2, 3]])[None] + 4 * np.arange(n)[:, None, None]).reshape(-1)
        top_normals = np.tile([0.0, 0.0, 1.0], (len(top), 1))
        visual = p.createVisualShape(p.GEOM_MESH, vertices=top.tolist(), indices=top_tris.tolist(),
                                     normals=top_normals.tolist(), rgbaColor=[0.75, 0.72, 0.65, 1.0],
                                     physicsClientId=client)
        # Walls: four separate vertices per wall so each gets its own outward normal.
        a = np.concatenate([verts, np.zeros((n, 4, 1))], axis=2)             # (n, 4, 3)
        b = np.roll(a, -1, axis=1)
        down = np.array([0.0, 0.0, -self.pit_depth])
        quads = np.stack([a, a + down, b + down, b], axis=2).reshape(-1, 4, 3)  # (4n, 4, 3)
        wall_normals = np.repeat(np.concatenate([self._A, np.zeros((n, 4, 1))], axis=2).reshape(-1, 1, 3), 4, 1)
        h = FLOOR_HALF
        floor = np.array([[[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]]]) + down
        quads = np.concatenate([quads, floor])
        normals = np.concatenate([wall_normals, [[[0.0, 0.0, 1.0]] * 4]])
        tris = (np.array([[0, 1, 2], [0, 2, 3]])[None] + 4 * np.arange(len(quads))[:, None, None]).reshape(-1)
        floor_visual = p.createVisualShape(p.GEOM_MESH, vertices=quads.reshape(-1, 3).tolist(),
                                           indices=tris.tolist(), normals=normals.reshape(-1, 3).tolist(),
                                           rgbaColor=[0.25, 0.22, 0.2, 1.0], physicsClientId=client)
        return visual, floor_visual

    # ------------------------------------------------------------------ drawing
    def draw(self, ax, *, color: str = "0.75", pit_color: str = "0.35", zorder: float = 0.0):
        """Top view on a matplotlib axis: the field's pits and the walkable regions (filled,
        the platform slightly darker). Flat terrain draws nothing.

        :param ax: matplotlib ``Axes``.
        :param color: face colour of the regions.
        :param pit_color: face colour of the pits (the field's rectangle behind them).
        :param zorder: z-order of the drawing (put it under the trajectories).
        :returns: the ``PolyCollection`` of the regions, ``None`` for flat.
        """
        if self.is_flat:
            return None
        from matplotlib.collections import PolyCollection
        from matplotlib.patches import Rectangle

        x0, x1 = FIELD_X
        y0, y1 = FIELD_Y
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=pit_color, edgecolor="none",
                               zorder=zorder))
        faces = [color] * len(self)
        faces[0] = "0.6"
        polys = PolyCollection(list(self._vertices), facecolors=faces, edgecolors="none", zorder=zorder)
        ax.add_collection(polys)
        ax.autoscale_view()
        return polys




def _platform_top(corners: np.ndarray, first: int) -> tuple[np.ndarray, np.ndarray]:
    """The platform's top as eight triangles whose interior edges stay clear of the
    standing feet: the two axes through its centre and, in each quadrant, the diagonal
    between the two edge midpoints (not the one through the corner, which the feet at
    (±0.195, ±0.147) lie near).

    :param corners: (4, 2) counter-clockwise corners, the first at (xmin, ymin); the mesh
        vertices 0–3 (its top corners).
    :param first: index the five new vertices (the four edge midpoints, the centre) start at.
    :returns: (5, 3) new vertices and (8, 3) triangles (counter-clockwise from above).
    """
    mids = (corners + np.roll(corners, -1, axis=0)) / 2  # m0 bottom, m1 right, m2 top, m3 left
    centre = corners.mean(axis=0, keepdims=True)
    extra = np.c_[np.concatenate([mids, centre]), np.zeros(5)]
    m0, m1, m2, m3, o = range(first, first + 5)
    c0, c1, c2, c3 = range(4)
    tris = np.array([[c0, m0, m3], [m0, o, m3], [m0, c1, m1], [m0, m1, o],
                     [m1, c2, m2], [m1, m2, o], [m2, c3, m3], [m2, m3, o]])
    return extra, tris


def _point(xy) -> np.ndarray:
    arr = np.asarray(xy, dtype=float).reshape(-1)
    if arr.size != 2 or not np.all(np.isfinite(arr)):
        raise ValueError(f"xy must be 2 finite numbers, got {xy!r}")
    return arr


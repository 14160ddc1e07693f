"""Foothold regions (``docs/formulation.md`` §11): convex walkable polygons ``{p : A·p ≤ b}``
in world xy.

Public helpers for the terrain code:

* :func:`polygon_halfspaces`: a convex polygon's corners → ``(A, b)`` with unit outward
  normals, from their convex hull (what :meth:`mpc.FootstepMPC.solve` takes as
  ``regions=[(A, b), ...]``);
* :func:`point_polygon_distance`: Euclidean distance from points to convex polygons
  (0 inside).

:func:`prepare_regions` (internal to the MPC) validates a ``regions`` list, normalises and
shrinks it by the margin and stacks it into padded arrays (:class:`RegionSet`), so that the
per-cycle geometry (distances, greedy assignment) is a few numpy operations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.distance import pdist

__all__ = ["RegionSet", "point_polygon_distance", "polygon_halfspaces", "prepare_regions", "stack_regions"]

#: Feasibility tolerance of the polygon geometry (m): a candidate point violating a row by
#: less than this counts as inside (vertices computed from two rows carry rounding errors).
GEOMETRY_TOL = 1e-9
#: Two rows are parallel (no vertex between them) below this |cross product| of their normals.
_PARALLEL_TOL = 1e-12
#: A polygon's vertex this far inside its hull (relative to the coordinates' size, at least
#: 1 m) makes it not convex; nearer, it counts as a point on an edge.
_BOUNDARY_TOL = 1e-10


def polygon_halfspaces(vertices) -> tuple[np.ndarray, np.ndarray]:
    """Half-spaces ``{p : A·p ≤ b}`` of a convex polygon given by its corners.

    The polygon is the convex hull of ``vertices`` (:class:`scipy.spatial.ConvexHull`, whose
    ``equations`` are the edges' unit outward normals and offsets); every vertex must lie on
    its boundary, else the polygon they describe is not convex.

    :param vertices: (n >= 3, 2) corners, finite and distinct, in any order (clockwise,
        counter-clockwise or neither), spanning a non-zero area; a point on the edge between
        two corners is allowed.
    :return: ``(A, b)``: ``A`` (m, 2) unit outward normals, one per edge of the polygon,
        counter-clockwise from the edge that leaves the first listed corner (for corners
        given counter-clockwise, row ``k`` is the edge from corner ``k`` to ``k + 1``;
        collinear vertices share one edge, so ``m <= n``), ``b`` (m,) their offsets.
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError(f"vertices must have shape (n >= 3, 2), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices must be finite (no NaN or inf)")
    scale = max(1.0, float(np.max(np.abs(v))))
    if pdist(v).min() <= 1e-12 * scale:
        raise ValueError("vertices must be distinct (a corner is repeated)")
    try:
        hull = ConvexHull(v)
    except QhullError:        # all on one line: Qhull finds no initial triangle
        hull = None
    if hull is None or hull.volume <= 0.5e-12 * scale ** 2:     # ``volume`` is the area in 2-D
        raise ValueError("vertices must span a polygon of non-zero area")
    # Rows counter-clockwise from the edge that leaves the corner listed first (Qhull's order
    # of the facets is its own): hull.vertices is the counter-clockwise ring in 2-D, and each
    # facet (simplex) starts at the one of its two corners that the other follows.
    ring = np.roll(hull.vertices, -int(np.argmin(hull.vertices)))
    position = np.empty(v.shape[0], dtype=int)
    position[ring] = np.arange(ring.size)
    a, c = position[hull.simplices[:, 0]], position[hull.simplices[:, 1]]
    order = np.argsort(np.where((a + 1) % ring.size == c, a, c))
    A = hull.equations[order, :2] + 0.0             # + 0.0: no negative zeros
    b = 0.0 - hull.equations[order, 2]
    inside = -(v @ A.T - b).max(axis=1)            # distance of each vertex from the boundary
    if np.any(inside > _BOUNDARY_TOL * scale):
        raise ValueError(f"vertices must be the corners of a convex polygon: vertex {int(np.argmax(inside))} "
                         "lies inside the hull of the others")
    return A, b


def _pair_vertices(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intersections of every pair of rows of stacked polygons that lie in the polygon.

    :param A: (R, r, 2) rows; :param b: (R, r).
    :return: ``(V, ok)``: (R, r(r−1)/2, 2) points, (R, r(r−1)/2) True for a vertex of the
        polygon (non-parallel pair, point feasible to :data:`GEOMETRY_TOL`).
    """
    j, k = np.triu_indices(A.shape[1], 1)
    aj, ak, bj, bk = A[:, j], A[:, k], b[:, j], b[:, k]
    det = aj[..., 0] * ak[..., 1] - aj[..., 1] * ak[..., 0]
    safe = np.where(np.abs(det) > _PARALLEL_TOL, det, 1.0)
    V = np.stack([(bj * ak[..., 1] - bk * aj[..., 1]) / safe,
                  (aj[..., 0] * bk - ak[..., 0] * bj) / safe], axis=-1)
    feasible = np.all(V @ np.swapaxes(A, 1, 2) - b[:, None, :] <= GEOMETRY_TOL, axis=-1)
    return V, feasible & (np.abs(det) > _PARALLEL_TOL)


def _distances(points, A, b, V, V_ok, gram=None) -> tuple[np.ndarray, np.ndarray]:
    """Distance and depth of points to stacked convex polygons (unit rows).

    The nearest point of a convex polygon to an outside point lies inside an edge (then it
    is the point's projection onto that edge's line) or at a vertex; both kinds of
    candidates are enumerated, the infeasible ones dropped, the nearest kept.

    :param points: (n, 2); :param A: (R, r, 2) unit rows; :param b: (R, r);
    :param V: (R, p, 2) candidate vertices and :param V_ok: (R, p) their validity
        (:func:`_pair_vertices`); :param gram: ``A·Aᵀ`` per polygon (R, r, r), if at hand.
    :return: ``(dist, depth)``, both (n, R): the Euclidean distance (0 inside) and
        ``−max_j (a_j·p − b_j)`` (>= 0 inside: the distance to the nearest edge line).
    """
    R, r = b.shape
    if gram is None:
        gram = A @ np.swapaxes(A, 1, 2)
    viol = (points @ A.reshape(R * r, 2).T).reshape(-1, R, r) - b         # (n, R, r)
    depth = -viol.max(axis=-1)
    # Projection c_j = p − viol_j·a_j onto edge line j; row k at c_j: a_k·c_j − b_k =
    # viol_k − viol_j·(a_j·a_k), so the feasibility test needs no explicit projections.
    on_edge = np.all(viol[:, :, None, :] - viol[:, :, :, None] * gram <= GEOMETRY_TOL, axis=-1)
    d_edge = np.where(on_edge, np.abs(viol), np.inf).min(axis=-1)
    # |p − v|² = |p|² − 2·p·v + |v|² (one matrix product for all vertices)
    Vf = V.reshape(-1, 2)
    d2 = (points * points).sum(axis=1)[:, None] - 2.0 * points @ Vf.T + (Vf * Vf).sum(axis=1)
    d2 = np.where(V_ok.reshape(-1), d2, np.inf).reshape(points.shape[0], R, -1)
    d_vert = np.sqrt(np.maximum(d2.min(axis=-1, initial=np.inf), 0.0))
    dist = np.where(depth >= 0, 0.0, np.minimum(d_edge, d_vert))
    return dist, depth


def point_polygon_distance(points, A, b) -> np.ndarray:
    """Euclidean distance from points to convex polygons ``{p : A·p ≤ b}`` (0 inside).

    For a polygon given by its vertices: ``point_polygon_distance(points,
    *polygon_halfspaces(vertices))``.

    :param points: (n, 2) or (2,) points.
    :param A: (r, 2) rows of one polygon (any length, normalised here), or (R, r, 2) for
        ``R`` polygons with the same number of rows.
    :param b: (r,) or (R, r) offsets.
    :return: (n,) distances for one polygon, (n, R) for several (the point axis dropped
        for a single (2,) point); ``inf`` for an empty polygon.
    """
    pts = np.asarray(points, dtype=float)
    single_point = pts.ndim == 1
    pts = np.atleast_2d(pts)
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    single_polygon = A.ndim == 2
    if single_polygon:
        A, b = A[None], b[None]
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2) or (2,), got {np.shape(points)}")
    if A.ndim != 3 or A.shape[2] != 2 or b.shape != A.shape[:2]:
        raise ValueError(f"A must have shape (r, 2) or (R, r, 2) and b the matching (r,) or (R, r), "
                         f"got {A.shape} and {b.shape}")
    norm = np.linalg.norm(A, axis=-1)
    if np.any(norm <= 0) or not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
        raise ValueError("A must have finite non-zero rows and b finite entries")
    A, b = A / norm[..., None], b / norm
    V, ok = _pair_vertices(A, b)
    dist, _ = _distances(pts, A, b, V, ok)
    dist = np.where(ok.any(axis=1)[None], dist, np.inf)
    if single_polygon:
        dist = dist[:, 0]
    return dist[0] if single_point else dist


@dataclass
class RegionSet:
    """The walkable regions of one :meth:`mpc.FootstepMPC.solve` call, stacked.

    Rows are unit outward normals, offsets shrunk by ``m_region``; every region is padded
    to ``n_rows`` rows by repeating its last row (the same polygon), so the geometry needs
    no masks. ``A_qp``/``b_qp`` are the QP's version: padding rows zeroed with an infinite
    offset (inactive rows of the pattern).
    """

    A: np.ndarray         #: (R, n_rows, 2) unit outward normals (padded by repetition)
    b: np.ndarray         #: (R, n_rows) shrunk offsets
    index: np.ndarray     #: (R,) position of each walkable region in the caller's list
    A_qp: np.ndarray      #: (R, n_rows, 2) rows, padding zeroed
    b_qp: np.ndarray      #: (R, n_rows) offsets, padding = ``inf``
    vertices: np.ndarray  #: (R, p, 2) pairwise row intersections
    vertex_ok: np.ndarray  #: (R, p) which of them are vertices of the (shrunk) polygon
    _gram: np.ndarray | None = None   #: A·Aᵀ per region, computed on first use

    @property
    def n_rows(self) -> int:
        return self.A.shape[1]

    def distances(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dist, depth)`` (n, R) of points (n, 2) to the shrunk regions (:func:`_distances`)."""
        if self._gram is None:
            self._gram = self.A @ np.swapaxes(self.A, 1, 2)
        return _distances(points, self.A, self.b, self.vertices, self.vertex_ok, self._gram)

    def assign(self, points: np.ndarray, allowed: np.ndarray | None = None) -> np.ndarray:
        """Greedy assignment (``docs/formulation.md`` §11): for each point (n, 2) the region
        containing it (the deepest one when several do), else the nearest; (n,) indices
        into this set.

        :param allowed: (n, R) candidate regions per point (a point with none keeps all);
            ``None``: every region.
        """
        R, r = self.b.shape
        depth = -((points @ self.A.reshape(R * r, 2).T).reshape(-1, R, r) - self.b).max(axis=-1)
        if allowed is not None:
            allowed = allowed | ~allowed.any(axis=1, keepdims=True)
            depth = np.where(allowed, depth, -np.inf)
        assign = np.argmax(depth, axis=1)
        out = depth[np.arange(points.shape[0]), assign] < 0     # inside no (candidate) region
        if out.any():                                           # distances only for those
            dist, _ = self.distances(points[out])
            if allowed is not None:
                dist = np.where(allowed[out], dist, np.inf)
            assign[out] = np.argmin(dist, axis=1)
        return assign

    def overlaps_boxes(self, centre: np.ndarray, half: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(M, R) True where box ``m`` (centre (M, 2), half sizes (M, 2) >= 0 along its
        axes, rotated by ``yaw`` (M,)) meets region ``R`` (shrunk). Separating-axis test:
        two convex polygons are disjoint iff the edge normals of one of them separate them."""
        c, s = np.cos(yaw), np.sin(yaw)
        axes = np.stack([np.stack([c, s], axis=1), np.stack([-s, c], axis=1)], axis=1)   # (M, 2, 2)
        signs = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])
        corners = centre[:, None, :] + np.einsum("cj,mj,mja->mca", signs, half, axes)     # (M, 4, 2)
        # region normals: the box lies beyond one of the region's edges
        proj = np.einsum("mca,rja->mrjc", corners, self.A)                               # (M, R, r, 4)
        apart = np.any(proj.min(axis=-1) > self.b[None] + GEOMETRY_TOL, axis=-1)
        # box axes: the region's vertices all lie beyond one side of the box
        pv = np.einsum("rpa,mja->mjrp", self.vertices, axes)                             # (M, 2, R, p)
        ok = self.vertex_ok[None, None]
        v_min = np.where(ok, pv, np.inf).min(axis=-1)
        v_max = np.where(ok, pv, -np.inf).max(axis=-1)
        mid = np.einsum("ma,mja->mj", centre, axes)[..., None]                          # (M, 2, 1)
        apart |= np.any((v_min > mid + half[..., None] + GEOMETRY_TOL)
                        | (v_max < mid - half[..., None] - GEOMETRY_TOL), axis=1)
        return ~apart

    def matches(self, A: np.ndarray, b: np.ndarray, tol: float = 1e-12) -> np.ndarray:
        """(F, R) True where region ``f`` of the stacks ``A`` (F, r', 2), ``b`` (F, r') has
        the same rows as region ``R`` of this set (as sets of rows: padding ignored)."""
        same = (np.all(np.abs(A[:, :, None, None, :] - self.A[None, None]) <= tol, axis=-1)
                & (np.abs(b[:, :, None, None] - self.b[None, None]) <= tol))        # (F, r', R, r)
        return np.all(same.any(axis=3), axis=1) & np.all(same.any(axis=1), axis=2)


def stack_regions(regions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check the structure of a ``regions`` list and stack it.

    :param regions: non-empty sequence of ``(A, b)`` pairs, ``A`` (r >= 3, 2), ``b`` (r,).
    :return: ``(A (R, r_max, 2), b (R, r_max), rows (R,))``, shorter regions padded by
        repeating their last row (the same polygon); a ``ValueError`` naming ``regions``.
    """
    if isinstance(regions, np.ndarray) or not hasattr(regions, "__iter__"):
        raise ValueError(f"regions must be a list of (A, b) pairs or None, got {type(regions).__name__}")
    items = list(regions)
    if not items:
        raise ValueError("regions must hold at least one (A, b) pair (None: no terrain)")
    # Fast path: every region with the same number of rows (rectangles): two conversions.
    try:
        A = np.array([a for a, _ in items], dtype=float)      # unpacking checks the pairs
        b = np.array([v for _, v in items], dtype=float)
        if A.ndim == 3 and A.shape[1] >= 3 and A.shape[2] == 2 and b.shape == A.shape[:2]:
            return A, b, np.full(len(items), A.shape[1])
    except (TypeError, ValueError):
        pass
    As, bs = [], []
    for j, item in enumerate(items):
        try:
            A, b = item
            A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"regions[{j}] must be a pair (A (r, 2), b (r,)) of numbers") from None
        if A.ndim != 2 or A.shape[1] != 2 or A.shape[0] < 3 or b.shape != (A.shape[0],):
            raise ValueError(f"regions[{j}] must be (A (r >= 3, 2), b (r,)), got shapes {A.shape} and {b.shape}")
        As.append(A)
        bs.append(b)
    rows = np.array([A.shape[0] for A in As])
    r = int(rows.max())
    A = np.stack([np.concatenate([a, np.repeat(a[-1:], r - a.shape[0], axis=0)]) for a in As])
    b = np.stack([np.concatenate([v, np.repeat(v[-1:], r - v.shape[0])]) for v in bs])
    return A, b, rows


def prepare_regions(regions, margin: float, stacked=None) -> RegionSet:
    """Validate ``regions`` and stack its walkable polygons (``docs/formulation.md`` §11).

    :param regions: non-empty sequence of ``(A, b)`` pairs, ``A`` (r >= 3, 2) outward
        normals (any length, not zero), ``b`` (r,), finite; each a bounded convex polygon.
    :param margin: shrink every polygon by this distance (m, ``MPCParams.m_region``).
    :param stacked: :func:`stack_regions` of ``regions`` when the caller has it already.
    :return: the walkable (non-empty after shrinking) regions; a ``ValueError`` naming
        ``regions`` when the input is malformed or no region is walkable.
    """
    A, b, rows = stack_regions(regions) if stacked is None else stacked
    n_items = rows.size
    r = A.shape[1]
    finite = np.isfinite(A).all(axis=(1, 2)) & np.isfinite(b).all(axis=1)
    if not finite.all():
        raise ValueError(f"regions[{int(np.argmin(finite))}] must be finite (no NaN or inf)")
    norm = np.linalg.norm(A, axis=-1)
    if np.any(norm <= 0):
        raise ValueError(f"regions[{int(np.argmax(np.any(norm <= 0, axis=1)))}] has a zero row in A "
                         "(rows are outward normals)")
    A = A / norm[..., None]
    b = b / norm - margin
    # Bounded iff the normals leave no angular gap of π or more.
    ang = np.sort(np.arctan2(A[..., 1], A[..., 0]), axis=1)
    gaps = np.concatenate([np.diff(ang, axis=1), (2 * np.pi - (ang[:, -1] - ang[:, 0]))[:, None]], axis=1)
    bounded = gaps.max(axis=1) < np.pi - 1e-9
    if not bounded.all():
        raise ValueError(f"regions[{int(np.argmin(bounded))}] must be a bounded convex polygon "
                         "(its outward normals must point all around)")
    V, ok = _pair_vertices(A, b)
    walkable = ok.any(axis=1)                     # a bounded polygon is non-empty iff it has a vertex
    if not walkable.any():
        raise ValueError(f"regions: no region is walkable (all {n_items} are empty once shrunk by "
                         f"m_region = {margin} m)")
    keep = np.flatnonzero(walkable)
    rows = rows[keep]
    if int(rows.max()) < r:                       # rows per landing: of the walkable ones only
        r = int(rows.max())
        A, b = A[keep, :r], b[keep, :r]
        V, ok = _pair_vertices(A, b)
    else:
        A, b, V, ok = A[keep], b[keep], V[keep], ok[keep]
    real = np.arange(r)[None, :] < rows[:, None]
    A_qp = np.where(real[..., None], A, 0.0)
    b_qp = np.where(real, b, np.inf)
    return RegionSet(A=A, b=b, index=keep, A_qp=A_qp, b_qp=b_qp, vertices=V, vertex_ok=ok)

"""Sparse obstacle points and ICP map alignment between two agents' SLAM maps.

Frames and units. A map is a square ``(size, size)`` uint8 grid (0 occupied, 255 free,
127 unknown) indexed ``grid[row, col]``; the map frame has its origin at the map centre,
``x`` along columns and ``y`` along rows, in metres: cell ``(r, c)`` has its centre at
``((c - size/2 + 0.5) * cell_m, (r - size/2 + 0.5) * cell_m)``. Point sets are ``(K, 2)``
float arrays [m] in such a frame. A transform ``T = (x, y, theta)`` [m, m, rad] maps points
``p`` of P's frame into Q's frame as ``R(theta) p + (x, y)`` (see :mod:`agent.chain`).

Contents:

* :func:`extract_points` — the paper's sparse point extraction (walk the map, keep an
  obstacle cell when no kept point lies within the spacing).
* :func:`icp_point_to_point` — the paper's ICP, as written: nearest neighbours, outliers
  beyond a tolerance ignored, the closed-form 2-D step ``theta = atan2(H12 - H21, H11 + H22)``
  of the cross-variance ``H``, iterated to convergence.
* :func:`align` — what the swarm uses. Two agents' points are *different samples* of the same
  walls (each a few dozen cells, 0.3–0.5 m apart, quantised to the map cells), so a point of P
  rarely has a true partner in Q and point-to-point ICP converges to a biased or wrong
  transform. ``align`` (1) models Q as short wall pieces (a normal per point from its
  neighbours, corners kept as points), (2) scores a whole grid of rotation × translation
  hypotheses around the initial guess in one vectorised lookup into a smoothed distance field
  of those wall pieces, (3) refines the best few peaks by robust point-to-line Gauss–Newton
  ICP (Cauchy weights, shrinking match gate), and (4) accepts the result only when the inlier
  count, overlap, residual, geometric conditioning and uniqueness all say it is right.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

# --------------------------------------------------------------------------------------------
# Map cells <-> points
# --------------------------------------------------------------------------------------------


def cells_to_points(rows: ArrayLike, cols: ArrayLike, size: int, cell_m: float) -> FloatArray:
    """Centres [m] of cells ``(rows, cols)`` of a ``size × size`` map, as ``(K, 2)`` (x, y)."""
    r = np.asarray(rows, dtype=np.float64).reshape(-1)
    c = np.asarray(cols, dtype=np.float64).reshape(-1)
    half = size / 2.0
    out: FloatArray = np.stack([(c - half + 0.5) * cell_m, (r - half + 0.5) * cell_m], axis=1)
    return out


def points_to_cells(
    points: ArrayLike, size: int, cell_m: float
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """Cell ``(rows, cols)`` containing each point [m], and whether it lies inside the map."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    c = np.floor(p[:, 0] / cell_m + size / 2.0).astype(np.int64)
    r = np.floor(p[:, 1] / cell_m + size / 2.0).astype(np.int64)
    inside = (r >= 0) & (r < size) & (c >= 0) & (c < size)
    return r, c, inside


def points_to_indices(points: ArrayLike, size: int, cell_m: float) -> NDArray[np.int64]:
    """Flat cell indices ``row * size + col`` of points inside the map (others dropped)."""
    r, c, inside = points_to_cells(points, size, cell_m)
    idx: NDArray[np.int64] = (r * size + c)[inside]
    return idx


def indices_to_points(indices: ArrayLike, size: int, cell_m: float) -> FloatArray:
    """Centres [m] of flat cell indices ``row * size + col`` (the radio's point encoding)."""
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    return cells_to_points(idx // size, idx % size, size, cell_m)


def refine_subcell(points: ArrayLike, grid: NDArray[np.uint8], cell_m: float) -> FloatArray:
    """Move each point to the darkness-weighted centroid of the 3 × 3 cells around it.

    tinySLAM draws a wall as a trough a few cells wide (the hole function); its darkest line
    lies anywhere within a cell, not on cell centres. The centroid of ``255 − value`` over
    the cells around an extracted obstacle cell recovers that sub-cell position, removing
    most of the up-to-half-a-cell bias that quantised points carry into ICP.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0:
        return p.copy()
    size = grid.shape[0]
    r, c, _ = points_to_cells(p, size, cell_m)
    offs = np.arange(-1, 2)
    rr = np.minimum(np.maximum(r[:, None, None] + offs[None, :, None], 0), size - 1)
    cc = np.minimum(np.maximum(c[:, None, None] + offs[None, None, :], 0), size - 1)
    w = 255.0 - grid[rr, cc].astype(np.float64)  # (K, 3, 3) darkness
    w = np.maximum(w - (255.0 - 127.0), 0.0)  # only darker than unknown counts
    total = w.sum(axis=(1, 2))
    cx = (cc - size / 2.0 + 0.5) * cell_m
    cy = (rr - size / 2.0 + 0.5) * cell_m
    ok = total > 0
    out = p.copy()
    out[ok, 0] = (w * cx).sum(axis=(1, 2))[ok] / total[ok]
    out[ok, 1] = (w * cy).sum(axis=(1, 2))[ok] / total[ok]
    return out


# --------------------------------------------------------------------------------------------
# Sparse point extraction (the paper)
# --------------------------------------------------------------------------------------------


def _greedy_cover(occ: NDArray[np.bool_], radius_cells: float, limit: int) -> list[int]:
    """Raster-order greedy selection: first occupied cell not within ``radius`` of a kept one.

    Equivalent to the paper's sequential walk; instead of testing every cell against every
    kept point it walks the occupied cells once and marks the later rows of each kept
    point's disk in a "covered" byte per cell (a slice assignment per row), so the cost is
    a step per occupied cell and a few per kept point. Returns flat indices ``row * cols +
    col``, at most ``limit``.
    """
    size_r, size_c = occ.shape
    half = _half_widths(radius_cells)
    covered = bytearray(size_r * size_c)
    kept: list[int] = []
    if limit < 1:
        return kept
    ones = memoryview(b"\x01" * size_c)
    for idx in np.flatnonzero(occ).tolist():
        if covered[idx]:
            continue
        kept.append(idx)
        if len(kept) >= limit:
            break
        r, c = divmod(idx, size_c)
        base = idx - c
        for w in half[: size_r - r]:  # the rows r, r + 1, …: earlier rows are behind the walk
            lo = base + max(c - w, 0)
            hi = base + min(c + w + 1, size_c)
            covered[lo:hi] = ones[: hi - lo]
            base += size_c
    return kept


def _half_widths(radius_cells: float) -> tuple[int, ...]:
    """Per row offset dr = 0, 1, …: the largest dc with dr² + dc² < radius² (strictly
    within: too close to a kept point), while there is one."""
    half = _HALF_WIDTHS.get(radius_cells)
    if half is None:
        r2 = radius_cells * radius_cells
        k = math.ceil(radius_cells)
        out = [
            max(dc for dc in range(k + 1) if dr * dr + dc * dc < r2)
            for dr in range(k + 1)
            if dr * dr < r2
        ]
        if len(_HALF_WIDTHS) >= 64:
            _HALF_WIDTHS.clear()
        half = _HALF_WIDTHS[radius_cells] = tuple(out)
    return half


_HALF_WIDTHS: dict[float, tuple[int, ...]] = {}  # per radius [cells]: the disk's half-widths


def extract_points(
    grid: NDArray[np.uint8],
    cell_m: float,
    spacing_m: float,
    occupied_below: int = 64,
    max_points: int = 64,
    growth: float = 1.25,
) -> FloatArray:
    """The paper's sparse obstacle points of a map, ``(K, 2)`` [m] in the map frame.

    Walks the map in raster order (rows, then columns) and keeps an obstacle cell
    (``grid < occupied_below``) when no kept point lies within ``spacing_m`` of its centre, so
    every two kept points are at least ``spacing_m`` apart. When that yields more than
    ``max_points`` (the map has grown), the spacing is multiplied by ``growth`` and the walk
    repeated, so the points stay evenly spread over the whole mapped area instead of being
    truncated to its first rows.

    Args:
        grid: ``(size, size)`` uint8 map, square, 0 = occupied.
        cell_m: cell side [m].
        spacing_m: minimum distance between kept points [m].
        occupied_below: cells with a value below this are obstacles.
        max_points: at most this many points are returned.
        growth: spacing factor per retry when the budget is exceeded (> 1).
    """
    g = np.asarray(grid)
    if g.ndim != 2 or g.shape[0] != g.shape[1]:
        raise ValueError(f"grid must be square 2-D, got shape {g.shape}")
    if spacing_m <= 0 or cell_m <= 0 or max_points < 1 or growth <= 1.0:
        raise ValueError("spacing_m, cell_m must be > 0, max_points >= 1, growth > 1")
    occ = g < occupied_below
    spacing = float(spacing_m)
    while True:
        kept = _greedy_cover(occ, spacing / cell_m, max_points + 1)
        if len(kept) <= max_points:
            break
        spacing *= growth
    idx = np.asarray(kept, dtype=np.int64)
    size = g.shape[0]
    return cells_to_points(idx // size, idx % size, size, cell_m)


def count_points(
    grid: NDArray[np.uint8], cell_m: float, spacing_m: float, occupied_below: int, limit: int
) -> int:
    """How many points `extract_points` keeps at ``spacing_m`` before widening it, counted
    up to ``limit`` (the walk stops there)."""
    occ = np.asarray(grid) < occupied_below
    return len(_greedy_cover(occ, float(spacing_m) / cell_m, limit))


# --------------------------------------------------------------------------------------------
# The paper's point-to-point ICP
# --------------------------------------------------------------------------------------------


def _rot(theta: float) -> FloatArray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]], dtype=np.float64)


def _wrap(theta: float) -> float:
    return float(np.pi - np.mod(np.pi - theta, 2.0 * np.pi))


def _inverse(T: FloatArray) -> FloatArray:
    xy = -(_rot(-T[2]) @ T[:2])
    return np.array([xy[0], xy[1], _wrap(-T[2])])


def distance_within(features: NDArray[np.bool_], radius: int) -> FloatArray:
    """Each cell's exact Euclidean distance [cells] to the nearest ``features`` cell, where
    that is at most ``radius``; ``inf`` farther.

    Two separable passes over a ``2·radius + 1`` window on squared distances: along each row
    the nearest feature column, then down each column the best of those rows.
    """
    rows, cols = features.shape
    # pass 1: along rows, the squared horizontal distance to the nearest feature in the row
    g = np.where(features, 0.0, np.inf)
    for dc in range(1, min(radius, cols - 1) + 1):
        dc2 = float(dc * dc)
        np.minimum(g[:, dc:], np.where(features[:, :-dc], dc2, np.inf), out=g[:, dc:])
        np.minimum(g[:, :-dc], np.where(features[:, dc:], dc2, np.inf), out=g[:, :-dc])
    # pass 2: down columns, add the squared vertical offset
    d2 = g.copy()
    for dr in range(1, min(radius, rows - 1) + 1):
        dr2 = float(dr * dr)
        np.minimum(d2[dr:, :], g[:-dr, :] + dr2, out=d2[dr:, :])
        np.minimum(d2[:-dr, :], g[dr:, :] + dr2, out=d2[:-dr, :])
    d = np.sqrt(d2)
    d[d > radius + 1e-9] = np.inf
    return d


def _sq_dists(A: FloatArray, B: FloatArray) -> FloatArray:
    """``(len(A), len(B))`` squared distances (a few hundred points: no tree needed)."""
    dx = A[:, 0:1] - B[None, :, 0]
    dy = A[:, 1:2] - B[None, :, 1]
    out: FloatArray = dx * dx + dy * dy
    return out


def _nearest(X: FloatArray, Q: FloatArray, max_dist: float) -> tuple[FloatArray, IntArray]:
    """Each point of X's nearest point of Q: distance [m] (``inf`` beyond ``max_dist``) and
    index (``len(Q)`` then)."""
    d2 = _sq_dists(X, Q)
    j = np.argmin(d2, axis=1)
    d = np.sqrt(d2[np.arange(len(X)), j])
    far = d > max_dist
    d[far] = np.inf
    j[far] = len(Q)
    return d, j


def _max_filter3(vol: FloatArray) -> FloatArray:
    """The maximum over each cell's 3 × 3 × … neighbourhood (edges repeated)."""
    out = vol
    for ax in range(vol.ndim):
        p = np.concatenate([np.take(out, [0], axis=ax), out, np.take(out, [-1], axis=ax)], axis=ax)
        n = out.shape[ax]
        lo = np.take(p, np.arange(0, n), axis=ax)
        mid = np.take(p, np.arange(1, n + 1), axis=ax)
        hi = np.take(p, np.arange(2, n + 2), axis=ax)
        out = np.maximum(np.maximum(lo, mid), hi)
    return out


def _transform(P: FloatArray, T: FloatArray) -> FloatArray:
    out: FloatArray = P @ _rot(T[2]).T + T[:2]
    return out


@dataclass(frozen=True)
class Alignment:
    """Result of aligning P to Q.

    Attributes:
        T: ``(3,)`` (x [m], y [m], theta [rad]) mapping P's frame into Q's frame.
        residual_m: RMS distance [m] of the inliers to Q's model (point-to-line where Q's
            point lies on a wall, point-to-point at corners; plain point distance for
            :func:`icp_point_to_point`).
        overlap: fraction of P's points that are inliers.
        inliers: number of inlier points of P.
        accepted: whether the alignment passed the acceptance rule.
        reason: ``"ok"`` or why it was rejected.
        iterations: ICP iterations of the returned solution.
        hypotheses: number of hypotheses refined.
        conditioning: smallest eigenvalue of the inliers' translational information matrix
            per inlier (0: translation along a wall unobservable; 0.5: walls in all
            directions).
        runner_up_overlap: overlap of the best refined hypothesis distinct from ``T`` (0 when
            none); close to ``overlap`` means the match is ambiguous.
        overlap_q: the reverse overlap: fraction of Q's points within the inlier distance of
            P's polyline once P is moved by ``T`` (what Q saw must be in P too, where they meet);
            NaN when the forward inliers or overlap already reject (it is not computed).
    """

    T: FloatArray
    residual_m: float
    overlap: float
    inliers: int
    accepted: bool
    reason: str = "ok"
    iterations: int = 0
    hypotheses: int = 1
    conditioning: float = 0.0
    runner_up_overlap: float = 0.0
    overlap_q: float = 0.0


def icp_point_to_point(
    P: ArrayLike,
    Q: ArrayLike,
    init: ArrayLike = (0.0, 0.0, 0.0),
    max_dist: float = 0.5,
    iters: int = 50,
    tol: float = 1e-5,
    min_matches: int = 3,
) -> Alignment:
    """The paper's ICP: align P to Q by nearest neighbours and the closed-form 2-D step.

    Each iteration: transform P by the current estimate; match each point to its nearest
    neighbour in Q; ignore matches farther than ``max_dist`` [m] (outliers of this iteration);
    from the matched pairs' centroids ``p̄``, ``q̄`` and centred matrices ``P'``, ``Q'`` form
    ``H = P' Q'ᵀ``; the step is ``θ = atan2(H12 − H21, H11 + H22)``, ``t = q̄ − R(θ) p̄``,
    composed onto the estimate. Stops when the step is below ``tol`` (metres and radians) or
    after ``iters`` iterations. ``accepted`` only says that at least ``min_matches`` matched.
    """
    P_ = np.asarray(P, dtype=np.float64).reshape(-1, 2)
    Q_ = np.asarray(Q, dtype=np.float64).reshape(-1, 2)
    T = np.asarray(init, dtype=np.float64).reshape(3).copy()
    if len(P_) == 0 or len(Q_) == 0:
        return Alignment(T, np.inf, 0.0, 0, False, "empty")
    it = 0
    d = np.full(len(P_), np.inf)
    for it in range(1, iters + 1):
        X = _transform(P_, T)
        d, j = _nearest(X, Q_, max_dist)
        m = np.isfinite(d)
        if m.sum() < min_matches:
            return Alignment(T, np.inf, float(m.mean()), int(m.sum()), False, "few matches", it)
        p, q = X[m], Q_[j[m]]
        pb, qb = p.mean(axis=0), q.mean(axis=0)
        H = (p - pb).T @ (q - qb)  # Σ p' q'ᵀ
        th = float(np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1]))
        R = _rot(th)
        t = qb - R @ pb
        T = np.array([*(R @ T[:2] + t), _wrap(T[2] + th)])
        if abs(th) < tol and float(np.hypot(*t)) < tol:
            break
    X = _transform(P_, T)
    d, _ = _nearest(X, Q_, max_dist)
    m = np.isfinite(d)
    n = int(m.sum())
    res = float(np.sqrt(np.mean(d[m] ** 2))) if n else np.inf
    return Alignment(T, res, n / len(P_), n, n >= min_matches, "ok", it)


# --------------------------------------------------------------------------------------------
# Robust alignment (beyond the paper)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WallModel:
    """Q as a polyline: its points joined to their nearest neighbours by short wall segments.

    Attributes:
        points: ``(N, 2)`` Q [m].
        segments: ``(M, 4)`` ``[ax, ay, bx, by]`` [m]; an isolated point is a zero-length one.
        normals: ``(M, 2)`` unit normals of the segments (arbitrary for zero-length ones).
        spacing_m: median nearest-neighbour distance of Q [m].
    """

    points: FloatArray
    segments: FloatArray
    normals: FloatArray
    spacing_m: float


def wall_model(Q: ArrayLike, neighbours: int = 2, max_link: float = 1.6) -> WallModel:
    """Join each point of Q to its ``neighbours`` nearest within ``max_link`` × median spacing.

    Sparse points extracted from a map lie about one spacing apart along each wall, so a wall
    becomes a chain of segments and a corner a vertex shared by two of them; a gap (a door, the
    edge of what was seen) is longer than the link limit and stays open. Points with no
    neighbour in reach become zero-length segments (matched point-to-point).
    """
    Q_ = np.asarray(Q, dtype=np.float64).reshape(-1, 2)
    n = len(Q_)
    if n < 2:
        seg = np.concatenate([Q_, Q_], axis=1)
        return WallModel(Q_, seg, np.tile([0.0, 1.0], (n, 1)), 0.0)
    kk = min(neighbours + 1, n)
    d2 = _sq_dists(Q_, Q_)
    j = np.argsort(d2, axis=1, kind="stable")[:, :kk]
    d = np.sqrt(np.take_along_axis(d2, j, axis=1))
    spacing = float(np.median(d[:, 1]))
    src = np.repeat(np.arange(n), kk - 1)
    dst = j[:, 1:].reshape(-1)
    ok = d[:, 1:].reshape(-1) <= max_link * spacing
    pairs = np.unique(np.sort(np.stack([src[ok], dst[ok]], axis=1), axis=1), axis=0)
    lonely = np.setdiff1d(np.arange(n), pairs.reshape(-1))
    pairs = np.concatenate([pairs, np.stack([lonely, lonely], axis=1)])
    seg = np.concatenate([Q_[pairs[:, 0]], Q_[pairs[:, 1]]], axis=1)
    dv = seg[:, 2:] - seg[:, :2]
    ln = np.hypot(dv[:, 0], dv[:, 1])
    safe = np.where(ln > 0, ln, 1.0)
    normals = np.stack([-dv[:, 1] / safe, dv[:, 0] / safe], axis=1)
    normals[ln == 0] = (0.0, 1.0)
    return WallModel(Q_, seg, normals, spacing)


_MODELS: dict[tuple[int, int], WallModel] = {}


def _wall_model_of(Q: FloatArray) -> WallModel:
    """`wall_model` of ``Q``, memoised on its bytes: an agent aligns every neighbour's points
    to the same own points until it re-extracts them."""
    key = (hash(Q.tobytes()), len(Q))
    hit = _MODELS.get(key)
    if hit is None or not np.array_equal(hit.points, Q):
        if len(_MODELS) >= 4:
            _MODELS.pop(next(iter(_MODELS)))
        hit = _MODELS[key] = wall_model(Q)
    return hit


def inliers_within_reach(
    P: ArrayLike,
    Q: ArrayLike,
    T0: ArrayLike,
    shift_m: float,
    turn_rad: float,
    inlier_m: float = 0.06,
) -> int:
    """An upper bound on `align`'s inlier count of P against Q under any transform within
    ``shift_m`` [m] and ``turn_rad`` [rad] of ``T0`` (x [m], y [m], theta [rad]).

    An inlier lies within ``inlier_m`` of a segment of Q's wall model, so within
    ``inlier_m + L/2`` of a point of Q (L: the model's longest segment); moving the transform
    by at most (shift, turn) moves a point p of P by at most ``shift + |p| turn``. The bound
    counts the points of P that ``T0`` puts within the sum of the two of a point of Q: when
    it is below ``min_inliers``, no alignment inside that window can be accepted, and the
    search need not run (the same answer, ~20 µs instead of ~2.4 ms).
    """
    P_ = np.asarray(P, dtype=np.float64).reshape(-1, 2)
    Q_ = np.asarray(Q, dtype=np.float64).reshape(-1, 2)
    if len(P_) == 0 or len(Q_) == 0:
        return 0
    seg = _wall_model_of(Q_).segments
    longest = float(np.max(np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])))
    T = np.asarray(T0, dtype=np.float64).reshape(3)
    reach = inlier_m + 0.5 * longest + shift_m + np.hypot(P_[:, 0], P_[:, 1]) * turn_rad
    d = np.sqrt(_sq_dists(_transform(P_, T), Q_).min(axis=1))
    return int(np.count_nonzero(d <= reach * (1.0 + 1e-9) + 1e-9))


def _closest(
    X: FloatArray, model: WallModel
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.int64]]:
    """For each point of X: the closest point on Q's polyline, the distance [m], whether it
    falls inside a segment (not at a vertex), and the segment index. Vectorised over the
    ``(len(X), M)`` point-segment pairs, x and y as separate ``(len(X), M)`` planes (the same
    arithmetic as on ``(len(X), M, 2)`` arrays, without reductions over a length-2 axis)."""
    seg = model.segments
    ax, ay = seg[:, 0], seg[:, 1]
    dvx, dvy = seg[:, 2] - ax, seg[:, 3] - ay
    L2 = dvx * dvx + dvy * dvy
    xx, xy = X[:, 0:1], X[:, 1:2]
    wx, wy = xx - ax, xy - ay
    u = wx * dvx
    u += wy * dvy
    u /= np.maximum(L2, 1e-12)
    np.minimum(np.maximum(u, 0.0, out=u), 1.0, out=u)
    ex = xx - (ax + u * dvx)
    ey = xy - (ay + u * dvy)
    d2 = ex * ex
    d2 += ey * ey
    k = np.argmin(d2, axis=1)
    r = np.arange(len(X))
    uk = u[r, k]
    inside = (uk > 1e-9) & (uk < 1.0 - 1e-9) & (L2[k] > 0)
    cp: FloatArray = np.stack([ax[k] + uk * dvx[k], ay[k] + uk * dvy[k]], axis=1)
    dist: FloatArray = np.sqrt(d2[r, k])
    return cp, dist, inside, k


def _weights(model: WallModel, inside: NDArray[np.bool_], k: NDArray[np.int64]) -> FloatArray:
    """Residual weights: ``n nᵀ`` inside a segment (slides along the wall), ``I`` at a vertex."""
    n = model.normals[k]
    W: FloatArray = np.where(
        inside[:, None, None], n[:, :, None] * n[:, None, :], np.eye(2)[None, :, :]
    )
    return W


def _score_field(
    model: WallModel, res_m: float, sigma_m: float, margin_m: float
) -> tuple[FloatArray, FloatArray]:
    """Smoothed likelihood field of Q's polyline: ``exp(-d²/2σ²)`` on a ``res_m`` grid.

    The segments are drawn densely, ``d`` is their Euclidean distance transform. Returns the
    field (row = y, col = x) and the ``(x, y)`` of its cell (0, 0) centre.
    """
    seg = model.segments
    n_s = max(2, int(np.ceil(np.hypot(*(seg[:, 2:] - seg[:, :2]).T).max() / res_m)) + 1)
    u = np.linspace(0.0, 1.0, n_s)
    pts = (seg[:, None, :2] + u[None, :, None] * (seg[:, None, 2:] - seg[:, None, :2])).reshape(
        -1, 2
    )
    lo = model.points.min(axis=0) - margin_m
    hi = model.points.max(axis=0) + margin_m
    shape = np.ceil((hi - lo) / res_m).astype(int) + 1
    ij = np.round((pts - lo) / res_m).astype(int)
    free = np.ones((shape[1], shape[0]), dtype=bool)
    free[ij[:, 1], ij[:, 0]] = False
    # beyond 4 sigma the field is below 3.4e-4: zero there
    d = distance_within(~free, math.ceil(4.0 * sigma_m / res_m))
    S: FloatArray = np.exp(-0.5 * (d * res_m / sigma_m) ** 2)
    return S, lo


def _coarse_search(
    P: FloatArray,
    model: WallModel,
    init: FloatArray,
    search_xy_m: float,
    search_theta: float,
    xy_step_m: float,
    theta_step: float,
    sigma_m: float,
    n_best: int,
) -> list[FloatArray]:
    """Best ``n_best`` local maxima of the mean field score over a rotation × translation grid.

    Vectorised: for every rotation the rotated P is binned once to field cells; every
    translation of the grid is an integer shift of those cells (the translation step is a
    whole number of field cells), so the whole ``(n_rot, n_x, n_y)`` score volume is one
    gather-and-sum over ``(n_rot, n_x, n_y, K)`` indices.
    """
    res = xy_step_m / max(1, round(xy_step_m / 0.05))
    shift = round(xy_step_m / res)
    S, lo = _score_field(model, res, sigma_m, margin_m=search_xy_m + 4 * sigma_m)
    S = np.pad(S, 1)  # zero border: out-of-field points land here after clipping
    lo = lo - res
    n_t = round(search_theta / theta_step)
    thetas = init[2] + theta_step * np.arange(-n_t, n_t + 1)
    n_s = round(search_xy_m / xy_step_m)
    steps = np.arange(-n_s, n_s + 1)
    c, s = np.cos(thetas), np.sin(thetas)
    X = c[:, None] * P[None, :, 0] - s[:, None] * P[None, :, 1] + init[0]  # (R, K)
    Y = s[:, None] * P[None, :, 0] + c[:, None] * P[None, :, 1] + init[1]
    ci = np.round((X - lo[0]) / res).astype(np.int64)
    ri = np.round((Y - lo[1]) / res).astype(np.int64)
    cols = ci[:, None, None, :] + shift * steps[None, :, None, None]  # (R, nx, 1, K)
    rows = ri[:, None, None, :] + shift * steps[None, None, :, None]  # (R, 1, ny, K)
    cols = np.minimum(np.maximum(cols, 0), S.shape[1] - 1)
    rows = np.minimum(np.maximum(rows, 0), S.shape[0] - 1)
    vol = S[rows, cols].sum(axis=3)  # (R, nx, ny)
    peaks = (vol == _max_filter3(vol)) & (vol > 0)
    idx = np.flatnonzero(peaks)
    order = idx[np.argsort(-vol.reshape(-1)[idx], kind="stable")][:n_best]
    out = []
    for f in order:
        a, b, e = np.unravel_index(f, vol.shape)
        out.append(
            np.array(
                [
                    init[0] + steps[b] * xy_step_m,
                    init[1] + steps[e] * xy_step_m,
                    _wrap(float(thetas[a])),
                ]
            )
        )
    return out


def _refine_all(
    P: FloatArray,
    model: WallModel,
    starts: list[FloatArray],
    gates_m: tuple[float, ...],
    cauchy_m: float,
    iters: int,
    tol: float,
) -> list[tuple[FloatArray, int]]:
    """Robust point-to-line Gauss–Newton ICP from each of ``starts``; ``[(T, iterations)]``.

    Each transformed point ``x = R p + t`` is matched to its closest point ``c`` on Q's
    polyline (within the current gate); the residual ``e = x − c`` costs ``ρ(eᵀ W e)`` with
    ``W = n nᵀ`` inside a segment (point-to-line) and ``I`` at a vertex (point-to-point), ``ρ``
    Cauchy with scale ``cauchy_m``. The 3×3 normal equations in ``(dx, dy, dθ)`` are summed over
    all matches at once and the step composed on the left. The gate shrinks
    through ``gates_m``, one stage per gate, each run to convergence.

    All starts run together: the per-point work of every running hypothesis (closest points,
    weights, the normal equations' terms) is one set of array operations and the 3×3 solves
    one batched call, while each hypothesis keeps its own sums and stopping, so a start gives
    the same numbers alone as with others (a search refines six at once: 7.8 -> 6.1 ms).
    """
    Ts = [np.asarray(s, dtype=np.float64).copy() for s in starts]
    totals = [0] * len(Ts)
    K = len(P)
    c2 = cauchy_m * cauchy_m
    for gate in gates_m:
        run = list(range(len(Ts)))
        for _ in range(iters):
            if not run:
                break
            X = np.concatenate([_transform(P, Ts[h]) for h in run])
            c, dist, inside, k = _closest(X, model)
            m = dist <= gate
            keep: list[int] = []
            counts: list[int] = []
            for a, h in enumerate(run):
                totals[h] += 1
                n = int(m[a * K : (a + 1) * K].sum())
                if n >= 3:
                    keep.append(h)
                    counts.append(n)
                else:
                    m[a * K : (a + 1) * K] = False
            if not keep:
                break
            x = X[m]
            e = x - c[m]
            W = _weights(model, inside[m], k[m])
            We = (W @ e[:, :, None])[:, :, 0]
            r2 = (e * We).sum(axis=1)
            w = 1.0 / (1.0 + r2 / c2)
            J = np.zeros((len(x), 2, 3))
            J[:, 0, 0] = 1.0
            J[:, 1, 1] = 1.0
            J[:, 0, 2] = -x[:, 1]
            J[:, 1, 2] = x[:, 0]
            wJt = J.transpose(0, 2, 1) * w[:, None, None]  # (n, 3, 2)
            HH = wJt @ (W @ J)
            gg = wJt @ We[:, :, None]
            # each hypothesis's sums over its own rows (a segmented sum adds in another order)
            spans = list(itertools.pairwise(np.concatenate([[0], np.cumsum(counts)])))
            Hs = np.stack([HH[lo:hi].sum(axis=0) for lo, hi in spans])
            gs = np.stack([gg[lo:hi].sum(axis=0)[:, 0] for lo, hi in spans])
            Hs[:, [0, 1, 2], [0, 1, 2]] += 1e-6 * np.asarray(counts, dtype=np.float64)[:, None]
            deltas: list[FloatArray | None]
            try:
                deltas = list(-np.linalg.solve(Hs, gs[:, :, None])[:, :, 0])
            except np.linalg.LinAlgError:  # one is singular: solve them one by one
                deltas = []
                for a in range(len(counts)):
                    try:
                        deltas.append(-np.linalg.solve(Hs[a], gs[a]))
                    except np.linalg.LinAlgError:
                        deltas.append(None)
            nxt: list[int] = []
            for h, delta in zip(keep, deltas, strict=True):
                if delta is None:
                    continue
                T = Ts[h]
                R = _rot(float(delta[2]))
                Ts[h] = np.array([*(R @ T[:2] + delta[:2]), _wrap(T[2] + float(delta[2]))])
                if np.abs(delta).max() >= tol:
                    nxt.append(h)
            run = nxt
    return list(zip(Ts, totals, strict=True))


@dataclass(frozen=True)
class _Score:
    inliers: int
    residual_m: float
    conditioning: float


def _evaluate(P: FloatArray, model: WallModel, T: FloatArray, inlier_m: float) -> _Score:
    """Inliers of P under T (within ``inlier_m`` of Q's polyline), their RMS distance, and the
    smallest eigenvalue of their mean translational weight (``Σ W / n``)."""
    X = _transform(P, T)
    _, dist, inside, k = _closest(X, model)
    ok = dist <= inlier_m
    n = int(ok.sum())
    if n == 0:
        return _Score(0, np.inf, 0.0)
    Ht = _weights(model, inside[ok], k[ok]).sum(axis=0) / n
    cond = float(np.linalg.eigvalsh(Ht)[0])
    return _Score(n, float(np.sqrt(np.mean(dist[ok] ** 2))), cond)


def align(
    P: ArrayLike,
    Q: ArrayLike,
    init: ArrayLike = (0.0, 0.0, 0.0),
    search_xy_m: float = 1.2,
    search_theta: float = np.deg2rad(36.0),
    xy_step_m: float = 0.1,
    theta_step: float = np.deg2rad(2.0),
    sigma_m: float = 0.08,
    n_hypotheses: int = 5,
    gates_m: tuple[float, ...] = (0.5,),
    cauchy_m: float = 0.05,
    iters: int = 20,
    tol: float = 1e-4,
    inlier_m: float = 0.06,
    min_inliers: int = 12,
    min_overlap: float = 0.5,
    min_overlap_q: float = 0.5,
    max_residual_m: float = 0.04,
    min_conditioning: float = 0.12,
    max_runner_up: float = 1.0,
    distinct_m: float = 0.2,
    distinct_rad: float = np.deg2rad(4.0),
) -> Alignment:
    """Align the sparse points P (another agent's map frame) to Q (this agent's map frame).

    Steps: (1) Q's wall model (:func:`wall_model`); (2) unless both search ranges are 0,
    a coarse search over ``init ± search_xy_m`` (step ``xy_step_m``) × ``init ± search_theta``
    (step ``theta_step``) scored on Q's smoothed distance field (``sigma_m``), keeping the
    ``n_hypotheses`` best local maxima, plus ``init`` itself; (3) each refined by robust
    point-to-line ICP (:func:`_refine_all`); (4) the refined solution with the most inliers (ties:
    lower residual) is returned.

    Acceptance rule (all must hold; ``reason`` names the first that fails):

    * ``inliers ≥ min_inliers`` — an inlier is a point of P within ``inlier_m`` of Q's
      polyline (:func:`wall_model`);
    * ``overlap = inliers / len(P) ≥ min_overlap``;
    * ``residual_m`` (RMS over inliers) ``≤ max_residual_m``;
    * ``conditioning ≥ min_conditioning``: the inliers' walls constrain translation in every
      direction (a single corridor does not);
    * ``overlap_q ≥ min_overlap_q``: the reverse overlap (Q's points on P's walls) too;
    * ``runner_up_overlap < max_runner_up × overlap``: no distinct solution (more than
      ``distinct_m`` or ``distinct_rad`` away) explains P as well (default: a tie rejects).

    Thresholds were chosen on the HouseExpo benchmark (``bench/bench_icp.py``): stricter
    overlaps cut false acceptances of unrelated maps further but reject more true matches.

    Args:
        P: ``(K, 2)`` points [m] to move. Q: ``(N, 2)`` reference points [m] (sparse points
            of this agent, or denser: all its obstacle cells make the normals better).
        init: initial guess ``(x, y, theta)`` of ``T`` mapping P's frame into Q's.
    Returns:
        :class:`Alignment` (``T`` maps P's frame into Q's frame).
    """
    P_ = np.asarray(P, dtype=np.float64).reshape(-1, 2)
    Q_ = np.asarray(Q, dtype=np.float64).reshape(-1, 2)
    T0 = np.asarray(init, dtype=np.float64).reshape(3).copy()
    if len(P_) < 3 or len(Q_) < 3:
        return Alignment(T0, np.inf, 0.0, 0, False, "too few points")
    model = _wall_model_of(Q_)
    starts = [T0]
    if search_xy_m > 0 or search_theta > 0:
        starts += _coarse_search(
            P_,
            model,
            T0,
            search_xy_m,
            search_theta,
            xy_step_m,
            theta_step,
            sigma_m,
            n_hypotheses,
        )
    sols: list[tuple[FloatArray, int, _Score]] = []
    for T, n_it in _refine_all(P_, model, starts, gates_m, cauchy_m, iters, tol):
        sols.append((T, n_it, _evaluate(P_, model, T, inlier_m)))
    order = sorted(range(len(sols)), key=lambda i: (-sols[i][2].inliers, sols[i][2].residual_m))
    T, n_it, sc = sols[order[0]]
    runner = 0
    for i in order[1:]:
        Ti = sols[i][0]
        if (
            np.hypot(*(Ti[:2] - T[:2])) > distinct_m
            or abs(_wrap(float(Ti[2] - T[2]))) > distinct_rad
        ):
            runner = max(runner, sols[i][2].inliers)
    K = len(P_)
    overlap = sc.inliers / K
    runner_up = runner / K
    overlap_q = math.nan  # P's own wall model only for a fit the forward test keeps
    if sc.inliers >= min_inliers and overlap >= min_overlap:
        overlap_q = _evaluate(Q_, wall_model(P_), _inverse(T), inlier_m).inliers / len(Q_)
    reason = "ok"
    if sc.inliers < min_inliers:
        reason = "few inliers"
    elif overlap < min_overlap:
        reason = "low overlap"
    elif overlap_q < min_overlap_q:
        reason = "low reverse overlap"
    elif sc.residual_m > max_residual_m:
        reason = "high residual"
    elif sc.conditioning < min_conditioning:
        reason = "degenerate geometry"
    elif runner_up >= max_runner_up * overlap:
        reason = "ambiguous"
    return Alignment(
        T=T,
        residual_m=sc.residual_m,
        overlap=overlap,
        inliers=sc.inliers,
        accepted=reason == "ok",
        reason=reason,
        iterations=n_it,
        hypotheses=len(starts),
        conditioning=sc.conditioning,
        runner_up_overlap=runner_up,
        overlap_q=overlap_q,
    )

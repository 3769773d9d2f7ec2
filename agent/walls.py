"""A point set as short wall pieces: the model the alignment matches another set's points to.

Two agents' points are different samples of the same walls (a few dozen cells, 0.3–0.5 m
apart, quantised to the map cells), so a point of one set rarely has a true partner in the
other. :func:`wall_model` joins each point to its nearest neighbours by segments: a point of
the other set is then matched to the closest point on a wall (point-to-line), and to a point
only at a corner or an isolated point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class WallModel:
    """Q as a polyline: its points joined to their nearest neighbours by short wall segments.

    Attributes:
        points: ``(N, 2)`` Q [m].
        segments: ``(M, 4)`` ``[ax, ay, bx, by]`` [m]; an isolated point is a zero-length one.
        normals: ``(M, 2)`` unit normals of the segments (arbitrary for zero-length ones).
    """

    points: FloatArray
    segments: FloatArray
    normals: FloatArray


def sq_dists(A: FloatArray, B: FloatArray) -> FloatArray:
    """``(len(A), len(B))`` squared distances (a few hundred points: no tree needed)."""
    dx = A[:, 0:1] - B[None, :, 0]
    dy = A[:, 1:2] - B[None, :, 1]
    out: FloatArray = dx * dx + dy * dy
    return out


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
        return WallModel(Q_, seg, np.tile([0.0, 1.0], (n, 1)))
    kk = min(neighbours + 1, n)
    d2 = sq_dists(Q_, Q_)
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
    return WallModel(Q_, seg, normals)


_MODELS: dict[tuple[int, int], WallModel] = {}


def wall_model_of(Q: FloatArray) -> WallModel:
    """`wall_model` of ``Q``, memoised on its bytes: an agent aligns every neighbour's points
    to the same own points until it re-extracts them."""
    key = (hash(Q.tobytes()), len(Q))
    hit = _MODELS.get(key)
    if hit is None or not np.array_equal(hit.points, Q):
        if len(_MODELS) >= 4:
            _MODELS.pop(next(iter(_MODELS)))
        hit = _MODELS[key] = wall_model(Q)
    return hit


def closest(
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


def weights(model: WallModel, inside: NDArray[np.bool_], k: NDArray[np.int64]) -> FloatArray:
    """Residual weights: ``n nᵀ`` inside a segment (slides along the wall), ``I`` at a vertex."""
    n = model.normals[k]
    W: FloatArray = np.where(
        inside[:, None, None], n[:, :, None] * n[:, None, :], np.eye(2)[None, :, :]
    )
    return W

"""A point set as short wall pieces: the model the alignment matches another set's points to.

Two agents' points are different samples of the same walls (a few dozen cells, 0.3–0.5 m
apart, quantised to the map cells), so a point of one set rarely has a true partner in the
other. :func:`wall_model` joins each point to its nearest neighbours by segments: a point of
the other set is then matched to the closest point on a wall (point-to-line), and to a point
only at a corner or an isolated point (the matching is the C kernels' of `agent.icp` and
`agent.acceptance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

import agent._align as _kernels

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


def wall_model(Q: ArrayLike, max_link: float = 1.6) -> WallModel:
    """Join each point of Q to its two nearest within ``max_link`` × median spacing.

    Sparse points extracted from a map lie about one spacing apart along each wall, so a wall
    becomes a chain of segments and a corner a vertex shared by two of them; a gap (a door, the
    edge of what was seen) is longer than the link limit and stays open. Points with no
    neighbour in reach become zero-length segments (matched point-to-point). The segments are
    the links as sorted unique pairs of point indices, then the isolated points in order (the
    C kernel ``ns_wall_model``).
    """
    Q_ = np.ascontiguousarray(np.asarray(Q, dtype=np.float64).reshape(-1, 2))
    n = len(Q_)
    if n < 2:
        seg = np.concatenate([Q_, Q_], axis=1)
        return WallModel(Q_, seg, np.tile([0.0, 1.0], (n, 1)))
    near = np.empty(3 * n, dtype=np.int32)
    dist = np.empty(3 * n)
    keys = np.empty(2 * n, dtype=np.int64)
    segments = np.empty((3 * n, 4))
    normals = np.empty((3 * n, 2))
    m = _kernels.wall_model(Q_, float(max_link), near, dist, keys, segments, normals)
    return WallModel(Q_, segments[:m].copy(), normals[:m].copy())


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

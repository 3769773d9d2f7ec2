"""Scan matching."""

from __future__ import annotations

import math

import numpy as np
from numpy.random import Generator
from numpy.typing import NDArray

from agent.slam_map import UNKNOWN, MapArray
from protocol.geometry import wrap_angle_atan2

FloatArray = NDArray[np.float64]

_PAD = 2


def padded(grid: MapArray) -> MapArray:
    """``grid`` with a border of unknown cells, so off-map hit points score 127."""
    out = np.full((grid.shape[0] + 2 * _PAD, grid.shape[1] + 2 * _PAD), UNKNOWN, dtype=grid.dtype)
    out[_PAD:-_PAD, _PAD:-_PAD] = grid
    return out


def _bilinear_table(grid_padded: NDArray[np.generic]) -> NDArray[np.float32]:
    """Per-cell coefficients of the bilinear patch whose lower-left sample is that cell.

    Column ``i`` of the ``(4, H*W)`` result holds ``a, b, c, d`` with ``a = g00``,
    ``b = g01 - g00``, ``c = g10 - g00``, ``d = g11 - g10 - g01 + g00`` (``g01`` one column
    right, ``g10`` one row up), so the map between the four cell centres reads
    ``a + b fx + fy (c + d fx)``: four gathers and six products and sums per point. The last
    row and column hold partial coefficients; :func:`score_poses` clips points off them.
    """
    wp = grid_padded.shape[1]
    g = grid_padded.reshape(-1).astype(np.float32)
    out = np.zeros((4, g.size), dtype=np.float32)
    out[0] = g
    np.subtract(g[1:], g[:-1], out=out[1, :-1])
    np.subtract(g[wp:], g[:-wp], out=out[2, :-wp])
    np.subtract(out[1, wp:-1], out[1, : -wp - 1], out=out[3, : -wp - 1])
    return out


class _Scorer:
    """tinySLAM's score of candidate poses for one fixed scan on one fixed padded map.

    Holds what does not change between the random walk's rounds: the homogeneous points
    ``[px/c, py/c, 1]`` and, for bilinear reads, the coefficient table of
    :func:`_bilinear_table`. One call stacks the x and y rows of every candidate's transform
    into one ``(2C, 3)`` matrix, so a single matrix product gives all ``(C, P)`` cell
    coordinates. Bilinear reads run in float32 (cell coordinates to ~1e-5 cell, the mean in
    float64): half the memory traffic of float64, and the closed-loop ATE of
    ``tests/test_slam.py`` (six seeds) is unchanged to 0.1 mm.
    """

    def __init__(
        self, grid_padded: NDArray[np.generic], cell_m: float, points_body: FloatArray, interp: str
    ) -> None:
        if interp not in ("nearest", "bilinear", "bspline"):
            raise ValueError(f"unknown interp {interp!r}")
        self.hp, self.wp = grid_padded.shape
        self.dtype = np.float32 if interp == "bilinear" else np.float64
        self.cell_m, self.interp = cell_m, interp
        self.n_points = len(points_body)
        P = np.empty((3, self.n_points), dtype=self.dtype)
        P[0:2] = np.asarray(points_body, dtype=np.float64).T / cell_m
        P[2] = 1.0
        self.P = P
        self.flat = grid_padded.reshape(-1)
        self.table = _bilinear_table(grid_padded) if interp == "bilinear" else None
        # cell coordinates of the map-frame origin; bilinear and B-spline read from the cell
        # centres, i.e. half a cell lower
        half = 0.5 if interp != "nearest" else 0.0
        self.ox = (self.wp - 2 * _PAD) / 2.0 + _PAD - half
        self.oy = (self.hp - 2 * _PAD) / 2.0 + _PAD - half

    def _coords(self, poses: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(C, P)`` x and y of every candidate's hit points [cells of the padded map]."""
        n = len(poses)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        A = np.empty((2 * n, 3), dtype=self.dtype)
        A[:n, 0] = c
        A[:n, 1] = -s
        A[:n, 2] = poses[:, 0] / self.cell_m + self.ox
        A[n:, 0] = s
        A[n:, 1] = c
        A[n:, 2] = poses[:, 1] / self.cell_m + self.oy
        XY = A @ self.P
        return XY[:n], XY[n:]

    def __call__(self, poses: FloatArray) -> FloatArray:
        """``(C,)`` scores in 0..255 of the ``(C, 3)`` candidate poses (lower = better)."""
        X, Y = self._coords(poses)
        hp, wp = self.hp, self.wp
        npts = max(self.n_points, 1)
        if self.interp == "nearest":
            ix = np.minimum(np.maximum(X, 0), wp - 1).astype(np.intp)
            iy = np.minimum(np.maximum(Y, 0), hp - 1).astype(np.intp)
            vals = self.flat[iy * wp + ix]
            out: FloatArray = vals.sum(axis=1, dtype=np.int64) / npts
            return out
        if self.table is not None:  # bilinear
            np.minimum(np.maximum(X, 0.0, out=X), wp - 2.000001, out=X)  # np.clip's wrapper
            np.minimum(np.maximum(Y, 0.0, out=Y), hp - 2.000001, out=Y)  # costs more than this
            x0 = np.floor(X)
            y0 = np.floor(Y)
            fx = X - x0
            fy = Y - y0
            i00 = (y0 * wp + x0).astype(np.intp)
            a, b, c, d = self.table
            v = a[i00] + fx * b[i00] + fy * (c[i00] + fx * d[i00])
            out = v.sum(axis=1, dtype=np.float64) / npts
            return out
        # quadratic B-spline on the cell centres: C1-smooth, so a wall between two cell
        # centres is not pulled onto one of them (bilinear's minimum always sits on a centre).
        X = np.clip(X, 1, wp - 2)
        Y = np.clip(Y, 1, hp - 2)
        xi = np.rint(X)
        yi = np.rint(Y)
        tx = X - xi
        ty = Y - yi
        wx = ((0.5 - tx) ** 2 * 0.5, 0.75 - tx**2, (0.5 + tx) ** 2 * 0.5)
        wy = ((0.5 - ty) ** 2 * 0.5, 0.75 - ty**2, (0.5 + ty) ** 2 * 0.5)
        i0 = yi.astype(np.intp) * wp + xi.astype(np.intp)
        g = self.flat.astype(np.float64)
        acc = np.zeros_like(X)
        for j in (-1, 0, 1):
            row = i0 + j * wp
            acc += wy[j + 1] * (wx[0] * g[row - 1] + wx[1] * g[row] + wx[2] * g[row + 1])
        out = acc.sum(axis=1) / npts
        return out


def score_poses(
    grid_padded: MapArray,
    cell_m: float,
    points_body: FloatArray,
    poses: FloatArray,
    interp: str = "nearest",
) -> FloatArray:
    """tinySLAM's score of each candidate pose: mean map value at the hit points (lower = better).

    Args:
        grid_padded: the map from :func:`padded` (uint8, or the same values as floats).
        cell_m: cell size [m].
        points_body: ``(P, 2)`` hit points in the body frame [m].
        poses: ``(C, 3)`` candidate poses in the map frame.
        interp: how the map is read between cells: ``"nearest"`` (tinySLAM), ``"bilinear"``, or
            ``"bspline"`` (quadratic B-spline over the 3 x 3 cells around each point).

    Returns:
        ``(C,)`` scores in 0..255.

    All candidates at once: rows of ``A = [cos, -sin, x/c + off]`` times the homogeneous
    points ``[px/c, py/c, 1]`` give the ``(C, P)`` cell coordinates in one matrix product.
    :func:`match_scan` keeps the per-map and per-scan parts between its rounds.
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    return _Scorer(grid_padded, cell_m, points_body, interp)(poses)


def match_scan(
    grid: MapArray,
    cell_m: float,
    points_body: FloatArray,
    start_pose: tuple[float, ...],
    rng: Generator,
    sigma_xy_m: float = 0.1,
    sigma_theta_rad: float = math.radians(20.0),
    n_steps: int = 1000,
    batch: int = 50,
    patience: int = 2,
    interp: str = "nearest",
) -> tuple[tuple[float, float, float], float]:
    """Monte Carlo random-walk scan matching from ``start_pose`` (batched tinySLAM search).

    Args:
        grid: the uint8 map.
        cell_m: cell size [m].
        points_body: ``(P, 2)`` hit points in the body frame [m].
        start_pose: where the walk starts (map frame; x, y [m], yaw [rad]).
        rng: the random generator (seeded by the caller).
        sigma_xy_m, sigma_theta_rad: initial step sizes [m], [rad]; halved when stalled.
        n_steps: how many candidate poses are scored in all.
        batch: candidates scored per round in one vectorised expression.
        patience: rounds without improvement before both sigmas halve.
        interp: how the map is read between cells (see :func:`score_poses`).

    Returns:
        ``(best_pose, best_score)``; the start pose when nothing scored better.

    The start pose is scored together with the first round (row 0 of one batch), which gives
    the same numbers as scoring it alone first: candidates do not depend on scores.
    """
    score = _Scorer(padded(grid), cell_m, points_body, interp)
    best = np.array(start_pose[:3], dtype=np.float64)
    sig = np.array([sigma_xy_m, sigma_xy_m, sigma_theta_rad])
    n_rounds = max(0, -(-(n_steps - 1) // batch))  # the start pose counts as one step
    best_s = math.inf
    stalled = 0
    for r in range(n_rounds):
        cand = best + rng.standard_normal((batch, 3)) * sig
        if r == 0:
            both = score(np.concatenate([best[None, :], cand]))
            best_s, sc = float(both[0]), both[1:]
        else:
            sc = score(cand)
        k = int(np.argmin(sc))
        if sc[k] < best_s:
            best, best_s, stalled = cand[k], float(sc[k]), 0
        else:
            stalled += 1
            if stalled >= patience:
                sig *= 0.5
                stalled = 0
    if n_rounds == 0:
        best_s = float(score(best[None, :])[0])
    return (float(best[0]), float(best[1]), wrap_angle_atan2(float(best[2]))), best_s

"""Scan matching: tinySLAM's score of a pose and its Monte Carlo random-walk search.

The score of a pose is the mean map value at the scan's hit points (lower is better), read
at the nearest cell (tinySLAM) or bilinearly between cell centres; :class:`Scorer` computes it
for a whole ``(C, 3)`` batch of candidate poses in one expression. :func:`match_scan` is
tinySLAM's random walk, batched: each round draws ``batch`` Gaussian candidates around the
best pose so far and scores them at once; after ``patience`` rounds without improvement both
sigmas halve (tinySLAM halves them when its walk stalls). Poses are map-frame
(x [m], y [m], yaw [rad]); points are body-frame [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.random import Generator
from numpy.typing import NDArray

from agent.slam_map import UNKNOWN, MapArray
from protocol.geometry import wrap_angle_atan2

FloatArray = NDArray[np.float64]
Interp = Literal["nearest", "bilinear"]

_PAD = 2


@dataclass(frozen=True)
class MatchConfig:
    """The random walk: initial step sizes ``sigma_xy_m`` [m] and ``sigma_theta_rad`` [rad],
    ``n_steps`` candidate poses scored in all, ``batch`` per round, ``patience`` rounds
    without improvement before both sigmas halve, and ``interp``, how the map is read
    between cells."""

    sigma_xy_m: float
    sigma_theta_rad: float
    n_steps: int
    batch: int
    patience: int
    interp: Interp


def _padded(grid: MapArray) -> MapArray:
    """``grid`` with a border of unknown cells, so off-map hit points score 127."""
    out = np.full((grid.shape[0] + 2 * _PAD, grid.shape[1] + 2 * _PAD), UNKNOWN, dtype=grid.dtype)
    out[_PAD:-_PAD, _PAD:-_PAD] = grid
    return out


def _bilinear_table(grid_padded: MapArray) -> NDArray[np.float32]:
    """Per-cell coefficients of the bilinear patch whose lower-left sample is that cell.

    Column ``i`` of the ``(4, H*W)`` result holds ``a, b, c, d`` with ``a = g00``,
    ``b = g01 - g00``, ``c = g10 - g00``, ``d = g11 - g10 - g01 + g00`` (``g01`` one column
    right, ``g10`` one row up), so the map between the four cell centres reads
    ``a + b fx + fy (c + d fx)``: four gathers and six products and sums per point. The last
    row and column hold partial coefficients; :class:`Scorer` clips points off them.
    """
    wp = grid_padded.shape[1]
    g = grid_padded.reshape(-1).astype(np.float32)
    out = np.zeros((4, g.size), dtype=np.float32)
    out[0] = g
    np.subtract(g[1:], g[:-1], out=out[1, :-1])
    np.subtract(g[wp:], g[:-wp], out=out[2, :-wp])
    np.subtract(out[1, wp:-1], out[1, : -wp - 1], out=out[3, : -wp - 1])
    return out


class Scorer:
    """tinySLAM's score of candidate poses for one fixed scan on one fixed map.

    Holds what does not change between the random walk's rounds: the map with a border of
    unknown cells, the homogeneous points ``[px/c, py/c, 1]`` and, for bilinear reads, the
    coefficient table of :func:`_bilinear_table`. One call stacks the x and y rows of every
    candidate's transform into one ``(2C, 3)`` matrix, so a single matrix product gives all
    ``(C, P)`` cell coordinates. Bilinear reads run in float32 (the mean in float64): half the
    memory traffic, for an error of ~1e-5 of a level.
    """

    def __init__(
        self, grid: MapArray, cell_m: float, points_body: FloatArray, interp: Interp
    ) -> None:
        if interp not in ("nearest", "bilinear"):
            raise ValueError(f"unknown interp {interp!r}")
        grid_padded = _padded(grid)
        self.hp, self.wp = grid_padded.shape
        self.dtype = np.float32 if interp == "bilinear" else np.float64
        self.cell_m = cell_m
        self.n_points = len(points_body)
        P = np.empty((3, self.n_points), dtype=self.dtype)
        P[0:2] = np.asarray(points_body, dtype=np.float64).T / cell_m
        P[2] = 1.0
        self.P = P
        self.flat = grid_padded.reshape(-1)
        self.table = _bilinear_table(grid_padded) if interp == "bilinear" else None
        # cell coordinates of the map-frame origin; bilinear reads are from the cell centres,
        # i.e. half a cell lower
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
        X, Y = self._coords(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        npts = max(self.n_points, 1)
        if self.table is None:
            ix = np.minimum(np.maximum(X, 0), self.wp - 1).astype(np.intp)
            iy = np.minimum(np.maximum(Y, 0), self.hp - 1).astype(np.intp)
            vals = self.flat[iy * self.wp + ix]
            out: FloatArray = vals.sum(axis=1, dtype=np.int64) / npts
            return out
        return self._bilinear(X, Y, self.table) / npts

    def _bilinear(self, X: FloatArray, Y: FloatArray, table: NDArray[np.float32]) -> FloatArray:
        """``(C,)`` sums of the bilinear reads at the ``(C, P)`` cell coordinates."""
        hp, wp = self.hp, self.wp
        np.minimum(np.maximum(X, 0.0, out=X), wp - 2.000001, out=X)  # np.clip's wrapper
        np.minimum(np.maximum(Y, 0.0, out=Y), hp - 2.000001, out=Y)  # costs more than this
        x0 = np.floor(X)
        y0 = np.floor(Y)
        fx = X - x0
        fy = Y - y0
        i00 = (y0 * wp + x0).astype(np.intp)
        a, b, c, d = table
        v = a[i00] + fx * b[i00] + fy * (c[i00] + fx * d[i00])
        out: FloatArray = v.sum(axis=1, dtype=np.float64)
        return out


def match_scan(
    grid: MapArray,
    cell_m: float,
    points_body: FloatArray,
    start_pose: tuple[float, float, float],
    rng: Generator,
    config: MatchConfig,
) -> tuple[tuple[float, float, float], float]:
    """Monte Carlo random-walk scan matching of the ``(P, 2)`` hit points from
    ``start_pose``; ``rng`` draws the candidates.

    Returns ``(best_pose, best_score)``; the start pose when nothing scored better. The start
    pose is scored together with the first round (row 0 of one batch), which gives the same
    numbers as scoring it alone first: candidates do not depend on scores.
    """
    score = Scorer(grid, cell_m, points_body, config.interp)
    best = np.array(start_pose[:3], dtype=np.float64)
    sig = np.array([config.sigma_xy_m, config.sigma_xy_m, config.sigma_theta_rad])
    batch = config.batch
    n_rounds = max(0, -(-(config.n_steps - 1) // batch))  # the start pose counts as one step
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
            if stalled >= config.patience:
                sig *= 0.5
                stalled = 0
    if n_rounds == 0:
        best_s = float(score(best[None, :])[0])
    return (float(best[0]), float(best[1]), wrap_angle_atan2(float(best[2]))), best_s

"""Scan matching: tinySLAM's score of a pose and its Monte Carlo random-walk search.

The score of a pose is the mean map value at the scan's hit points (lower is better), read
at the nearest cell (tinySLAM) or bilinearly between cell centres; :class:`Scorer` computes it
for a ``(C, 3)`` batch of candidate poses. :func:`match_scan` is tinySLAM's random walk, in
rounds: each round draws ``batch`` Gaussian candidates around the best pose so far and keeps
the best of them if it beats that pose; after ``patience`` rounds without improvement both
sigmas halve (tinySLAM halves them when its walk stalls). Both run as C kernels
(``agent/csrc/slam.c``). Poses are map-frame (x [m], y [m], yaw [rad]); points are body-frame
[m].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.random import Generator
from numpy.typing import NDArray

import agent._slam as _kernels
from agent.slam_map import MapArray
from protocol.geometry import wrap_angle_atan2

FloatArray = NDArray[np.float64]
Interp = Literal["nearest", "bilinear"]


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


_INTERP_CODES = {"nearest": 0, "bilinear": 1}


class Scorer:
    """tinySLAM's score of candidate poses for one fixed scan on one map, in the C kernel
    ``ns_score_poses`` (``agent/csrc/slam.c``; its numpy reference is in
    ``tests/reference_slam.py``).

    Holds the points divided by the cell side, float32 for bilinear reads (the reads run in
    float32, the mean in float64: an error of ~1e-5 of a level), float64 for nearest-cell
    reads. Each point reads the four cells around it directly, so nothing is built per map;
    the map is read when called, not copied. Off-map points read 127 (unknown).
    """

    def __init__(
        self, grid: MapArray, cell_m: float, points_body: FloatArray, interp: Interp
    ) -> None:
        if interp not in _INTERP_CODES:
            raise ValueError(f"unknown interp {interp!r}")
        if grid.dtype != np.uint8 or grid.ndim != 2:
            raise ValueError("the map must be a 2-D uint8 array")
        self.grid = np.ascontiguousarray(grid)
        self.cell_m = cell_m
        self.interp = _INTERP_CODES[interp]
        pts = np.asarray(points_body, dtype=np.float64).reshape(-1, 2)
        self.n_points = len(pts)
        dtype = np.float32 if interp == "bilinear" else np.float64
        #: ``(2, P)``: the x row, then the y row [cells]
        self.points = np.ascontiguousarray(pts.T / cell_m, dtype=dtype)

    def __call__(self, poses: FloatArray) -> FloatArray:
        """``(C,)`` scores in 0..255 of the ``(C, 3)`` candidate poses (lower = better)."""
        p = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(p))
        rows, cols = self.grid.shape
        _kernels.score(
            self.grid, rows, cols, self.cell_m, self.interp, self.points, self.n_points, p,
            len(p), out,
        )  # fmt: skip
        return out

    def walk(
        self, start: tuple[float, float, float], normals: FloatArray, config: MatchConfig
    ) -> tuple[tuple[float, float, float], float]:
        """The random walk of :func:`match_scan` from ``start`` over the ``(rounds, batch, 3)``
        standard normal draws: ``(best pose, yaw unwrapped; its score)``."""
        z = np.ascontiguousarray(normals, dtype=np.float64)
        rows, cols = self.grid.shape
        pose, best = _kernels.random_walk(
            self.grid, rows, cols, self.cell_m, self.interp, self.points, self.n_points,
            start, z, z.shape[0], z.shape[1], config.sigma_xy_m, config.sigma_theta_rad,
            config.patience,
        )  # fmt: skip
        return pose, best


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

    Returns ``(best_pose, best_score)``; the start pose when nothing scored better. The
    normal draws do not depend on the scores (only the candidates made of them do), so every
    round's draws are taken at once (the generator gives the same numbers as drawing them
    round by round) and the walk runs in the C kernel ``ns_random_walk``.
    """
    score = Scorer(grid, cell_m, points_body, config.interp)
    start = (float(start_pose[0]), float(start_pose[1]), float(start_pose[2]))
    batch = config.batch
    n_rounds = max(0, -(-(config.n_steps - 1) // batch))  # the start pose counts as one step
    normals = rng.standard_normal((n_rounds, batch, 3)) if n_rounds else np.zeros((0, batch, 3))
    (x, y, yaw), best_s = score.walk(start, normals, config)
    return (x, y, wrap_angle_atan2(yaw)), best_s

"""What map alignment takes and gives: its parameters (:class:`AlignConfig`) and its result
(:class:`Alignment`).

A transform ``T = (x, y, theta)`` [m, m, rad] maps points ``p`` of P's frame into Q's frame as
``R(theta) p + (x, y)`` (see :mod:`protocol.geometry`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AlignConfig:
    """The parameters of :func:`agent.icp.align`; the defaults are the blind search the swarm
    flies (the swarm derives its refinement and its layout-window search from them). The
    acceptance thresholds were chosen on the HouseExpo pairs of ``bench/bench_icp.py``.

    Attributes:
        search_xy_m: coarse search: translation range ± around the initial guess [m] (both
            ranges 0: no search, the initial guess is refined only).
        search_theta_rad: coarse search: rotation range ± around the initial guess [rad].
        xy_step_m: coarse search: translation step of the grid [m].
        theta_step_rad: coarse search: rotation step of the grid [rad].
        sigma_m: coarse search: width of the smoothed distance field scoring the grid [m].
        n_hypotheses: coarse search: the best local maxima of the grid refined (besides the
            initial guess).
        gate_m: refinement: a point farther than this from Q's walls is not matched [m].
        cauchy_m: refinement: scale of the Cauchy weights of the residuals [m].
        iterations: refinement: at most this many Gauss–Newton steps.
        step_tol: refinement: stops when no component of a step reaches this [m, rad].
        inlier_m: acceptance: an inlier is a point of P this close to Q's walls [m].
        min_inliers: acceptance: at least this many inliers (sparse sets early on are small;
            the swarm's confirmation guards against wrong fits).
        min_overlap: acceptance: at least this fraction of P's points are inliers.
        min_overlap_q: acceptance: at least this fraction of Q's points are inliers of P's
            walls (the reverse overlap).
        max_residual_m: acceptance: at most this RMS distance of the inliers [m].
        min_conditioning: acceptance: the inliers' walls constrain translation in every
            direction at least this much (a single corridor does not).
        max_runner_up: acceptance: a distinct solution explaining this fraction of the best's
            inliers makes the match ambiguous (1: a tie rejects).
        distinct_m: a solution farther than this from the best is distinct [m] ...
        distinct_rad: ... or turned more than this [rad].
    """

    search_xy_m: float = 1.2
    search_theta_rad: float = np.deg2rad(36.0)
    xy_step_m: float = 0.1
    theta_step_rad: float = np.deg2rad(2.0)
    sigma_m: float = 0.08
    n_hypotheses: int = 5
    gate_m: float = 0.5
    cauchy_m: float = 0.05
    iterations: int = 20
    step_tol: float = 1e-4
    inlier_m: float = 0.06
    min_inliers: int = 8
    min_overlap: float = 0.5
    min_overlap_q: float = 0.5
    max_residual_m: float = 0.04
    min_conditioning: float = 0.12
    max_runner_up: float = 1.0
    distinct_m: float = 0.2
    distinct_rad: float = np.deg2rad(4.0)

    @property
    def searches(self) -> bool:
        """Whether a coarse search runs (a range is not 0)."""
        return self.search_xy_m > 0 or self.search_theta_rad > 0


@dataclass(frozen=True)
class Alignment:
    """Result of aligning P to Q.

    Attributes:
        T: ``(3,)`` (x [m], y [m], theta [rad]) mapping P's frame into Q's frame.
        residual_m: RMS distance [m] of the inliers to Q's model (point-to-line where Q's
            point lies on a wall, point-to-point at corners; plain point distance for
            :func:`agent.icp.icp_point_to_point`).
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

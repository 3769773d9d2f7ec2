"""Whether a fit of P to Q is right: the checks that accept or reject an alignment.

A fit is accepted only when the inlier count, the overlap both ways, the residual, the
geometric conditioning and the uniqueness all say it is right (:func:`judge`, the rules in
:class:`agent.alignment.AlignConfig`). :func:`inliers_within_reach` bounds the inliers of
any fit within a window beforehand, so that a search that cannot be accepted need not run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

import agent._align as _kernels
from agent.alignment import AlignConfig, Alignment
from agent.walls import WallModel, wall_model, wall_model_of
from protocol.geometry import invert, wrap_angle

FloatArray = NDArray[np.float64]

#: the rejections that say the two sets share too few walls, not that the transform is wrong
SHARED_TOO_LITTLE = ("few inliers", "low overlap", "low reverse overlap")


@dataclass(frozen=True)
class Score:
    """How well one transform fits P to Q's walls."""

    inliers: int
    residual_m: float
    conditioning: float


@dataclass(frozen=True)
class Fit:
    """A refined hypothesis: its transform, the iterations it took and its score."""

    T: FloatArray
    iterations: int
    score: Score


def evaluate(P: FloatArray, model: WallModel, T: FloatArray, inlier_m: float) -> Score:
    """Inliers of P under T (within ``inlier_m`` of Q's polyline), their RMS distance, and the
    smallest eigenvalue of their mean translational weight (``Σ W / n``); the distances and
    the sum of the weights are the C kernel ``ns_fit_score``'s."""
    P_ = np.ascontiguousarray(P, dtype=np.float64)
    dist = np.empty(len(P_))
    w_sum = np.empty((2, 2))
    T_ = np.ascontiguousarray(T, dtype=np.float64)
    n = _kernels.fit_score(P_, T_, model.segments, model.normals, inlier_m, dist, w_sum)
    if n == 0:
        return Score(0, np.inf, 0.0)
    cond = float(np.linalg.eigvalsh(w_sum / n)[0])
    return Score(n, float(np.sqrt(np.mean(dist[dist <= inlier_m] ** 2))), cond)


def judge(
    P: FloatArray, Q: FloatArray, fits: Sequence[Fit], hypotheses: int, config: AlignConfig
) -> Alignment:
    """The best of ``fits`` (most inliers, ties: lower residual), accepted when every check
    holds; ``reason`` names the first that fails.

    The checks, in order: ``inliers ≥ min_inliers``; ``overlap = inliers / len(P) ≥
    min_overlap``; the reverse overlap (Q's points on P's walls) ``≥ min_overlap_q``;
    ``residual_m ≤ max_residual_m``; ``conditioning ≥ min_conditioning``; and no distinct fit
    explaining P as well (``runner_up_overlap < max_runner_up × overlap``).
    """
    best, runner = _best_and_runner_up(fits, config)
    sc = best.score
    K = len(P)
    overlap = sc.inliers / K
    runner_up = runner / K
    overlap_q = math.nan  # P's own wall model only for a fit the forward test keeps
    if sc.inliers >= config.min_inliers and overlap >= config.min_overlap:
        back = evaluate(Q, wall_model(P), invert(best.T), config.inlier_m)
        overlap_q = back.inliers / len(Q)
    reason = _reason(sc, overlap, overlap_q, runner_up, config)
    return Alignment(
        T=best.T,
        residual_m=sc.residual_m,
        overlap=overlap,
        inliers=sc.inliers,
        accepted=reason == "ok",
        reason=reason,
        iterations=best.iterations,
        hypotheses=hypotheses,
        conditioning=sc.conditioning,
        runner_up_overlap=runner_up,
        overlap_q=overlap_q,
    )


def _best_and_runner_up(fits: Sequence[Fit], config: AlignConfig) -> tuple[Fit, int]:
    """The best fit, and the most inliers of a fit distinct from it (0 when none)."""
    order = sorted(
        range(len(fits)), key=lambda i: (-fits[i].score.inliers, fits[i].score.residual_m)
    )
    best = fits[order[0]]
    T = best.T
    runner = 0
    for i in order[1:]:
        Ti = fits[i].T
        if (
            np.hypot(*(Ti[:2] - T[:2])) > config.distinct_m
            or abs(float(wrap_angle(float(Ti[2] - T[2])))) > config.distinct_rad
        ):
            runner = max(runner, fits[i].score.inliers)
    return best, runner


def _reason(
    sc: Score, overlap: float, overlap_q: float, runner_up: float, config: AlignConfig
) -> str:
    """``"ok"``, or the first check the fit fails."""
    if sc.inliers < config.min_inliers:
        return "few inliers"
    if overlap < config.min_overlap:
        return "low overlap"
    if overlap_q < config.min_overlap_q:
        return "low reverse overlap"
    if sc.residual_m > config.max_residual_m:
        return "high residual"
    if sc.conditioning < config.min_conditioning:
        return "degenerate geometry"
    if runner_up >= config.max_runner_up * overlap:
        return "ambiguous"
    return "ok"


def inliers_within_reach(
    P: ArrayLike,
    Q: ArrayLike,
    T0: ArrayLike,
    shift_m: float,
    turn_rad: float,
    inlier_m: float,
) -> int:
    """An upper bound on `agent.icp.align`'s inlier count of P against Q under any transform
    within ``shift_m`` [m] and ``turn_rad`` [rad] of ``T0`` (x [m], y [m], theta [rad]).

    An inlier lies within ``inlier_m`` of a segment of Q's wall model, so within
    ``inlier_m + L/2`` of a point of Q (L: the model's longest segment); moving the transform
    by at most (shift, turn) moves a point p of P by at most ``shift + |p| turn``. The bound
    counts the points of P that ``T0`` puts within the sum of the two of a point of Q: when
    it is below ``min_inliers``, no alignment inside that window can be accepted, and the
    search need not run.
    """
    P_ = np.asarray(P, dtype=np.float64).reshape(-1, 2)
    Q_ = np.asarray(Q, dtype=np.float64).reshape(-1, 2)
    if len(P_) == 0 or len(Q_) == 0:
        return 0
    seg = wall_model_of(Q_).segments
    longest = float(np.max(np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])))
    T = np.ascontiguousarray(T0, dtype=np.float64).reshape(3)
    reach = inlier_m + 0.5 * longest + shift_m + np.hypot(P_[:, 0], P_[:, 1]) * turn_rad
    # the points T puts within their reach of a point of Q (the C kernel ns_count_near)
    return _kernels.count_near(np.ascontiguousarray(P_), T, np.ascontiguousarray(Q_), reach)

"""ICP map alignment between two agents' sparse points.

* :func:`icp_point_to_point` — the paper's ICP, as written: nearest neighbours, outliers
  beyond a tolerance ignored, the closed-form 2-D step ``theta = atan2(H12 - H21, H11 + H22)``
  of the cross-variance ``H``, iterated to convergence.
* :func:`align` — what the swarm uses. Two agents' points are different samples of the same
  walls, so point-to-point ICP converges to a biased or wrong transform. ``align`` (1) models
  Q as short wall pieces (:mod:`agent.walls`), (2) scores a whole grid of rotation ×
  translation hypotheses around the initial guess in one vectorised lookup into a smoothed
  distance field of those wall pieces, (3) refines the best few peaks by robust point-to-line
  Gauss–Newton ICP (Cauchy weights, a match gate), and (4) accepts the result only when the
  checks of :mod:`agent.acceptance` say it is right.

Point sets are ``(K, 2)`` float arrays [m]; a transform ``T = (x, y, theta)`` [m, m, rad] maps
P's frame into Q's (:mod:`agent.alignment`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

import agent._align as _kernels
from agent.acceptance import Fit, evaluate, judge
from agent.alignment import AlignConfig, Alignment
from agent.points import distance_within
from agent.walls import WallModel, sq_dists, wall_model_of
from protocol.geometry import apply_points, compose, rotation, wrap_angle

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: the paper's ICP accepts a result with at least this many matched points
MIN_MATCHES = 3


# --------------------------------------------------------------------------------------------
# The paper's point-to-point ICP
# --------------------------------------------------------------------------------------------


def _nearest(X: FloatArray, Q: FloatArray, max_dist: float) -> tuple[FloatArray, IntArray]:
    """Each point of X's nearest point of Q: distance [m] (``inf`` beyond ``max_dist``) and
    index (``len(Q)`` then)."""
    d2 = sq_dists(X, Q)
    j = np.argmin(d2, axis=1)
    d = np.sqrt(d2[np.arange(len(X)), j])
    far = d > max_dist
    d[far] = np.inf
    j[far] = len(Q)
    return d, j


def icp_point_to_point(
    P: ArrayLike,
    Q: ArrayLike,
    init: ArrayLike,
    max_dist: float = 0.5,
    iters: int = 50,
    tol: float = 1e-5,
) -> Alignment:
    """The paper's ICP: align P to Q by nearest neighbours and the closed-form 2-D step.

    Each iteration: transform P by the current estimate; match each point to its nearest
    neighbour in Q; ignore matches farther than ``max_dist`` [m] (outliers of this iteration);
    from the matched pairs' centroids ``p̄``, ``q̄`` and centred matrices ``P'``, ``Q'`` form
    ``H = P' Q'ᵀ``; the step is ``θ = atan2(H12 − H21, H11 + H22)``, ``t = q̄ − R(θ) p̄``,
    composed onto the estimate. Stops when the step is below ``tol`` (metres and radians) or
    after ``iters`` iterations. ``accepted`` only says that at least `MIN_MATCHES` matched.
    """
    P_ = np.asarray(P, dtype=np.float64).reshape(-1, 2)
    Q_ = np.asarray(Q, dtype=np.float64).reshape(-1, 2)
    T = np.asarray(init, dtype=np.float64).reshape(3).copy()
    if len(P_) == 0 or len(Q_) == 0:
        return Alignment(T, np.inf, 0.0, 0, False, "empty")
    it = 0
    for it in range(1, iters + 1):
        X = apply_points(T, P_)
        d, j = _nearest(X, Q_, max_dist)
        m = np.isfinite(d)
        if m.sum() < MIN_MATCHES:
            return Alignment(T, np.inf, float(m.mean()), int(m.sum()), False, "few matches", it)
        p, q = X[m], Q_[j[m]]
        pb, qb = p.mean(axis=0), q.mean(axis=0)
        H = (p - pb).T @ (q - qb)  # Σ p' q'ᵀ
        th = float(np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1]))
        t = qb - rotation(th) @ pb
        T = compose((t[0], t[1], th), T)
        if abs(th) < tol and float(np.hypot(*t)) < tol:
            break
    d, _ = _nearest(apply_points(T, P_), Q_, max_dist)
    m = np.isfinite(d)
    n = int(m.sum())
    res = float(np.sqrt(np.mean(d[m] ** 2))) if n else np.inf
    return Alignment(T, res, n / len(P_), n, n >= MIN_MATCHES, "ok", it)


# --------------------------------------------------------------------------------------------
# The coarse search
# --------------------------------------------------------------------------------------------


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
    S = distance_within(~free, math.ceil(4.0 * sigma_m / res_m))
    _kernels.likelihood(S, res_m, sigma_m)  # exp(-(d res / sigma)² / 2), in place
    return S, lo


def _score_volume(
    P: FloatArray, model: WallModel, init: FloatArray, config: AlignConfig
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """The summed field score of P over the search grid, ``(n_rot, n_x, n_y)``, with the
    grid's rotations [rad] and its translation steps (multiples of ``xy_step_m``).

    For every rotation the rotated P is binned once to field cells; every translation of the
    grid is an integer shift of those cells (the translation step is a whole number of field
    cells), so the whole volume is one gather-and-sum over ``(n_rot, n_x, n_y, K)`` cells.
    """
    xy_step_m = config.xy_step_m
    res = xy_step_m / max(1, round(xy_step_m / 0.05))
    shift = round(xy_step_m / res)
    S, lo = _score_field(
        model, res, config.sigma_m, margin_m=config.search_xy_m + 4 * config.sigma_m
    )
    S = np.pad(S, 1)  # zero border: out-of-field points land here after clipping
    lo = lo - res
    n_t = round(config.search_theta_rad / config.theta_step_rad)
    thetas = init[2] + config.theta_step_rad * np.arange(-n_t, n_t + 1)
    n_s = round(config.search_xy_m / xy_step_m)
    steps = np.arange(-n_s, n_s + 1)
    c, s = np.cos(thetas), np.sin(thetas)
    X = c[:, None] * P[None, :, 0] - s[:, None] * P[None, :, 1] + init[0]  # (R, K)
    Y = s[:, None] * P[None, :, 0] + c[:, None] * P[None, :, 1] + init[1]
    ci = np.round((X - lo[0]) / res).astype(np.int64)
    ri = np.round((Y - lo[1]) / res).astype(np.int64)
    # each sum over the K points in numpy's pairwise order (the C kernel ns_score_volume)
    vol: FloatArray = np.empty((len(thetas), len(steps), len(steps)))
    _kernels.score_volume(
        S, S.shape[0], S.shape[1], ci, ri, len(thetas), len(P), shift, len(steps),
        np.empty(len(P)), vol,
    )  # fmt: skip
    return vol, thetas, steps


def coarse_search(
    P: FloatArray, model: WallModel, init: FloatArray, config: AlignConfig
) -> list[FloatArray]:
    """The best ``n_hypotheses`` local maxima of the field score over the grid of rotations ×
    translations around ``init``, best first, as transforms."""
    vol, thetas, steps = _score_volume(P, model, init, config)
    peaks = (vol == _max_filter3(vol)) & (vol > 0)
    idx = np.flatnonzero(peaks)
    order = idx[np.argsort(-vol.reshape(-1)[idx], kind="stable")][: config.n_hypotheses]
    out = []
    for f in order:
        a, b, e = np.unravel_index(f, vol.shape)
        out.append(
            np.array(
                [
                    init[0] + steps[b] * config.xy_step_m,
                    init[1] + steps[e] * config.xy_step_m,
                    float(wrap_angle(float(thetas[a]))),
                ]
            )
        )
    return out


# --------------------------------------------------------------------------------------------
# The refinement
# --------------------------------------------------------------------------------------------


class _Refinement:
    """Robust point-to-line Gauss–Newton ICP from several starts at once.

    Each transformed point ``x = R p + t`` is matched to its closest point ``c`` on Q's
    polyline (within ``gate_m``); the residual ``e = x − c`` costs ``ρ(eᵀ W e)`` with ``W = n
    nᵀ`` inside a segment (point-to-line) and ``I`` at a vertex (point-to-point), ``ρ`` Cauchy
    with scale ``cauchy_m``. The 3×3 normal equations in ``(dx, dy, dθ)`` are summed over all
    matches and the step composed on the left, until it is below ``step_tol``.

    The matching and the sums of every running start are one call of the C kernel
    ``ns_refine_sums`` and the 3×3 solves one batched call, while each start keeps its own
    sums and stopping: a start gives the same numbers alone as with others.
    """

    def __init__(
        self, P: FloatArray, model: WallModel, starts: list[FloatArray], config: AlignConfig
    ) -> None:
        self.P, self.model, self.config = np.ascontiguousarray(P), model, config
        self.Ts = [np.asarray(s, dtype=np.float64).copy() for s in starts]
        self.iterations = [0] * len(self.Ts)

    def run(self) -> list[tuple[FloatArray, int]]:
        """Refine every start to convergence: ``[(T, iterations)]`` in the order of the starts."""
        running = list(range(len(self.Ts)))
        for _ in range(self.config.iterations):
            if not running:
                break
            running = self._iterate(running)
        return list(zip(self.Ts, self.iterations, strict=True))

    def _iterate(self, running: list[int]) -> list[int]:
        """One step of every running start; returns those still running."""
        # 1. match and sum: a start with fewer than three points within the gate stops
        Hs, gs, counts = self._normal_equations(np.array([self.Ts[h] for h in running]))
        keep: list[int] = []
        rows: list[int] = []
        for a, h in enumerate(running):
            self.iterations[h] += 1
            if counts[a] >= 3:
                keep.append(h)
                rows.append(a)
        if not keep:
            return []
        # 2. their steps, 3. composed onto the starts
        return self._step(keep, _solve(Hs[rows], gs[rows]))

    def _normal_equations(self, Ts: FloatArray) -> tuple[FloatArray, FloatArray, list[int]]:
        """The Cauchy-weighted 3×3 ``H`` (with ``1e-6`` × matches on its diagonal) and ``g``
        of each start ``Ts`` (h × 3), summed over its matches, and the matches' count."""
        h = len(Ts)
        Hs = np.empty((h, 3, 3))
        gs = np.empty((h, 3))
        counts = np.empty(h, dtype=np.int32)
        c = self.config
        _kernels.refine_sums(
            self.P, Ts, self.model.segments, self.model.normals, c.gate_m,
            c.cauchy_m * c.cauchy_m, Hs, gs, counts,
        )  # fmt: skip
        return Hs, gs, counts.tolist()

    def _step(self, keep: list[int], deltas: list[FloatArray | None]) -> list[int]:
        """Compose each step onto its start; those whose step reached ``step_tol`` go on."""
        nxt: list[int] = []
        for h, delta in zip(keep, deltas, strict=True):
            if delta is None:
                continue
            T = np.empty(3)
            # `protocol.geometry.compose`, and the step's largest component
            size = _kernels.compose(np.ascontiguousarray(delta), self.Ts[h], T)
            self.Ts[h] = T
            if size >= self.config.step_tol:
                nxt.append(h)
        return nxt


def _solve(Hs: FloatArray, gs: FloatArray) -> list[FloatArray | None]:
    """The steps ``−H⁻¹ g`` of a batch of 3×3 systems; ``None`` for a singular one."""
    try:
        return list(-np.linalg.solve(Hs, gs[:, :, None])[:, :, 0])
    except np.linalg.LinAlgError:  # one is singular: solve them one by one
        deltas: list[FloatArray | None] = []
        for a in range(len(Hs)):
            try:
                deltas.append(-np.linalg.solve(Hs[a], gs[a]))
            except np.linalg.LinAlgError:
                deltas.append(None)
        return deltas


def refine_all(
    P: FloatArray, model: WallModel, starts: list[FloatArray], config: AlignConfig
) -> list[tuple[FloatArray, int]]:
    """Robust point-to-line ICP (`_Refinement`) from each of ``starts``: ``[(T, iterations)]``."""
    return _Refinement(P, model, starts, config).run()


# --------------------------------------------------------------------------------------------
# Alignment
# --------------------------------------------------------------------------------------------


def align(P: ArrayLike, Q: ArrayLike, init: ArrayLike, config: AlignConfig) -> Alignment:
    """Align the sparse points P (another agent's map frame) to Q (this agent's map frame).

    Steps: (1) Q's wall model (:func:`agent.walls.wall_model`); (2) unless both search ranges
    are 0, the coarse search (:func:`coarse_search`) around ``init``, its ``n_hypotheses``
    best local maxima joining ``init`` itself; (3) each refined by robust point-to-line ICP
    (:func:`refine_all`) and scored; (4) the best judged by :func:`agent.acceptance.judge`.

    Args:
        P: ``(K, 2)`` points [m] to move. Q: ``(N, 2)`` reference points [m] (sparse points
            of this agent, or denser: all its obstacle cells make the normals better).
        init: initial guess ``(x, y, theta)`` of ``T`` mapping P's frame into Q's.
        config: the search, refinement and acceptance parameters.
    Returns:
        :class:`agent.alignment.Alignment` (``T`` maps P's frame into Q's frame).
    """
    P_ = np.asarray(P, dtype=np.float64).reshape(-1, 2)
    Q_ = np.asarray(Q, dtype=np.float64).reshape(-1, 2)
    T0 = np.asarray(init, dtype=np.float64).reshape(3).copy()
    if len(P_) < 3 or len(Q_) < 3:
        return Alignment(T0, np.inf, 0.0, 0, False, "too few points")
    model = wall_model_of(Q_)
    starts = [T0]
    if config.searches:
        starts += coarse_search(P_, model, T0, config)
    fits = [
        Fit(T, n_it, evaluate(P_, model, T, config.inlier_m))
        for T, n_it in refine_all(P_, model, starts, config)
    ]
    return judge(P_, Q_, fits, len(starts), config)

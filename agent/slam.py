"""tinySLAM (Steux & Hamzaoui 2010) as the paper runs it on a Crazyflie, in numpy.

Frames and units
----------------
* Map frame: metres, x right / y up, origin at the map centre; for an agent it is its start
  pose (yaw 0 = start heading). Cell ``grid[iy, ix]`` covers
  ``x in [(ix - W/2) c, (ix + 1 - W/2) c)`` and likewise for y, ``c = cell_m``.
* Body frame: x forward, y left, yaw counter-clockwise [rad]. A pose is ``(x, y, yaw)``.
* The map is ``uint8``: 0 occupied, 255 free, 127 unknown (the paper's representation).

Algorithm pieces (plain functions over arrays, no I/O)
------------------------------------------------------
* :func:`update_map` -- the paper's eq. (1) ``n <- ((255 - a) n + a y) // 255`` in integer
  arithmetic, along Bresenham (integer DDA) rays, all rays of a scan at once: a padded
  ``(rays, cells)`` index array plus a mask. ``y`` follows tinySLAM's hole function: free
  (255) up to ``hole/2`` before the hit, then a V-shaped trough reaching 0 at the hit and
  rising back to 255 ``hole/2`` behind it. A cell touched by several rays of one scan is
  updated once, with the darkest ``y`` (``np.minimum.at`` on a scratch buffer). Ranges
  shorter than ``hole/2`` are kept: the front half of the trough is compressed to fit
  between the sensor and the hit, so the sensor's own cell stays free.
* :func:`score_poses` -- tinySLAM's distance: the mean map value at the scan's hit points
  (lower is better), for a whole ``(C, 3)`` batch of candidate poses in one expression:
  two ``(C, 3) @ (3, P)`` products give every candidate's hit points in cell coordinates,
  then one gather (nearest cell, as tinySLAM, or bilinear).
* :func:`match_scan` -- Monte Carlo random-walk search from a start pose, batched: each
  round draws ``batch`` Gaussian candidates around the best pose so far and scores them at
  once; after ``patience`` rounds without improvement both sigmas halve (tinySLAM halves
  them when its walk stalls). ``n_steps`` counts scored candidates.
* :class:`ScanAccumulator` and :class:`FourBeamSlam` -- four beams are not a scan; see the
  class docstrings for the choices and the measurements behind them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.random import Generator, default_rng  # at import: agents fork after it
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
MapArray = NDArray[np.uint8]

OCCUPIED = 0
FREE = 255
UNKNOWN = 127

#: Body-frame beam directions of the Multi-ranger's horizontal sensors [rad]:
#: front, back, left, right.
BEAM_ANGLES = np.array([0.0, math.pi, math.pi / 2.0, -math.pi / 2.0])


# --------------------------------------------------------------------------------------------
# Poses
# --------------------------------------------------------------------------------------------
def wrap_angle(a: float) -> float:
    """Angle wrapped to (-pi, pi] [rad]."""
    return float(math.atan2(math.sin(a), math.cos(a)))


def compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, ...]:
    """Pose composition ``a * b``: ``b`` expressed in ``a``'s frame, returned in ``a``'s parent."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap_angle(a[2] + b[2]))


def invert(a: tuple[float, float, float]) -> tuple[float, float, float]:
    """Inverse pose: ``compose(invert(a), a) == (0, 0, 0)``."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], wrap_angle(-a[2]))


def transform_points(pose: tuple[float, ...], pts: FloatArray) -> FloatArray:
    """``(N, 2)`` points from the frame of ``pose`` into its parent frame [m]."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = np.empty_like(pts, dtype=np.float64)
    out[:, 0] = pose[0] + c * pts[:, 0] - s * pts[:, 1]
    out[:, 1] = pose[1] + s * pts[:, 0] + c * pts[:, 1]
    return out


# --------------------------------------------------------------------------------------------
# Map
# --------------------------------------------------------------------------------------------
def new_map(size: int = 100) -> MapArray:
    """A ``size x size`` map, every cell unknown (127)."""
    return np.full((size, size), UNKNOWN, dtype=np.uint8)


def eq1(
    n: NDArray[np.integer], y: NDArray[np.integer], alpha: int | NDArray[np.integer]
) -> NDArray[np.uint8]:
    """The paper's eq. (1) exactly: ``((255 - alpha) n + alpha y) // 255`` in integers
    (``alpha`` one for all cells, or one per cell)."""
    n32 = n.astype(np.int32)
    out = ((255 - alpha) * n32 + alpha * y.astype(np.int32)) // 255
    return out.astype(np.uint8)


def _ray_cells(
    grid_shape: tuple[int, int],
    cell_m: float,
    starts: FloatArray,
    ends: FloatArray,
) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, NDArray[np.bool_]]:
    """Cells of the integer-DDA (Bresenham) line from each start to each end (map frame, m).

    Returns ``(ix, iy, t, mask)``, each ``(R, L)``: cell indices, the distance [m] from the
    start along the ray of the cell centre's projection (so the hole profile is evaluated
    where the cell is, without a half-cell bias), and which entries are on the line and
    inside the map.
    """
    h, w = grid_shape
    off = np.array([w / 2.0, h / 2.0])
    sc = starts / cell_m + off
    ec = ends / cell_m + off
    s = np.floor(sc).astype(np.int64)
    e = np.floor(ec).astype(np.int64)
    d = e - s
    n = np.maximum(np.abs(d[:, 0]), np.abs(d[:, 1]))
    k = np.arange(int(n.max()) + 1 if len(n) else 1)
    frac = k[None, :] / np.maximum(n, 1)[:, None]
    ix = s[:, 0:1] + np.rint(frac * d[:, 0:1]).astype(np.int64)
    iy = s[:, 1:2] + np.rint(frac * d[:, 1:2]).astype(np.int64)
    mask = (k[None, :] <= n[:, None]) & (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    v = ec - sc
    u = v / np.maximum(np.hypot(v[:, 0], v[:, 1]), 1e-9)[:, None]
    t = ((ix + 0.5 - sc[:, 0:1]) * u[:, 0:1] + (iy + 0.5 - sc[:, 1:2]) * u[:, 1:2]) * cell_m
    return ix, iy, t, mask


def _apply(
    grid: MapArray,
    flat: NDArray[np.int64],
    y: NDArray[np.int64],
    alpha: int,
    contra: tuple[int, int, int] | None = None,
) -> None:
    """Eq. (1) once per distinct cell of ``flat``, with the darkest ``y`` aimed at it.

    The darkest ``y`` per cell comes from one sort of the keys ``cell * 512 + y`` (``y`` in
    0..255): the first key of each cell's run holds its minimum. ``contra = (alpha_low,
    occupied_at, free_at)``: a cell at most ``occupied_at`` aimed brighter, or at least
    ``free_at`` aimed darker, gets ``alpha_low`` instead (one reading against a settled cell).
    """
    if len(flat) == 0 or alpha <= 0:
        return
    keys = np.sort(flat * 512 + y)
    cells = keys >> 9
    first = np.empty(len(keys), dtype=bool)
    first[0] = True
    np.not_equal(cells[1:], cells[:-1], out=first[1:])
    cells, ymin = cells[first], keys[first] & 511
    g = grid.reshape(-1)
    n = g[cells]
    if contra is None:
        g[cells] = eq1(n, ymin, alpha)
        return
    lo, occ, free = contra
    against = ((n <= occ) & (ymin > n)) | ((n >= free) & (ymin < n))
    g[cells] = eq1(n, ymin, np.where(against, lo, alpha))


def update_map(
    grid: MapArray,
    cell_m: float,
    pose: tuple[float, ...],
    origins_body: FloatArray,
    hits_body: FloatArray,
    alpha: int,
    hole_width_m: float,
    free_ends_body: FloatArray | None = None,
    free_origins_body: FloatArray | None = None,
    alpha_free: int | None = None,
    free_floor: int = 0,
    contra: tuple[int, int, int] | None = None,
) -> None:
    """Integrate rays into ``grid`` in place (eq. (1) along Bresenham rays, hole function).

    Args:
        grid: the uint8 map, updated in place.
        cell_m: cell size [m].
        pose: the body's pose in the map frame (x, y, yaw) [m, m, rad].
        origins_body: ``(N, 2)`` sensor positions of the hit rays, body frame [m].
        hits_body: ``(N, 2)`` hit points, body frame [m].
        alpha: confidence alpha in 0..255 of eq. (1).
        hole_width_m: width of tinySLAM's trough around a hit [m].
        free_ends_body, free_origins_body: optional ``(M, 2)`` no-return rays, body frame [m];
            their cells are all aimed at 255 (free), with ``alpha_free``.
        alpha_free: alpha for no-return rays; default ``alpha // 4`` (tinySLAM's quality/4).
        free_floor: no-return rays leave cells darker than this as they are (0: none).
    """
    half = hole_width_m / 2.0
    n_free = 0
    if free_ends_body is not None and free_origins_body is not None and len(free_ends_body):
        n_free = len(free_ends_body)
    if n_free == 0 and len(hits_body) == 0:
        return
    v = hits_body - origins_body
    r = np.hypot(v[:, 0], v[:, 1])
    r_safe = np.maximum(r, 1e-6)
    ends_body = hits_body + v * (half / r_safe)[:, None]
    if n_free:
        assert free_ends_body is not None and free_origins_body is not None
        ends_body = np.concatenate([free_ends_body, ends_body])
        origins_body = np.concatenate([free_origins_body, origins_body])
    # every ray, free ones first, in one pass: a ray's cells do not depend on the others
    ix, iy, t, mask = _ray_cells(
        grid.shape, cell_m, transform_points(pose, origins_body), transform_points(pose, ends_body)
    )
    cells = iy * grid.shape[1] + ix
    if n_free:
        a_f = alpha // 4 if alpha_free is None else alpha_free
        flat = cells[:n_free][mask[:n_free]]
        if free_floor > 0:
            flat = flat[grid.reshape(-1)[flat] >= free_floor]
        _apply(grid, flat, np.full(len(flat), FREE, dtype=np.int64), a_f)
    if len(hits_body) == 0:
        return
    t, mask, cells = t[n_free:], mask[n_free:], cells[n_free:]
    front = np.minimum(half, r)[:, None]  # compressed front slope for short ranges
    dt = t - r[:, None]
    prof = np.where(dt < 0.0, -dt / np.maximum(front, 1e-6), dt / half)
    y = np.rint(np.minimum(np.maximum(prof, 0.0), 1.0) * FREE).astype(np.int64)
    _apply(grid, cells[mask], y[mask], alpha, contra)


# --------------------------------------------------------------------------------------------
# Scan matching
# --------------------------------------------------------------------------------------------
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
    return (float(best[0]), float(best[1]), wrap_angle(float(best[2]))), best_s


def grid_phase(
    ranges_m: FloatArray,
    poses: FloatArray,
    cell_m: float,
    beam_angles: FloatArray = BEAM_ANGLES,
    max_angle_rad: float = math.radians(30.0),
) -> tuple[float, float]:
    """The shift ``(ox, oy)`` [m] of the map frame from the poses' frame (each within half a
    cell) that puts the walls these first readings meet head-on at cell centres.

    The bilinear read (:func:`score_poses`) has its minimum on a cell centre: a wall whose
    face lies on a cell boundary reads as a trough with a flat floor a cell wide, and one
    near a boundary pulls the pose towards the nearer centre. A map started with its start
    walls there begins up to half a cell off (``houseexpo_f841045c``, whose start row lies
    0.60 m from a wall: every agent 4-6 cm off within 4 s of its start turn, and 1-2 cm with
    the start poses moved by half a cell). Choosing the grid's phase puts the walls the
    UAV starts against at cell centres instead. Each axis takes the beams within
    ``max_angle_rad`` of it (a wall met head-on lies across that axis) and the circular mean
    of their hits' phases, weighted by 1 / range² (the range error grows with range); an axis
    no such beam returns on keeps a shift of 0.

    ``ranges_m``: ``(T, B)`` [m], nan = no return; ``poses``: ``(T, 3)`` the readings' poses
    (x, y [m], yaw [rad]); ``beam_angles``: ``(B,)`` body-frame beam directions [rad].
    """
    r = np.atleast_2d(np.asarray(ranges_m, dtype=np.float64))
    p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    ang = p[:, 2:3] + np.asarray(beam_angles, dtype=np.float64)[None, :]
    ok = np.isfinite(r)
    rr = np.where(ok, r, 0.0)
    hx = p[:, 0:1] + np.cos(ang) * rr
    hy = p[:, 1:2] + np.sin(ang) * rr
    w_all = 1.0 / np.maximum(rr, 0.1) ** 2  # a near wall's range is the sharper
    shift = []
    for coord, along in ((hx, np.abs(np.cos(ang))), (hy, np.abs(np.sin(ang)))):
        use = ok & (along >= math.cos(max_angle_rad))
        if not use.any():
            shift.append(0.0)
            continue
        phase = 2.0 * math.pi * coord[use] / cell_m
        w = w_all[use]
        mean = math.atan2(float((w * np.sin(phase)).sum()), float((w * np.cos(phase)).sum()))
        # a hit at phase pi (mod 2 pi) sits on a cell centre
        shift.append(wrap_angle(math.pi - mean) / (2.0 * math.pi) * cell_m)
    return shift[0], shift[1]


# --------------------------------------------------------------------------------------------
# Four beams
# --------------------------------------------------------------------------------------------
def constrained_direction(
    grid: MapArray, cell_m: float, points: FloatArray, ratio: float
) -> FloatArray | None:
    """The one direction a scan pins down, if it pins down only one.

    ``points`` ``(N, 2)`` are a scan's hits in the map frame [m]. Around each hit the map's
    gradients point across the wall it lies on; the scan constrains translation along
    ``J = Σ n nᵀ`` of those unit normals. When J's smaller eigenvalue is below ``ratio`` times
    the larger (all hits on parallel walls: a corridor, one wall), translation along the
    walls is free and a match can only slide there: returns the unit vector across them
    (J's main eigenvector). ``None`` when both directions are constrained or nothing is
    known.

    A hit lies in its wall's trough, whose floor is flat across and uneven along the wall:
    the gradient at the hit's own cell points anywhere. Each hit's ``n nᵀ`` is therefore the
    structure tensor of the 3 × 3 cells around it (the sum of their gradients' outer
    products, normalised to trace 1), which sees both flanks of the trough: rank one on a
    straight wall, round at a corner. Measured on ``4debe413`` (an agent flying along one
    wall, its side beam the only return): the hit's own gradient called 18 of 20 such scans
    constrained both ways, and the agent slid 15 cm along the wall in 8 s.
    """
    J = _structure(grid, cell_m, points)
    if J is None:
        return None
    w, v = np.linalg.eigh(J)  # ascending
    if w[1] <= 0.0 or w[0] >= ratio * w[1]:
        return None
    out: FloatArray = v[:, 1]
    return out


def constrained_both_ways(grid: MapArray, cell_m: float, points: FloatArray, ratio: float) -> bool:
    """Whether a scan pins translation down in both directions: enough hits on walls, and
    no single direction free (:func:`constrained_direction` finds none, *and* knows enough:
    at least 3 hits where the map has a wall)."""
    J = _structure(grid, cell_m, points)
    if J is None:
        return False
    w = np.linalg.eigvalsh(J)  # ascending; the test of constrained_direction, passed
    return bool(w[1] > 0.0 and w[0] >= ratio * w[1])


def _structure(grid: MapArray, cell_m: float, points: FloatArray) -> FloatArray | None:
    """``J`` of :func:`constrained_direction` (``None`` when fewer than 3 hits lie on walls)."""
    size = grid.shape[0]
    ix = np.minimum(
        np.maximum(np.floor(points[:, 0] / cell_m + size / 2).astype(np.int64), 2), size - 3
    )
    iy = np.minimum(
        np.maximum(np.floor(points[:, 1] / cell_m + size / 2).astype(np.int64), 2), size - 3
    )
    off = np.arange(-1, 2)
    cx = (ix[:, None, None] + off[None, None, :]).repeat(3, axis=1)  # (N, 3, 3)
    cy = (iy[:, None, None] + off[None, :, None]).repeat(3, axis=2)
    gx = grid[cy, cx + 1].astype(np.float64) - grid[cy, cx - 1]
    gy = grid[cy + 1, cx].astype(np.float64) - grid[cy - 1, cx]
    txx, txy, tyy = (gx * gx).sum((1, 2)), (gx * gy).sum((1, 2)), (gy * gy).sum((1, 2))
    tr = txx + tyy
    ok = tr > 9.0 * 4.0  # on average a gradient of more than 2 levels per cell
    if ok.sum() < 3:
        return None
    return np.array(
        [
            [(txx[ok] / tr[ok]).sum(), (txy[ok] / tr[ok]).sum()],
            [(txy[ok] / tr[ok]).sum(), (tyy[ok] / tr[ok]).sum()],
        ]
    )


class ScanAccumulator:
    """The last ``k`` ticks of four-beam ranges, turned into one scan in the latest body frame.

    Stores per tick the four ranges [m] (nan = no return) and the estimator's pose
    (odometry frame) as float32: ``k * 28`` bytes. :meth:`scan` moves every stored beam's
    sensor origin and hit point into the body frame of the latest tick with the odometry
    motion ``inv(odom_latest) * odom_j`` -- over a window of a couple of seconds the flow
    deck's error is millimetres, so the accumulated scan is nearly as rigid as a real one.
    """

    def __init__(self, k: int, beam_angles: FloatArray = BEAM_ANGLES) -> None:
        self.k = k
        self.beam_angles = np.asarray(beam_angles, dtype=np.float64)
        nb = len(self.beam_angles)
        self.ranges = np.full((k, nb), np.nan, dtype=np.float32)
        self.poses = np.zeros((k, 3), dtype=np.float32)
        self.count = 0
        self._dirs = np.stack([np.cos(self.beam_angles), np.sin(self.beam_angles)], axis=1)

    def push(self, ranges_m: FloatArray, odom_pose: tuple[float, float, float]) -> None:
        """Add one tick: ranges [m] (nan = no return) and the odometry pose (x, y, yaw)."""
        i = self.count % self.k
        self.ranges[i] = ranges_m
        self.poses[i] = odom_pose
        self.count += 1

    def __len__(self) -> int:
        return min(self.count, self.k)

    def scan(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The accumulated scan in the latest body frame [m].

        Returns:
            ``(origins, hits, free_origins, free_dirs)``: ``(N, 2)`` sensor positions and hit
            points of the beams with a return, and ``(M, 2)`` sensor positions and unit
            directions of the beams without one.
        """
        n = len(self)
        if n == 0:
            z = np.zeros((0, 2))
            return z, z, z, z
        last = (self.count - 1) % self.k
        idx = (last - np.arange(n)) % self.k  # newest first
        poses = self.poses[idx].astype(np.float64)
        r = self.ranges[idx].astype(np.float64)
        ref = poses[0]
        c0, s0 = math.cos(ref[2]), math.sin(ref[2])
        dx, dy = poses[:, 0] - ref[0], poses[:, 1] - ref[1]
        rel_x = c0 * dx + s0 * dy
        rel_y = -s0 * dx + c0 * dy
        rel_t = poses[:, 2] - ref[2]
        ok = np.isfinite(r)
        out = []
        for sel in (ok, ~ok):  # beams with a return, then without (row-major order)
            tick, beam = np.nonzero(sel)
            ang = rel_t[tick] + self.beam_angles[beam]
            o = np.empty((len(tick), 2))
            o[:, 0] = rel_x[tick]
            o[:, 1] = rel_y[tick]
            d = np.empty((len(tick), 2))
            d[:, 0] = np.cos(ang)
            d[:, 1] = np.sin(ang)
            out += [o, d]
        origins, dirs, free_o, free_d = out
        hits = origins + dirs * r[ok][:, None]
        return origins, hits, free_o, free_d

    def nbytes(self) -> int:
        """Bytes of state held."""
        return int(self.ranges.nbytes + self.poses.nbytes)


class FourBeamSlam:
    """tinySLAM for one Crazyflie: four Multi-ranger beams plus the flow-deck estimate.

    Each :meth:`step` (one 10 Hz tick):

    1. sense -- push the four ranges and the odometry pose into the :class:`ScanAccumulator`;
    2. predict -- ``pose = T * odom`` with the correction ``T`` (map <- odometry);
    3. localise -- every ``match_every`` ticks after ``warmup`` ticks, match the accumulated
       scan (the last ``k`` ticks) against the map from the predicted pose and set
       ``T = matched * inv(odom)``;
    4. map -- integrate this tick's four beams from the corrected pose (eq. (1), hole function).

    Parameters (defaults chosen by measurement, see below):
        size, cell_m: map cells and cell size [m] (100 x 10 cm = the paper's 10,000 bytes).
        k: ticks accumulated into one scan (20 = 2 s, up to 80 points).
        alpha: eq. (1) confidence for hit rays (40).
        hole_width_m: trough width [m] (0.3: one cell either side of the wall's cell).
        max_range_m: ranges beyond this count as no return (4.0, the VL53L1x's reach).
        clear_no_return, clear_range_m, clear_floor: a no-return beam says nothing lies
            within reach along it, so it clears free space (with alpha / 4) up to
            ``clear_range_m`` (3.5 m: short of the reach, where a wall's noisy return may
            read as none), leaving cells darker than ``clear_floor`` as they are (a ray that
            meets a wall the map holds is more likely off by the pose's error than right).
            On, floor 127 (unknown; see below): a room wider than the reach has a middle
            that no return ever maps, so the exploration, which flies into what the map
            believes free, never enters it. The floor keeps clearing off what the beams have
            darkened: without it, the paper mission's SLAM has a longer tail (seed 0's worst
            agent 4 -> 17 cm; agents above 10 cm 2 -> 5 of 180).
        sigma_xy_m, sigma_theta_rad, n_steps, batch: the random walk (5 cm, 3 deg, 200 in
            4 rounds of 50 -- per tick the flow deck is off by millimetres only).
        interp: map read between cells, ``"bilinear"``.
        warmup: ticks of pure odometry mapping before the first match (20).
        match_every: match every n-th tick (2: the scan spans 20 ticks, so a match every
            other tick sees nearly the same points; paper mission, 9 seeds, 1 against 2:
            SLAM ATE alike (medians 2.0-2.9 cm both), 11 % less agent CPU).
        min_points: fewest accumulated hits for a match (12).
        gain: share of the match's correction applied (1.0).
        accept_margin: score improvement needed to accept a match (0).
        still_m, still_rad: update gating — no match until the odometry has moved this far
            [m] or turned this much [rad] since the last one (1 cm, 0.5°): a hovering UAV
            against a wall otherwise drifts along it (measured: 0.28 m in 10 s, two_rooms seed 1).
        max_drift_mps, max_yaw_drift_rps: the fastest the correction may change, a few times
            the estimator's drift (4 cm/s, 0.4°/s); ``dt_s``: the tick [s]. At 2 cm/s and
            0.2°/s (the defaults until session 19) a flow deck twice as poor as the model
            (``--flow-drift 2``: a velocity bias of 1-2.5 cm/s plus a 2 % scale error, i.e.
            about 3 cm/s flying straight) outran the correction: the pose fell out of the
            matcher's reach (about half the hole width) and the map was then redrawn from it.
            In-process, ``--flow-drift 2``, seeds 0-19: median agent 11.0 -> 6.6 cm, agents
            above 10 cm 32 -> 17 of 60, wall / UAV contacts 1 / 3 -> 0 / 0; tripled (6 cm/s,
            seeds 0-9) no better than doubled.
        contra_alpha, contra_occupied, contra_free: a hit ray's reading against a settled
            cell -- a wall at most ``contra_occupied`` (40, about seven hits) aimed brighter,
            or a cell at least ``contra_free`` aimed darker (256: never) -- updates it with
            ``contra_alpha`` (10) instead of ``alpha`` (0: off). Four beams that come back to
            the same wall tick after tick otherwise redraw it, within a few ticks at alpha 40,
            from wherever the pose has drifted; with its walls kept, the map holds the pose
            where they are. Eq. (1) is unchanged, and new walls get the full alpha. In-process
            (``python -m bench.sweep``), the paper mission with the flow deck's errors
            doubled (``--flow-drift 2``), seeds 0-19, the rate limit at 4 cm/s: median agent
            6.6 -> 4.95 cm, agents above 10 cm 17 -> 14 of 60, 0 contacts both; keeping
            settled free cells too (``contra_free`` 215) 4.35 cm and 12 of 60, but a thin
            jamb that grazing beams have cleared is then mapped too slowly when met head-on
            (``office`` seed 0: 4 wall contacts against 0). With the default flow deck, both
            changes together: the paper mission, seeds 0-59, median agent 1.77 cm, worst 7.3
            cm (session 18, seeds 0-119: 2.0 / 13.2 cm); the other plans, seeds 0-11, coverage
            86.9 -> 88.7 %, run-median 7.0 -> 7.8 cm (docs/results.md, session 19).
        seed: the matcher's random generator.
        phase_ticks: the map frame is the start frame shifted by under half a cell so that
            the walls of the first ``phase_ticks`` readings (5: half a second) lie on cell
            centres (:func:`grid_phase`; the shift is :attr:`offset`); these readings are
            not mapped, and the poses before are the estimator's (0: no shift).
        bias_tau_s, bias_max_mps, gyro_bias_tau_s, gyro_bias_max_rps: learning the flow
            deck's drift (0: off, the default). Each accepted match's correction, in the body
            frame, over ``bias_tau_s`` is added to a velocity bias (at most ``bias_max_mps``,
            3 cm/s) that every tick's prediction takes off, and its yaw correction over
            ``gyro_bias_tau_s`` to a yaw-rate bias (at most ``gyro_bias_max_rps``, 0.2°/s):
            an integral term beside the match's proportional one, so that where four beams
            cannot correct (flying straight into unmapped space) the pose stops following
            the bias. Measured in-process at 10 s / 10 s (``python -m bench.sweep --slam
            bias_tau_s=10 --slam gyro_bias_tau_s=10``): the paper mission, seeds 0-119,
            median agent 2.0 -> 1.7 cm, agents above 5 cm 26 -> 10 and above 10 cm 2 -> 0 of
            360 (worst 13.2 -> 9.6 cm), worst seed's coverage 96.75 -> 98.48 %, but wall
            contacts 0 -> 2 (seeds 8 and 32: agent 2 at the upper door jamb 10 s after its
            start, its SLAM within 4 cm); with the flow deck's bias doubled, seeds 0-9,
            median 7.5 -> 3.6 cm, above 10 cm 12 -> 4 of 30. The other plans, seeds 0-11:
            run-median ATE 7.0 -> 6.7 cm and coverage 86.9 -> 86.5 %, but a longer tail (the
            worst agent 29 -> 64 cm: office seed 11, a bias learnt from wrong matches
            carrying the pose away from an odometry 23 cm off) and UAV contacts 9 -> 13 (all
            in ``4debe413``). Hence off.
        bias_both_ways, bias_forget_s: the learner above, trusting only matches whose hits
            pin translation down both ways (:func:`constrained_both_ways`), and forgetting
            what it learnt over ``bias_forget_s`` (a bias learnt wrong fades; 0: never).
            Both off by default. Measured in-process with the defaults above and the
            learner at 10 s / 10 s (session 20): the paper mission with the flow deck's
            errors doubled, seeds 0-19, median agent 4.95 -> 3.72 cm, above 10 cm 14 -> 8
            of 60, worst 49.9 -> 35.7 cm, 0 contacts (forgetting over 60 s: 3.69 cm, 9 of
            60, worst 44.6 cm); but ``office``, seeds 0-11, wall contacts 4 -> 8 and a worst
            agent of 65.5 cm (seed 3, agent 1, whose learnt bias stayed under 1.2 cm/s: the
            trajectory changed and its SLAM lost the map where the defaults' did not, 11.8
            cm). Hence off: a poor flow deck in small rooms is where it helps.
        degenerate_ratio: when the accumulated scan's wall normals all point one way (J's
            eigenvalue ratio below this; see :func:`constrained_direction`), the match may
            move the pose only across those walls (0: off). Measured (4 agents, 240 s, seed
            0, office and three HouseExpo plans): SLAM ATE median per plan 10.8 / 19.5 /
            12.2 / 8.9 cm off, 6.6 / 14.7 / 6.3 / 9.4 cm at 0.2; two_rooms unchanged. The
            normals from each hit's 3 × 3 structure tensor instead of its own cell's gradient
            (in-process, ``python -m bench.sweep``): four plans × seeds 0-11, run-median ATE
            9.9 -> 9.1 cm (per plan 5.6 / 11.1 / 9.8 / 10.5 -> 5.5 / 9.2 / 8.9 / 12.2 cm),
            mean coverage 87.9 -> 87.4 %; paper mission seeds 0-119 alike (mean agent ATE
            2.96 / 2.99 cm, 5 of 360 agents above 10 cm both, the worst 11.5 / 17.7 cm).

    Measurements (``tests/test_slam.py``'s two-room simulation, 180 s at 0.3 m/s, 6 seeds,
    odometry ATE 0.10-0.35 m; mean / max SLAM ATE):
        * score: bilinear 0.054 / 0.104 (hole 0.4); nearest 0.163 / 0.323; quadratic
          B-spline 0.067 / 0.136 (hole 0.3) -- the B-spline is the only unbiased one when the
          map is built from the true poses (1 cm rms against 2.5 cm), but in closed loop it
          loses contrast and costs 2x.
        * hole width (bilinear): 0.3 m 0.038 / 0.067; 0.4 m 0.054 / 0.104; 0.6 m worse.
        * k (bilinear, hole 0.3): 15 0.038 / 0.066; 20 0.038 / 0.067; 30-40 worse and
          slower (the odometry's error inside the window grows); 10 worse (too few points).
        * alpha: 20 and 40 alike, 80 worse; gain 0.5 / accept margin 1.0: no better;
          warm-up 60 ticks no better than 20.
        * no-return clearing (here, 6 seeds, to 3.5 m): off 0.073 / 0.246, on 0.073 / 0.248,
          on with floor 127 or 90: 0.060 / 0.17. In the missions (in-process, paper mission
          seeds 0-59; four other plans, 4 agents, 240 s, seeds 0-5), off / floor 0 / 127 / 90:
          other plans' coverage 81.0 / 88.8 / 86.7 / 90.7 %, their wall + UAV contacts 17 /
          9 / 16 / 14; paper mission wall contacts 6 / 8 / 8 / 12, agents above 10 cm ATE 2 /
          5 / 2 / 4 of 180, every seed >= 95 % coverage in all four. The reach cut to 3.5 m
          instead (returns beyond it dropped too): other plans (seeds 0-2) 84.8 % against
          90.3 %, paper mission one seed at 93.2 %.
        * Known floor: with walls exactly on cell boundaries (a start pose at round
          coordinates in a world of round coordinates) the estimate snaps half a cell in
          x and y early on: a constant ~7 cm offset (bilinear's minimum sits on a cell centre).
          Measured on the paper mission, 30 seeds: `two_rooms` (wall faces near the agents'
          cell centres) median 2.5 cm; the same plan with 10 cm thick walls (faces on cell
          boundaries) median 6.5 cm, each agent off by a near-constant 4-5 cm per axis; 20 cm
          walls (faces near centres again, 10 seeds) 2.6 cm. Not fixed by the read: the
          B-spline gives 7.1 cm, and an exact read of the sampled trough (max over the four
          cells of value - slope x distance; unbiased and of the same depth at any sub-cell
          offset on a synthetic wall) 7.3 cm with more contacts -- the map, built from the
          snapped pose, follows it. Fixed by choosing the grid's phase instead
          (``phase_ticks``, :func:`grid_phase`): the walls the UAV starts against then lie on
          cell centres, whatever their place (in-process, ``python -m bench.sweep``): thick
          walls, seeds 0-9, run-median ATE 7.2 -> 3.1 cm, agents above 10 cm 5 -> 0 of 30;
          the paper mission, seeds 0-119, median agent 2.5 -> 2.0 cm, above 10 cm 5 -> 3 of
          360, the worst 17.7 -> 13.8 cm; four other plans, seeds 0-11, run-median 9.1 ->
          6.6 cm (office 5.5 -> 3.5, ``4debe413`` 9.2 -> 7.5, ``604846b5`` 8.9 -> 6.0,
          ``f841045c`` 12.2 -> 9.1 cm), coverage 87.4 % both. The cost: the agents' grids
          no longer share one lattice (the test layouts' starts lie whole cells apart), and
          ICP places neighbours a little later (paper mission, seeds 0-19: leaving the start
          1.1 s later on average; 58 instead of 60 of 60 agents leave with every neighbour
          placed).

    ROTATION: the four beams only form a scan when they sweep. The tour in the test turns
    90-180 degrees at every waypoint at up to 1 rad/s (about every 5-10 s) and that suffices;
    flying straight the SLAM tracks no better than the flow deck (and into unmapped space it
    follows it). The exploration controller should turn the UAV by at least 90 degrees (so the
    four beams cover every direction) at >= 0.5 rad/s -- within one 2 s accumulation window --
    at least every ~10 s, e.g. by rotating before it translates as the paper's control does.
    """

    def __init__(
        self,
        size: int = 100,
        cell_m: float = 0.1,
        k: int = 20,
        alpha: int = 40,
        hole_width_m: float = 0.3,
        clear_no_return: bool = True,
        max_range_m: float = 4.0,
        clear_range_m: float = 3.5,
        clear_floor: int = 127,
        sigma_xy_m: float = 0.05,
        sigma_theta_rad: float = math.radians(3.0),
        n_steps: int = 200,
        batch: int = 50,
        interp: str = "bilinear",
        warmup: int = 20,
        match_every: int = 2,
        min_points: int = 12,
        gain: float = 1.0,
        accept_margin: float = 0.0,
        seed: int = 0,
        still_m: float = 0.01,
        still_rad: float = math.radians(0.5),
        max_drift_mps: float = 0.04,
        max_yaw_drift_rps: float = 0.007,  # 0.4°/s
        dt_s: float = 0.1,
        degenerate_ratio: float = 0.2,
        phase_ticks: int = 5,
        bias_tau_s: float = 0.0,
        bias_max_mps: float = 0.03,
        gyro_bias_tau_s: float = 0.0,
        gyro_bias_max_rps: float = math.radians(0.2),
        bias_both_ways: bool = False,
        bias_forget_s: float = 0.0,
        contra_alpha: int = 10,
        contra_occupied: int = 40,
        contra_free: int = 256,
    ) -> None:
        self.size, self.cell_m = size, cell_m
        self.phase_ticks = min(phase_ticks, k, max(warmup, 0))
        #: where the start frame's origin lies in the map frame [m] (see :func:`grid_phase`)
        self.offset: tuple[float, float] = (0.0, 0.0)
        self.degenerate_ratio = degenerate_ratio
        self.grid = new_map(size)
        self.acc = ScanAccumulator(k)
        self.alpha, self.hole_width_m = alpha, hole_width_m
        self.clear_no_return, self.max_range_m = clear_no_return, max_range_m
        self.clear_range_m = min(clear_range_m, max_range_m)
        self.clear_floor = clear_floor
        self.sigma_xy_m, self.sigma_theta_rad = sigma_xy_m, sigma_theta_rad
        self.n_steps, self.batch, self.interp = n_steps, batch, interp
        self.warmup, self.match_every, self.min_points = warmup, match_every, min_points
        self.gain, self.accept_margin = gain, accept_margin
        self.rng = default_rng(seed)
        self.correction: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.ticks = 0
        self.last_score = float("nan")
        self.still_m, self.still_rad = still_m, still_rad
        self.max_drift_mps, self.max_yaw_drift_rps = max_drift_mps, max_yaw_drift_rps
        self.dt_s = dt_s
        self._last_match_tick = 0
        self._match_odom: tuple[float, float, float] | None = None
        self._pending: FloatArray | None = None
        self.bias_tau_s, self.bias_max_mps = bias_tau_s, bias_max_mps
        self.gyro_bias_tau_s, self.gyro_bias_max_rps = gyro_bias_tau_s, gyro_bias_max_rps
        self.bias_both_ways, self.bias_forget_s = bias_both_ways, bias_forget_s
        #: the estimator's drift as this SLAM has learnt it: body-frame velocity bias
        #: (vx, vy) [m/s] and yaw-rate bias [rad/s], taken off each tick's prediction
        self.bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.contra = (contra_alpha, contra_occupied, contra_free) if contra_alpha > 0 else None

    def _learn_bias(self, predicted: tuple[float, ...], corrected: tuple[float, ...]) -> None:
        """Integrate a match's correction into the drift estimate (see ``bias_tau_s``)."""
        bx, by, bg = self.bias
        if self.bias_tau_s > 0.0:
            c, s = math.cos(predicted[2]), math.sin(predicted[2])
            dx, dy = corrected[0] - predicted[0], corrected[1] - predicted[1]
            # the estimator moved the body too far by the bias: the match pulled it back
            bx -= (c * dx + s * dy) / self.bias_tau_s
            by -= (-s * dx + c * dy) / self.bias_tau_s
            n = math.hypot(bx, by)
            if n > self.bias_max_mps:
                bx, by = bx * self.bias_max_mps / n, by * self.bias_max_mps / n
        if self.gyro_bias_tau_s > 0.0:
            bg -= wrap_angle(corrected[2] - predicted[2]) / self.gyro_bias_tau_s
            bg = min(max(bg, -self.gyro_bias_max_rps), self.gyro_bias_max_rps)
        self.bias = (bx, by, bg)

    def _moved_since_match(self, odom: tuple[float, float, float]) -> bool:
        """Update gating: a UAV that has neither moved nor turned since the last match has no
        new geometry to match — its accumulated scan repeats the same few points, and the
        random walk would slide along whatever the four beams leave unconstrained."""
        last = self._match_odom
        if last is None:
            return True
        d = math.hypot(odom[0] - last[0], odom[1] - last[1])
        return d >= self.still_m or abs(wrap_angle(odom[2] - last[2])) >= self.still_rad

    def _rate_limited(
        self, pose: tuple[float, float, float], odom: tuple[float, float, float]
    ) -> tuple[float, float, float]:
        """The matched pose, with the correction's change since the last match bounded by
        how fast the estimator can drift (``max_drift_mps``, ``max_yaw_drift_rps``).

        The flow deck drifts a few millimetres a second and the gyro a few hundredths of a
        degree; a match that moves the correction faster is the random walk sliding along
        what four beams leave unconstrained (measured: a 17° slide in 10 s, two_rooms seed
        0). Bounding the rate keeps such slides to what the estimator could have done.
        """
        prev = compose(self.correction, odom)
        dt = max(self.ticks - self._last_match_tick, 1) * self.dt_s
        self._last_match_tick = self.ticks
        dx, dy = pose[0] - prev[0], pose[1] - prev[1]
        d = math.hypot(dx, dy)
        lim = self.max_drift_mps * dt
        if d > lim:
            dx, dy = dx * lim / d, dy * lim / d
        lim_th = self.max_yaw_drift_rps * dt
        dth = min(max(wrap_angle(pose[2] - prev[2]), -lim_th), lim_th)
        return (prev[0] + dx, prev[1] + dy, wrap_angle(prev[2] + dth))

    def step(
        self, ranges_m: FloatArray, odom_pose: tuple[float, float, float]
    ) -> tuple[float, ...]:
        """One tick. ``ranges_m``: (4,) front, back, left, right [m], nan = no return;
        ``odom_pose``: the estimator's (x, y, yaw) in its start frame. Returns the pose in the
        map frame (x [m], y [m], yaw [rad])."""
        pose = self.localise(ranges_m, odom_pose)
        self.integrate()
        return pose

    def localise(
        self, ranges_m: FloatArray, odom_pose: tuple[float, float, float]
    ) -> tuple[float, float, float]:
        """Steps 1-3 of :meth:`step`: the pose, without this tick's beams in the map yet.

        An agent flies on the pose at once and calls :meth:`integrate` after its setpoint
        has gone (the map then lags the pose by a fraction of a tick)."""
        self.integrate()  # the previous tick's beams, if the caller has not yet
        odom = (float(odom_pose[0]), float(odom_pose[1]), float(odom_pose[2]))
        r = np.asarray(ranges_m, dtype=np.float64)
        r = np.where(r > self.max_range_m, np.nan, r)
        # 1. sense
        self.acc.push(r, odom)
        self.ticks += 1
        if self.ticks == self.phase_ticks:  # the map frame: the start frame, shifted
            n = self.phase_ticks
            self.offset = grid_phase(
                self.acc.ranges[:n].astype(np.float64),
                self.acc.poses[:n].astype(np.float64),
                self.cell_m,
                self.acc.beam_angles,
            )
            # (no match before: phase_ticks <= warmup, so the correction was the identity)
            self.correction = (self.offset[0], self.offset[1], 0.0)
        # 2. predict
        pose = compose(self.correction, odom)
        bx, by, bg = self.bias
        if self.bias_forget_s > 0.0 and (bx or by or bg):  # a bias learnt wrong fades
            f = math.exp(-self.dt_s / self.bias_forget_s)
            bx, by, bg = bx * f, by * f, bg * f
            self.bias = (bx, by, bg)
        if bx or by or bg:  # take the learnt drift of this tick off, and keep it off
            c, s = math.cos(pose[2]), math.sin(pose[2])
            dt = self.dt_s
            pose = (
                pose[0] - (c * bx - s * by) * dt,
                pose[1] - (s * bx + c * by) * dt,
                wrap_angle(pose[2] - bg * dt),
            )
            self.correction = compose(pose, invert(odom))  # type: ignore[assignment]
        predicted = pose
        # 3. localise
        moved = self._moved_since_match(odom)
        if self.ticks > self.warmup and self.ticks % self.match_every == 0 and moved:
            _o, hits, _fo, _fd = self.acc.scan()
            if len(hits) >= self.min_points:
                self._match_odom = odom
                matched, self.last_score = match_scan(
                    self.grid,
                    self.cell_m,
                    hits,
                    pose,
                    self.rng,
                    self.sigma_xy_m,
                    self.sigma_theta_rad,
                    self.n_steps,
                    self.batch,
                    interp=self.interp,
                )
                if self.degenerate_ratio > 0.0:
                    u = constrained_direction(
                        self.grid,
                        self.cell_m,
                        transform_points(matched, hits),
                        self.degenerate_ratio,
                    )
                    if u is not None:  # slide only across the walls, not along them
                        dx, dy = matched[0] - pose[0], matched[1] - pose[1]
                        a = dx * u[0] + dy * u[1]
                        matched = (pose[0] + a * u[0], pose[1] + a * u[1], matched[2])
                g = self.gain
                if self.accept_margin > 0.0:
                    gp = padded(self.grid)
                    s0 = float(score_poses(gp, self.cell_m, hits, np.array([pose]), self.interp)[0])
                    g = g if s0 - self.last_score > self.accept_margin else 0.0
                pose = (
                    pose[0] + g * (matched[0] - pose[0]),
                    pose[1] + g * (matched[1] - pose[1]),
                    pose[2] + g * wrap_angle(matched[2] - pose[2]),
                )
                pose = self._rate_limited(pose, odom)
                self.correction = compose(pose, invert(odom))  # type: ignore[assignment]
                if (self.bias_tau_s > 0.0 or self.gyro_bias_tau_s > 0.0) and (
                    not self.bias_both_ways
                    or (
                        g > 0.0
                        and constrained_both_ways(
                            self.grid,
                            self.cell_m,
                            transform_points(matched, hits),
                            self.degenerate_ratio,
                        )
                    )
                ):
                    self._learn_bias(predicted, pose)
        self.pose = (pose[0], pose[1], pose[2])
        self._pending = r
        return self.pose

    def integrate(self) -> None:
        """Step 4 of :meth:`step`: the last localised tick's beams into the map (once)."""
        r = self._pending
        if r is None:
            return
        self._pending = None
        if self.ticks < self.phase_ticks:  # the grid's phase is not chosen yet
            return
        ok = np.isfinite(r)
        dirs = self.acc._dirs
        hits_b = dirs[ok] * r[ok][:, None]
        zeros = np.zeros_like(hits_b)
        fe = fo = None
        if self.clear_no_return and (~ok).any():
            fe = dirs[~ok] * self.clear_range_m
            fo = np.zeros_like(fe)
        update_map(
            self.grid,
            self.cell_m,
            self.pose,
            zeros,
            hits_b,
            self.alpha,
            self.hole_width_m,
            fe,
            fo,
            free_floor=self.clear_floor,
            contra=self.contra,
        )

    def state_bytes(self) -> int:
        """Bytes of algorithm state: map + accumulator + poses, the learnt bias and scalars
        (as on the drone)."""
        return int(self.grid.nbytes + self.acc.nbytes() + 4 * 3 * 3 + 4 * 8)

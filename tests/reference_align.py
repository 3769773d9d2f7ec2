"""The numpy and Python reference of the alignment's and the swarm's C kernels
(``agent/csrc/align.c``): the tests check each kernel against it.

- `greedy_cover`: the raster walk over the obstacle cells, marking each kept cell's disk in
  a byte per cell (`agent.points._greedy_cover`).
- `wall_model`, `closest`, `weights`: the wall model and the point-to-segment matching, as
  array operations over every point pair and every point-segment pair (`agent.walls`).
- `refine_sums`, `refine_all`, `evaluate`: the robust ICP's normal equations and the fit
  score as array operations over all matches (`agent.icp`, `agent.acceptance`).
- `pose_columns`, `receive`, `others`: the radio's pose packets decoded as arrays, and the
  per-packet and per-neighbour loops of `agent.neighbours.Listener.receive` and
  `agent.placement.Placement.others`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agent.alignment import AlignConfig
from agent.icp import _solve
from agent.neighbours import Neighbour, Pose
from agent.points import _half_widths
from agent.walls import WallModel, sq_dists
from protocol import geometry
from protocol.geometry import MapFrame, apply_points, centres_of, compose
from protocol.radio import POSE_BYTES, crc8

FloatArray = NDArray[np.float64]

# -- the map's points --------------------------------------------------------------------------


def refine_subcell(points: ArrayLike, grid: NDArray[np.uint8], cell_m: float) -> FloatArray:
    """`agent.points.refine_subcell` as array operations over ``(K, 3, 3)`` neighbourhoods."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0:
        return p.copy()
    size = grid.shape[0]
    frame = MapFrame(size, cell_m)
    r, c = frame.cells_of(p)
    offs = np.arange(-1, 2)
    rr = np.minimum(np.maximum(r[:, None, None] + offs[None, :, None], 0), size - 1)
    cc = np.minimum(np.maximum(c[:, None, None] + offs[None, None, :], 0), size - 1)
    w = 255.0 - grid[rr, cc].astype(np.float64)  # (K, 3, 3) darkness
    w = np.maximum(w - (255.0 - 127.0), 0.0)  # only darker than unknown counts
    total = w.sum(axis=(1, 2))
    cx, cy = centres_of(frame, rr, cc)
    ok = total > 0
    out = p.copy()
    out[ok, 0] = (w * cx).sum(axis=(1, 2))[ok] / total[ok]
    out[ok, 1] = (w * cy).sum(axis=(1, 2))[ok] / total[ok]
    return out


def greedy_cover(occ: NDArray[np.bool_], radius_cells: float, limit: int) -> list[int]:
    """Raster-order greedy selection: the first occupied cell not within ``radius_cells`` of a
    kept one; flat indices ``row * cols + col``, at most ``limit``."""
    size_r, size_c = occ.shape
    half = _half_widths(radius_cells).tolist()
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


def distance_within(features: NDArray[np.bool_], radius: int) -> FloatArray:
    """Each cell's Euclidean distance [cells] to the nearest ``features`` cell within
    ``radius`` (``inf`` farther): two separable passes of shifted minima."""
    rows, cols = features.shape
    g = np.where(features, 0.0, np.inf)
    for dc in range(1, min(radius, cols - 1) + 1):
        dc2 = float(dc * dc)
        np.minimum(g[:, dc:], np.where(features[:, :-dc], dc2, np.inf), out=g[:, dc:])
        np.minimum(g[:, :-dc], np.where(features[:, dc:], dc2, np.inf), out=g[:, :-dc])
    d2 = g.copy()
    for dr in range(1, min(radius, rows - 1) + 1):
        dr2 = float(dr * dr)
        np.minimum(d2[dr:, :], g[:-dr, :] + dr2, out=d2[dr:, :])
        np.minimum(d2[:-dr, :], g[dr:, :] + dr2, out=d2[:-dr, :])
    d = np.sqrt(d2)
    d[d > radius + 1e-9] = np.inf
    return d


# -- the walls ---------------------------------------------------------------------------------


def wall_model(Q: ArrayLike, neighbours: int = 2, max_link: float = 1.6) -> WallModel:
    """Join each point of Q to its ``neighbours`` nearest within ``max_link`` × median spacing."""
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


def closest(
    X: FloatArray, model: WallModel
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.int64]]:
    """For each point of X: the closest point on Q's polyline, the distance [m], whether it
    falls inside a segment, and the segment index; x and y as separate ``(len(X), M)`` planes."""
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


# -- the coarse search ------------------------------------------------------------------------


def score_field(
    model: WallModel, res_m: float, sigma_m: float, margin_m: float
) -> tuple[FloatArray, FloatArray]:
    """`agent.icp._score_field`: the field ``exp(-d²/2σ²)`` of Q's densely drawn segments."""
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
    d = distance_within(~free, math.ceil(4.0 * sigma_m / res_m))
    S: FloatArray = np.exp(-0.5 * (d * res_m / sigma_m) ** 2)
    return S, lo


def score_volume(
    P: FloatArray, model: WallModel, init: FloatArray, config: AlignConfig
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """`agent.icp._score_volume`: one gather of ``(n_rot, n_x, n_y, K)`` field cells, summed
    over the points."""
    xy_step_m = config.xy_step_m
    res = xy_step_m / max(1, round(xy_step_m / 0.05))
    shift = round(xy_step_m / res)
    S, lo = score_field(
        model, res, config.sigma_m, margin_m=config.search_xy_m + 4 * config.sigma_m
    )
    S = np.pad(S, 1)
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
    cols = ci[:, None, None, :] + shift * steps[None, :, None, None]  # (R, nx, 1, K)
    rows = ri[:, None, None, :] + shift * steps[None, None, :, None]  # (R, 1, ny, K)
    cols = np.minimum(np.maximum(cols, 0), S.shape[1] - 1)
    rows = np.minimum(np.maximum(rows, 0), S.shape[0] - 1)
    vol: FloatArray = S[rows, cols].sum(axis=3)  # (R, nx, ny)
    return vol, thetas, steps


# -- the refinement and the score --------------------------------------------------------------


def _normal_equations(
    x: FloatArray,
    cp: FloatArray,
    inside: NDArray[np.bool_],
    k: NDArray[np.int64],
    model: WallModel,
    cauchy_m: float,
    counts: list[int],
) -> tuple[FloatArray, FloatArray]:
    """The Cauchy-weighted 3×3 ``H`` and ``g`` of each start, over its own matched rows
    (``counts`` of them, in order) of the points ``x`` and their closest points ``cp``."""
    e = x - cp
    W = weights(model, inside, k)
    We = (W @ e[:, :, None])[:, :, 0]
    r2 = (e * We).sum(axis=1)
    c2 = cauchy_m * cauchy_m
    w = 1.0 / (1.0 + r2 / c2)
    J = np.zeros((len(x), 2, 3))
    J[:, 0, 0] = 1.0
    J[:, 1, 1] = 1.0
    J[:, 0, 2] = -x[:, 1]
    J[:, 1, 2] = x[:, 0]
    wJt = J.transpose(0, 2, 1) * w[:, None, None]  # (n, 3, 2)
    HH = wJt @ (W @ J)
    gg = wJt @ We[:, :, None]
    # each start's sums over its own rows (a segmented sum adds in another order)
    spans = list(itertools.pairwise(np.concatenate([[0], np.cumsum(counts)])))
    Hs = np.stack([HH[lo:hi].sum(axis=0) for lo, hi in spans])
    gs = np.stack([gg[lo:hi].sum(axis=0)[:, 0] for lo, hi in spans])
    Hs[:, [0, 1, 2], [0, 1, 2]] += 1e-6 * np.asarray(counts, dtype=np.float64)[:, None]
    return Hs, gs


def refine_sums(
    P: FloatArray, Ts: FloatArray, model: WallModel, gate_m: float, cauchy_m: float
) -> tuple[FloatArray, FloatArray, list[int]]:
    """Each start's ``H``, ``g`` and match count (``ns_refine_sums``); the sums of a start
    without a match are zero (plus nothing on the diagonal)."""
    Hs, gs, counts = [], [], []
    for T in Ts:
        X = apply_points(T, P)
        c, dist, inside, k = closest(X, model)
        m = dist <= gate_m
        n = int(m.sum())
        counts.append(n)
        if n == 0:
            Hs.append(np.zeros((3, 3)))
            gs.append(np.zeros(3))
            continue
        H, g = _normal_equations(X[m], c[m], inside[m], k[m], model, cauchy_m, [n])
        Hs.append(H[0])
        gs.append(g[0])
    return np.array(Hs), np.array(gs), counts


def refine_all(
    P: FloatArray, model: WallModel, starts: list[FloatArray], config: AlignConfig
) -> list[tuple[FloatArray, int]]:
    """`agent.icp.refine_all` with the array arithmetic: ``[(T, iterations)]``."""
    Ts = [np.asarray(s, dtype=np.float64).copy() for s in starts]
    iterations = [0] * len(Ts)
    running = list(range(len(Ts)))
    K = len(P)
    for _ in range(config.iterations):
        if not running:
            break
        X = np.concatenate([apply_points(Ts[h], P) for h in running])
        c, dist, inside, k = closest(X, model)
        m = dist <= config.gate_m
        keep: list[int] = []
        counts: list[int] = []
        for a, h in enumerate(running):
            iterations[h] += 1
            n = int(m[a * K : (a + 1) * K].sum())
            if n >= 3:
                keep.append(h)
                counts.append(n)
            else:
                m[a * K : (a + 1) * K] = False
        if not keep:
            break
        Hs, gs = _normal_equations(X[m], c[m], inside[m], k[m], model, config.cauchy_m, counts)
        running = []
        for h, delta in zip(keep, _solve(Hs, gs), strict=True):
            if delta is None:
                continue
            Ts[h] = compose(delta, Ts[h])
            if np.abs(delta).max() >= config.step_tol:
                running.append(h)
    return list(zip(Ts, iterations, strict=True))


def evaluate(
    P: FloatArray, model: WallModel, T: FloatArray, inlier_m: float
) -> tuple[int, float, float]:
    """`agent.acceptance.evaluate`'s ``(inliers, residual_m, conditioning)``."""
    X = apply_points(T, P)
    _, dist, inside, k = closest(X, model)
    ok = dist <= inlier_m
    n = int(ok.sum())
    if n == 0:
        return 0, np.inf, 0.0
    Ht = weights(model, inside[ok], k[ok]).sum(axis=0) / n
    cond = float(np.linalg.eigvalsh(Ht)[0])
    return n, float(np.sqrt(np.mean(dist[ok] ** 2))), cond


def inliers_within_reach(
    P: ArrayLike, Q: ArrayLike, T0: ArrayLike, shift_m: float, turn_rad: float, inlier_m: float
) -> int:
    """`agent.acceptance.inliers_within_reach`: every point of P against every point of Q."""
    P_ = np.asarray(P, dtype=np.float64).reshape(-1, 2)
    Q_ = np.asarray(Q, dtype=np.float64).reshape(-1, 2)
    if len(P_) == 0 or len(Q_) == 0:
        return 0
    seg = wall_model(Q_).segments
    longest = float(np.max(np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])))
    T = np.asarray(T0, dtype=np.float64).reshape(3)
    reach = inlier_m + 0.5 * longest + shift_m + np.hypot(P_[:, 0], P_[:, 1]) * turn_rad
    d = np.sqrt(sq_dists(apply_points(T, P_), Q_).min(axis=1))
    return int(np.count_nonzero(d <= reach * (1.0 + 1e-9) + 1e-9))


# -- the radio's per-tick loops ----------------------------------------------------------------

_POSE_HEAD = 0x11
_POSE_DTYPE = np.dtype(
    [
        ("kv", "u1"),
        ("sender", "u1"),
        ("tick", "<u4"),
        ("x", "<i4"),
        ("y", "<i4"),
        ("th", "<i2"),
        ("crc", "u1"),
    ]
)


@cache
def _crc_by_position(n: int) -> NDArray[np.uint8]:
    """``(n, 256)``: row r holds the CRC-8 of a byte followed by r zero bytes (the CRC is
    linear over GF(2): a message's CRC is the XOR of its bytes' rows)."""
    return np.array(
        [[crc8(bytes([b]) + bytes(r)) for b in range(256)] for r in range(n)], dtype=np.uint8
    )


def pose_columns(
    packets: Sequence[bytes],
) -> tuple[list[bool], list[int], list[float], list[float], list[float]]:
    """The pose packets among ``packets``, decoded at once, as columns aligned with
    ``packets``: ``(valid, sender, x [m], y [m], heading [rad])`` (the other columns mean
    nothing where ``valid`` is False)."""
    n_all = len(packets)
    idx = [
        k
        for k, d in enumerate(packets)
        if isinstance(d, bytes) and len(d) == POSE_BYTES and d[0] == _POSE_HEAD
    ]
    out_v, out_s = [False] * n_all, [0] * n_all
    out_x, out_y, out_t = [0.0] * n_all, [0.0] * n_all, [0.0] * n_all
    if not idx:
        return out_v, out_s, out_x, out_y, out_t
    raw = np.frombuffer(b"".join(packets[k] for k in idx), dtype=np.uint8).reshape(-1, POSE_BYTES)
    n = POSE_BYTES - 1
    crc = np.bitwise_xor.reduce(_crc_by_position(n)[np.arange(n - 1, -1, -1), raw[:, :n]], axis=1)
    rec = raw.view(_POSE_DTYPE)[:, 0]
    th = rec["th"]
    valid: list[bool] = ((crc == raw[:, n]) & (th > -18000) & (th <= 18000)).tolist()
    sender: list[int] = rec["sender"].tolist()
    xs: list[float] = (rec["x"] / 1000.0).tolist()
    ys: list[float] = (rec["y"] / 1000.0).tolist()
    ths: list[float] = ((th / 100.0) * (math.pi / 180.0)).tolist()
    for i, k in enumerate(idx):
        out_v[k], out_s[k], out_x[k], out_y[k], out_t[k] = valid[i], sender[i], xs[i], ys[i], ths[i]
    return out_v, out_s, out_x, out_y, out_t


def receive(listener: Any, packets: tuple[bytes, ...], tick: int) -> None:
    """`agent.neighbours.Listener.receive` as a Python loop over `pose_columns`."""
    valid, senders, xs, ys, ths = pose_columns(packets)
    c = listener.config
    for data, good, j, px, py, pt in zip(packets, valid, senders, xs, ys, ths, strict=True):
        if not good:
            listener._take_packet(data, tick)
            continue
        if j == listener.uav:
            continue
        nb = listener.neighbours.get(j)
        if nb is not None and nb.pose is not None:
            last = nb.pose
            ticks = tick - nb.pose_tick
            if (
                0 < ticks <= c.pose_fresh_ticks
                and math.hypot(px - last[0], py - last[1]) <= c.jump_m + c.max_step_m * ticks
            ):
                nb.pose, nb.pose_tick = (px, py, pt), tick
                continue
        listener._take_pose(j, (px, py, pt), tick)


def others(
    neighbours: dict[int, Neighbour],
    resolved: dict[int, FloatArray],
    layout: dict[int, FloatArray],
    tick: int,
    fresh: int,
) -> dict[int, Pose]:
    """`agent.placement.Placement.others`: the fresh poses with a transform, placed through
    one batched `protocol.geometry.apply_poses_each`."""
    ids: list[int] = []
    Ts: list[FloatArray] = []
    poses: list[Pose] = []
    for j, nb in neighbours.items():
        if nb.pose is None or tick - nb.pose_tick > fresh:
            continue
        T = resolved.get(j)
        if T is None:
            T = layout.get(j)
            if T is None:
                continue
        ids.append(j)
        Ts.append(T)
        poses.append(nb.pose)
    if not ids:
        return {}
    placed = geometry.apply_poses_each(np.asarray(Ts), np.asarray(poses)).tolist()
    return {j: (p[0], p[1], p[2]) for j, p in zip(ids, placed, strict=True)}

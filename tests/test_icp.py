"""Sparse points, ICP alignment and the transform chain, against known truth."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy import ndimage

from agent.acceptance import evaluate, inliers_within_reach
from agent.alignment import AlignConfig
from agent.chain import ChainConfig, TransformChain
from agent.icp import align, icp_point_to_point, refine_all
from agent.points import (
    cells_to_points,
    count_points,
    distance_within,
    extract_points,
    indices_to_points,
    points_to_cells,
    points_to_indices,
)
from agent.swarm_config import SwarmConfig
from agent.walls import wall_model_of
from protocol.geometry import (
    MapFrame,
    apply_points,
    apply_poses,
    compose,
    invert,
    se2,
    transform_error_m_rad,
    wrap_angle,
)
from tests.conftest import DATA
from world.geometry import cast_rays, distance_to_walls, segments_cross

FloatArray = NDArray[np.float64]
SHARED = DATA
SENT = SwarmConfig()  # the sparse points as the swarm sends them
SIZE, CELL_M, SPACING_M, MAX_POINTS = 100, 0.1, SENT.point_spacing_m, SENT.max_points
FRAME = MapFrame(SIZE, CELL_M)
OCCUPIED_BELOW = SENT.occupied_below
TOL_M, TOL_RAD = 0.10, np.deg2rad(2.0)  # per pair, as the mission's target
FLOWN = AlignConfig()
REFINE = replace(FLOWN, search_xy_m=0.0, search_theta_rad=0.0)  # from the initial guess only


# ---------------------------------------------------------------- synthetic maps of real plans


def _plans() -> list[tuple[FloatArray, FloatArray]]:
    files = sorted((SHARED / "worlds" / "houseexpo").glob("*.json"))
    if not files:
        pytest.skip("tests/data/worlds/houseexpo is absent")
    out = []
    for f in files:
        d = json.loads(f.read_text())
        out.append((np.asarray(d["walls"], float), np.asarray(d["starts"], float)))
    return out


def _map_of(walls: FloatArray, frame: FloatArray, rng: np.random.Generator) -> NDArray[np.uint8]:
    """An agent's 10 cm map in its frame (x, y, yaw in the world): the wall hits of 360° scans
    (4 m range, 1 cm noise) from its start and five viewpoints within 3 m in sight of it."""
    views = [frame[:2]]
    for _ in range(200):
        if len(views) == 6:
            break
        v = frame[:2] + rng.uniform(-3.0, 3.0, 2)
        if (
            distance_to_walls(walls, v[None])[0] >= 0.3
            and not segments_cross(walls, frame[:2][None], v[None])[0]
        ):
            views.append(v)
    hits = []
    for v in views:
        ang = rng.uniform(0, 2 * np.pi) + np.linspace(0, 2 * np.pi, 240, endpoint=False)
        r = cast_rays(walls, np.repeat(v[None], len(ang), 0), ang)
        ok = r < 4.0
        rr = r[ok] + rng.normal(0.0, 0.01, ok.sum())
        hits.append(v + rr[:, None] * np.stack([np.cos(ang[ok]), np.sin(ang[ok])], 1))
    h = apply_points(invert(frame), np.concatenate(hits))
    r_, c_, inside = points_to_cells(h, FRAME)
    grid = np.full((SIZE, SIZE), 127, np.uint8)
    grid[r_[inside], c_[inside]] = 0
    return grid


def _pair(
    walls: FloatArray, starts: FloatArray, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Two agents at two of the plan's starts, each with a random map orientation: their
    independently sampled sparse points P (sender) and Q (receiver), and the true T_Q<-P."""
    i, j = rng.choice(len(starts), 2, replace=False)
    fq = se2(starts[i, 0], starts[i, 1], rng.uniform(-np.pi, np.pi))
    fp = se2(starts[j, 0], starts[j, 1], rng.uniform(-np.pi, np.pi))
    Q = extract_points(_map_of(walls, fq, rng), CELL_M, SPACING_M, OCCUPIED_BELOW, MAX_POINTS)
    P = extract_points(_map_of(walls, fp, rng), CELL_M, SPACING_M, OCCUPIED_BELOW, MAX_POINTS)
    return P, Q, compose(invert(fq), fp)


def _offset(T: FloatArray, rng: np.random.Generator) -> FloatArray:
    return T + np.array([*rng.uniform(-1.0, 1.0, 2), np.deg2rad(rng.uniform(-30.0, 30.0))])


# ---------------------------------------------------------------- sparse point extraction


def test_that_cells_and_points_convert_both_ways() -> None:
    rows, cols = np.array([0, 50, 99]), np.array([0, 49, 99])
    p = cells_to_points(rows, cols, FRAME)
    np.testing.assert_allclose(p, [[-4.95, -4.95], [-0.05, 0.05], [4.95, 4.95]], atol=1e-12)
    r, c, inside = points_to_cells(p, FRAME)
    assert inside.all() and (r == rows).all() and (c == cols).all()
    idx = points_to_indices(np.vstack([p, [[6.0, 0.0]]]), FRAME)
    np.testing.assert_array_equal(idx, rows * SIZE + cols)  # the outside point is dropped
    np.testing.assert_allclose(indices_to_points(idx, FRAME), p)


def test_that_extract_points_is_evenly_spaced_and_covers_every_obstacle() -> None:
    grid = np.full((SIZE, SIZE), 255, np.uint8)
    grid[20, 10:90] = 0  # a wall along x
    grid[20:80, 10] = 0  # a wall along y
    rr, cc = np.nonzero(grid == 0)
    pts = extract_points(grid, CELL_M, 0.4, OCCUPIED_BELOW, max_points=200)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 1e9
    assert d.min() >= 0.4 - 1e-9
    obstacles = cells_to_points(rr, cc, FRAME)
    nearest = np.linalg.norm(obstacles[:, None] - pts[None], axis=2).min(axis=1)
    assert nearest.max() < 0.4  # every obstacle cell has a kept point within the spacing
    assert 0.35 <= np.median(d.min(axis=1)) <= 0.5  # evenly: nearest neighbour ≈ spacing
    assert len(pts) == pytest.approx((8.0 + 6.0) / 0.4, abs=3)


def test_that_extract_points_keeps_to_the_budget_by_widening_the_spacing() -> None:
    grid = np.full((SIZE, SIZE), 127, np.uint8)
    grid[5, :] = 0
    grid[95, :] = 0
    pts = extract_points(grid, CELL_M, 0.2, OCCUPIED_BELOW, max_points=30)
    assert len(pts) <= 30
    assert (pts[:, 1] > 4.0).any() and (pts[:, 1] < -4.0).any()  # both walls, not truncated
    free = np.full((SIZE, SIZE), 200, np.uint8)
    assert extract_points(free, CELL_M, 0.3, OCCUPIED_BELOW, 64).shape == (0, 2)


def _sequential_walk(occ: NDArray[np.bool_], spacing_cells: float) -> list[tuple[int, int]]:
    """The paper's walk as written: every obstacle cell in raster order, kept unless a kept
    point lies strictly within the spacing."""
    kept: list[tuple[int, int]] = []
    for r, c in zip(*np.nonzero(occ), strict=True):
        if all((r - kr) ** 2 + (c - kc) ** 2 >= spacing_cells**2 for kr, kc in kept):
            kept.append((int(r), int(c)))
    return kept


def test_that_extract_points_keeps_the_cells_of_the_sequential_walk() -> None:
    rng = np.random.default_rng(4)
    for trial in range(40):
        n = int(rng.integers(5, 40))
        grid = np.where(rng.random((n, n)) < rng.uniform(0.05, 0.6), 0, 255).astype(np.uint8)
        spacing = float(rng.choice([0.1, 0.15, 0.2, 0.25, 0.35, 0.437, 0.6]))
        walk = _sequential_walk(grid < OCCUPIED_BELOW, spacing / CELL_M)
        pts = extract_points(grid, CELL_M, spacing, OCCUPIED_BELOW, max_points=10_000)
        rows, cols = np.array(walk, dtype=np.int64).reshape(-1, 2).T
        frame = MapFrame(n, CELL_M)
        np.testing.assert_array_equal(pts, cells_to_points(rows, cols, frame), f"{trial}")
        # the count before widening the spacing, up to a limit, is the walk's
        for limit in (1, 12, len(walk) + 1):
            got = count_points(grid, CELL_M, spacing, OCCUPIED_BELOW, limit)
            assert got == min(limit, len(walk))


# ---------------------------------------------------------------- ICP


def test_that_paper_icp_recovers_a_transform_of_the_same_samples() -> None:
    rng = np.random.default_rng(1)
    Q = np.concatenate(
        [
            np.stack([np.linspace(-3, 3, 20), np.full(20, -2.0)], 1),
            np.stack([np.full(15, 3.0), np.linspace(-2, 2, 15)], 1),
            np.stack([np.linspace(-3, 0, 10), np.full(10, 2.0)], 1),
        ]
    )
    T = se2(0.08, -0.06, np.deg2rad(2.0))  # within the nearest-neighbour basin
    P = apply_points(invert(T), Q) + rng.normal(0, 0.002, Q.shape)
    a = icp_point_to_point(P, Q, init=(0.0, 0.0, 0.0), max_dist=0.8, iters=100)
    et, er = transform_error_m_rad(a.T, T)
    assert et < 0.01 and er < np.deg2rad(0.2)
    assert a.overlap == 1.0


def test_that_align_recovers_known_transforms_between_independent_samples_of_real_walls() -> None:
    plans = _plans()
    rng = np.random.default_rng(7)
    errs, ok, posed = [], 0, 0
    for k in range(40):
        walls, starts = plans[k % len(plans)]
        P, Q, T = _pair(walls, starts, rng)
        init = _offset(T, rng)
        if not align(P, Q, T, REFINE).accepted:
            continue  # ill-posed from the truth itself (e.g. one straight wall): skip
        posed += 1
        a = align(P, Q, init, FLOWN)
        et, er = transform_error_m_rad(a.T, T)
        errs.append((et, er))
        ok += int(a.accepted and et <= TOL_M and er <= TOL_RAD)
    e = np.array(errs)
    assert posed >= 25
    assert ok / posed >= 0.85
    assert np.median(e[:, 0]) <= 0.06 and np.median(e[:, 1]) <= np.deg2rad(0.5)


def _within(T: FloatArray, truth: FloatArray) -> bool:
    et, er = transform_error_m_rad(T, truth)
    return et <= TOL_M and er <= TOL_RAD


def test_that_align_does_better_than_the_papers_icp_from_poor_guesses() -> None:
    plans = _plans()
    rng = np.random.default_rng(11)
    ours = paper = 0
    for k in range(20):
        walls, starts = plans[k % len(plans)]
        P, Q, T = _pair(walls, starts, rng)
        init = _offset(T, rng)
        ours += (
            sum(
                x <= t
                for x, t in zip(
                    transform_error_m_rad(align(P, Q, init, FLOWN).T, T),
                    (TOL_M, TOL_RAD),
                    strict=True,
                )
            )
            == 2
        )
        pt = icp_point_to_point(P, Q, init, max_dist=0.5).T
        paper += (
            sum(x <= t for x, t in zip(transform_error_m_rad(pt, T), (TOL_M, TOL_RAD), strict=True))
            == 2
        )
    assert ours >= 2 * paper and ours >= 14


def test_that_points_of_another_house_are_rejected() -> None:
    plans = _plans()
    rng = np.random.default_rng(3)
    accepted = 0
    for k in range(20):
        walls, starts = plans[k % len(plans)]
        _, Q, T = _pair(walls, starts, rng)
        w2, s2 = plans[(k + 3) % len(plans)]
        P_other, _, _ = _pair(w2, s2, rng)
        accepted += int(align(P_other, Q, _offset(T, rng), FLOWN).accepted)
    assert accepted <= 2  # a few per cent are: bench/bench_icp.py, icp_unrelated_accept_rate


def test_that_a_single_straight_wall_is_rejected_as_degenerate() -> None:
    rng = np.random.default_rng(4)
    Q = np.stack([np.arange(-4.0, 4.0, 0.35), np.zeros(23)], 1)
    P = np.stack([np.arange(-3.9, 4.0, 0.35), rng.normal(0, 0.01, 23)], 1)
    a = align(P, Q, (0.3, 0.0, 0.0), FLOWN)
    assert not a.accepted and a.reason in ("degenerate geometry", "ambiguous")


def test_that_random_points_are_rejected() -> None:
    rng = np.random.default_rng(5)
    plans = _plans()
    walls, starts = plans[0]
    _, Q, T = _pair(walls, starts, rng)
    P = rng.uniform(-5, 5, (40, 2))
    assert not align(P, Q, T, FLOWN).accepted


# ---------------------------------------------------------------- SE(2) and the chain


def test_that_compose_and_invert_are_consistent() -> None:
    rng = np.random.default_rng(6)
    a = se2(1.0, -2.0, 2.5)
    b = se2(-0.3, 0.7, 1.9)
    p = rng.normal(size=(5, 2))
    np.testing.assert_allclose(apply_points(compose(a, b), p), apply_points(a, apply_points(b, p)))
    np.testing.assert_allclose(compose(a, invert(a)), np.zeros(3), atol=1e-12)
    assert -np.pi < compose(a, b)[2] <= np.pi  # 2.5 + 1.9 wrapped
    assert float(wrap_angle(np.pi)) == pytest.approx(np.pi)
    assert float(wrap_angle(-np.pi)) == pytest.approx(np.pi)
    pose = np.array([0.5, 0.5, 3.0])
    q = apply_poses(a, pose)
    assert q[2] == pytest.approx(float(wrap_angle(5.5)))
    np.testing.assert_allclose(apply_poses(invert(a), q), pose, atol=1e-12)


def _truth(n: int) -> list[FloatArray]:
    rng = np.random.default_rng(8)
    return [se2(*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi)) for _ in range(n)]


def _rel(frames: list[FloatArray], i: int, j: int) -> FloatArray:
    return compose(invert(frames[i]), frames[j])  # T_i<-j


def test_that_the_chain_composes_along_a_path_and_survives_a_missing_link() -> None:
    F = _truth(4)
    ch = TransformChain()
    # the paper's chain: each agent aligned to the one before it, both directions reported
    ch.add(0, 1, _rel(F, 0, 1), tick=10)
    ch.add(2, 1, _rel(F, 2, 1), tick=10)  # as agent 2 reports it: T_2<-1
    ch.add(2, 3, _rel(F, 2, 3), tick=10)
    for j in range(4):
        T = ch.resolve(0, j, now=10)
        assert T is not None
        et, er = transform_error_m_rad(T, _rel(F, 0, j))
        assert et < 1e-9 and er < 1e-9
    # without the link 2 <- 1, 3 is out of reach until another link appears
    ch = TransformChain()
    ch.add(0, 1, _rel(F, 0, 1), tick=10)
    ch.add(2, 3, _rel(F, 2, 3), tick=10)
    assert ch.resolve(0, 3, now=12) is None
    ch.add(3, 0, _rel(F, 3, 0), tick=12)
    T = ch.resolve(0, 2, now=12)
    assert T is not None and transform_error_m_rad(T, _rel(F, 0, 2))[0] < 1e-9
    assert sorted(ch.resolve_all(0, now=12)) == [0, 1, 2, 3]


def test_that_the_chain_prefers_fresh_low_residual_edges() -> None:
    F = _truth(3)
    bad = compose(_rel(F, 0, 2), se2(0.5, 0.0, 0.0))
    ch = TransformChain(replace(ChainConfig(), age_scale_ticks=50.0))
    ch.add(0, 2, bad, tick=0, residual_m=0.04)  # direct but stale and poor
    ch.add(0, 1, _rel(F, 0, 1), tick=90, residual_m=0.01)
    ch.add(1, 2, _rel(F, 1, 2), tick=90, residual_m=0.01)
    T = ch.resolve(0, 2, now=95)
    assert T is not None and transform_error_m_rad(T, _rel(F, 0, 2))[0] < 1e-9
    assert not ch.add(0, 1, bad, tick=50)  # older than the held edge: ignored
    ch.forget_agent(1)
    T = ch.resolve(0, 2, now=95)
    assert T is not None and np.allclose(T, bad, atol=1e-12)  # falls back on the direct edge
    assert [(e.to, e.frm) for e in ch.edges()] == [(0, 2)]


def test_that_the_windowed_distance_transform_is_exact_up_to_its_radius() -> None:
    rng = np.random.default_rng(0)
    for trial in range(40):
        m = rng.random((int(rng.integers(3, 40)), int(rng.integers(3, 40)))) < 0.08
        if not m.any():
            continue
        radius = 1 + trial % 6
        ref = ndimage.distance_transform_edt(~m)
        np.testing.assert_allclose(
            distance_within(m, radius), np.where(ref <= radius + 1e-9, ref, np.inf)
        )


def test_that_refining_starts_together_gives_the_numbers_of_refining_each_alone() -> None:
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 1.0, 31)[:, None]
    Q = np.vstack(
        [
            np.hstack([3.0 * t, 0.0 * t]),
            np.hstack([3.0 + 0.0 * t, 2.0 * t]),
            np.hstack([3.0 * t, 2.0 + 0.0 * t]),
            np.hstack([1.2 + 0.0 * t, 1.2 + 0.8 * t]),
        ]
    )
    T_true = np.array([0.3, -0.2, 0.15])
    P = apply_points(invert(T_true), Q[::3]) + rng.normal(0.0, 0.01, (len(Q[::3]), 2))
    model = wall_model_of(Q)
    starts = [
        np.zeros(3),
        T_true + np.array([0.1, 0.05, -0.05]),
        T_true + np.array([-0.2, 0.1, 0.1]),
        np.array([20.0, 20.0, 0.0]),  # nothing within the gate: stops at once
    ]
    together = refine_all(P, model, starts, FLOWN)
    alone = [refine_all(P, model, [s], FLOWN)[0] for s in starts]

    for (Ta, na), (Tb, nb) in zip(together, alone, strict=True):
        assert na == nb
        assert np.array_equal(Ta, Tb)
    assert np.hypot(*(together[1][0][:2] - T_true[:2])) < 0.02  # and it converges
    assert together[3][1] == 1 and np.array_equal(together[3][0], starts[3])


_ROOM = np.array(  # a 3 m x 2 m room with an inner wall stub: (ax, ay, bx, by) [m]
    [[0, 0, 3, 0], [3, 0, 3, 2], [3, 2, 0, 2], [0, 2, 0, 0], [1.2, 1.2, 1.2, 2.0]], dtype=float
)


def _room_points(rng: np.random.Generator, n: int | None = None) -> FloatArray:
    """Points along the room's walls (1 cm noise): every 0.3 m, or ``n`` at random places."""
    segs = []
    for ax, ay, bx, by in _ROOM:
        length = float(np.hypot(bx - ax, by - ay))
        k = max(int(length / 0.3), 1)
        t = np.arange(k) / k if n is None else rng.random(max(n * k // 30, 1))
        segs.append(np.stack([ax + t * (bx - ax), ay + t * (by - ay)], axis=1))
    pts = np.vstack(segs)
    return pts + rng.normal(0.0, 0.01, pts.shape)


def test_that_the_reach_bound_is_never_below_the_inliers_of_a_transform_in_its_window() -> None:
    rng = np.random.default_rng(11)
    windows = [(0.15, np.deg2rad(8.0)), (0.3, 0.0), (0.0, 0.0)]
    for k in range(300):
        shift, turn = windows[k % 3]
        Q = _room_points(rng)
        T_true = np.array([*rng.uniform(-4.0, 4.0, 2), rng.uniform(-np.pi, np.pi)])
        # P: part of the room seen from the other frame, and some clutter
        P = apply_points(invert(T_true), _room_points(rng, 20))  # between Q's points too
        P = np.vstack([P, rng.uniform(-6.0, 6.0, (int(rng.integers(0, 10)), 2))])
        T0 = T_true + np.array([*rng.uniform(-1.5, 1.5, 2), rng.uniform(-0.5, 0.5)])
        bound = inliers_within_reach(P, Q, T0, shift, turn, FLOWN.inlier_m)
        model = wall_model_of(Q)
        for _ in range(5):  # transforms anywhere in the window, its corners included
            d = rng.uniform(-1.0, 1.0, 3)
            d[:2] *= shift / max(1.0, float(np.hypot(*d[:2])))
            d[2] *= turn
            assert evaluate(P, model, T0 + d, FLOWN.inlier_m).inliers <= bound
        assert evaluate(P, model, T0, FLOWN.inlier_m).inliers <= bound


def test_that_the_reach_bound_keeps_a_true_match_and_rules_out_a_distant_one() -> None:
    rng = np.random.default_rng(12)
    Q = _room_points(rng)
    T = np.array([1.0, -0.5, 0.4])
    P = apply_points(invert(T), Q) + rng.normal(0.0, 0.01, Q.shape)
    turn, inlier_m = np.deg2rad(8.0), FLOWN.inlier_m
    near = inliers_within_reach(P, Q, T + np.array([0.1, -0.05, 0.05]), 0.15, turn, inlier_m)
    assert near == len(P)
    far = inliers_within_reach(P, Q, T + np.array([6.0, 0.0, 0.0]), 0.15, turn, inlier_m)
    assert far == 0
    # and align finds nothing acceptable in such a window
    window = replace(FLOWN, search_xy_m=0.15, search_theta_rad=turn)
    a = align(P, Q, T + np.array([6.0, 0.0, 0.0]), window)
    assert not a.accepted and a.reason == "few inliers"

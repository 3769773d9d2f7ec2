"""Benchmark of map alignment on the HouseExpo floor plans in tests/data.

Each trial builds two agents' maps of the same place independently: each agent starts at one
of the plan's start positions with its own (random) map orientation, looks around from a few
viewpoints near its start (360° of beams, 4 m range, 1 cm noise), draws the hits into its own
100 × 100 map of 10 cm cells, and extracts its sparse points (0.35 m apart, at most 48). The
true transform between the two map frames is known from the start poses; the initial guess is
the truth offset by up to ±1 m in x and y and ±30° (uniform). Success: within 10 cm and 2° of
the truth (the mission's per-pair bound; for :func:`agent.icp.align` also accepted).
:func:`agent.icp.align` runs with the configuration the swarm flies.

The synthetic-map helpers here are repeated, deliberately self-contained, in
``tests/test_icp.py``.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agent.alignment import AlignConfig
from agent.icp import align, icp_point_to_point
from agent.points import extract_points, points_to_cells
from agent.swarm_config import SwarmConfig
from protocol.geometry import MapFrame, compose, invert, se2, transform_error_m_rad
from world.geometry import cast_rays, distance_to_walls, segments_cross

FloatArray = NDArray[np.float64]

SHARED = Path(__file__).resolve().parents[1] / "tests" / "data"
SENT = SwarmConfig()  # the sparse points as the swarm sends them
SIZE, CELL_M, SPACING_M, MAX_POINTS = 100, 0.1, SENT.point_spacing_m, SENT.max_points
FRAME = MapFrame(SIZE, CELL_M)
OCCUPIED_BELOW = SENT.occupied_below
FLOWN = AlignConfig()
REFINE = replace(FLOWN, search_xy_m=0.0, search_theta_rad=0.0)  # from the initial guess only
TRANS_TOL_M, ROT_TOL_RAD = 0.10, np.deg2rad(2.0)  # the mission's per-pair bound
# each agent looks around from its start and N_VIEWS - 1 viewpoints within VIEW_RADIUS_M
N_VIEWS, VIEW_RADIUS_M = 6, 3.0
N_RAYS, MAX_RANGE_M, NOISE_M = 240, 4.0, 0.01  # 360° of beams from each


def load_plans(root: Path = SHARED) -> list[tuple[FloatArray, FloatArray]]:
    """``(walls (M, 4), starts (S, 3) [m, m, deg])`` of every HouseExpo plan under ``root``."""
    out = []
    for f in sorted((root / "worlds" / "houseexpo").glob("*.json")):
        d = json.loads(f.read_text())
        out.append((np.asarray(d["walls"], float), np.asarray(d["starts"], float)))
    return out


def observe(walls: FloatArray, start_xy: FloatArray, rng: np.random.Generator) -> FloatArray:
    """World-frame wall hits [m] seen from the start and random viewpoints in sight of it."""
    views = [np.asarray(start_xy, float)]
    tries = 0
    while len(views) < N_VIEWS and tries < 200:
        tries += 1
        v = start_xy + rng.uniform(-VIEW_RADIUS_M, VIEW_RADIUS_M, 2)
        if distance_to_walls(walls, v[None])[0] < 0.3:
            continue
        if segments_cross(walls, start_xy[None], v[None])[0]:
            continue
        views.append(v)
    hits = []
    for v in views:
        ang = rng.uniform(0, 2 * np.pi) + np.linspace(0, 2 * np.pi, N_RAYS, endpoint=False)
        r = cast_rays(walls, np.repeat(v[None], N_RAYS, 0), ang)
        ok = r < MAX_RANGE_M
        rr = r[ok] + rng.normal(0, NOISE_M, ok.sum())
        hits.append(v + rr[:, None] * np.stack([np.cos(ang[ok]), np.sin(ang[ok])], 1))
    return np.concatenate(hits)


def agent_map(walls: FloatArray, frame: FloatArray, rng: np.random.Generator) -> NDArray[np.uint8]:
    """One agent's 100 × 100 map (0 = hit, 127 = unknown) in its map frame ``frame`` =
    (x, y, yaw) in the world: its hits drawn into 10 cm cells, as a SLAM map would hold them."""
    hits_w = observe(walls, frame[:2], rng)
    c, s = np.cos(frame[2]), np.sin(frame[2])
    hits_m = (hits_w - frame[:2]) @ np.array([[c, -s], [s, c]])
    r, col, inside = points_to_cells(hits_m, FRAME)
    grid = np.full((SIZE, SIZE), 127, np.uint8)
    grid[r[inside], col[inside]] = 0
    return grid


def make_pair(
    walls: FloatArray, starts: FloatArray, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(P, Q, T_true)``: the sender's sparse points P, the receiver's sparse points Q, and
    the true transform from P's frame into Q's."""
    i, j = rng.choice(len(starts), 2, replace=False)
    fa = se2(starts[i, 0], starts[i, 1], rng.uniform(-np.pi, np.pi))
    fb = se2(starts[j, 0], starts[j, 1], rng.uniform(-np.pi, np.pi))
    ga, gb = agent_map(walls, fa, rng), agent_map(walls, fb, rng)
    P = extract_points(gb, CELL_M, SPACING_M, OCCUPIED_BELOW, MAX_POINTS)
    Q = extract_points(ga, CELL_M, SPACING_M, OCCUPIED_BELOW, MAX_POINTS)
    return P, Q, compose(invert(fa), fb)


def perturb(T: FloatArray, rng: np.random.Generator) -> FloatArray:
    """``T`` offset by up to ±1 m in x and y and ±30° (uniform)."""
    return T + np.array([*rng.uniform(-1.0, 1.0, 2), np.deg2rad(rng.uniform(-30, 30))])


def _ok(T: FloatArray, truth: FloatArray) -> bool:
    et, er = transform_error_m_rad(T, truth)
    return et <= TRANS_TOL_M and er <= ROT_TOL_RAD


def run(trials: int = 200, seed: int = 0) -> dict[str, float]:
    """Success rates of :func:`align` and of the paper's ICP, and the time of one ICP.

    Rates are over the *well-posed* trials: those where ``align`` started from the truth
    (no search) accepts, i.e. the two maps share enough non-parallel walls for any alignment
    to be determined (one straight wall is not). ``icp_false_accept_rate`` is over all trials
    (accepted but outside the tolerance); ``icp_unrelated_accept_rate`` aligns the receiver's
    points with a sender's from another house (any acceptance is wrong).
    """
    plans = load_plans()
    if not plans:
        return {}
    rng = np.random.default_rng(seed)
    ours = p2p = false_acc = posed = unrelated = 0
    errs, times_align = [], []
    for k in range(trials):
        walls, starts = plans[k % len(plans)]
        P, Q, T = make_pair(walls, starts, rng)
        init = perturb(T, rng)
        t0 = time.perf_counter()
        a = align(P, Q, init, FLOWN)
        times_align.append(time.perf_counter() - t0)
        good = _ok(a.T, T)
        false_acc += int(a.accepted and not good)
        if align(P, Q, T, REFINE).accepted:
            posed += 1
            ours += int(a.accepted and good)
            p2p += int(_ok(icp_point_to_point(P, Q, init, max_dist=0.5).T, T))
            if a.accepted:
                errs.append(transform_error_m_rad(a.T, T))
        w2, s2 = plans[(k + 3) % len(plans)]
        P2, _, _ = make_pair(w2, s2, rng)
        unrelated += int(align(P2, Q, init, FLOWN).accepted)
    e = np.array(errs) if errs else np.full((1, 2), np.nan)
    return {
        **_time_refinement(plans, rng),
        "icp_align_ms_median": 1e3 * float(np.median(times_align)),
        "icp_success_rate": ours / max(posed, 1),
        "icp_p2p_success_rate": p2p / max(posed, 1),
        "icp_well_posed_share": posed / trials,
        "icp_false_accept_rate": false_acc / trials,
        "icp_unrelated_accept_rate": unrelated / trials,
        "icp_trans_err_m_median": float(np.median(e[:, 0])),
        "icp_rot_err_deg_median": float(np.rad2deg(np.median(e[:, 1]))),
    }


def _time_refinement(
    plans: list[tuple[FloatArray, FloatArray]], rng: np.random.Generator
) -> dict[str, float]:
    """The time of one ICP (refinement only, no hypothesis search) on 48 points each side."""
    best: tuple[FloatArray, FloatArray, FloatArray] | None = None
    for k in range(100):  # a pair with the full 48 points on both sides
        P, Q, T = make_pair(*plans[k % len(plans)], rng)
        if best is None or min(len(P), len(Q)) > min(len(best[0]), len(best[1])):
            best = (P, Q, T)
        if min(len(P), len(Q)) >= MAX_POINTS:
            break
    P, Q, T = best  # type: ignore[misc]
    init = T + np.array([0.1, -0.1, 0.05])
    times = []
    for _ in range(50):
        t0 = time.perf_counter()
        align(P, Q, init, REFINE)
        times.append(time.perf_counter() - t0)
    return {
        "icp_48pts_ms_median": 1e3 * float(np.median(times)),
        "icp_48pts_n_points": float(min(len(P), len(Q))),
    }


if __name__ == "__main__":
    print(run())

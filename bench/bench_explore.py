"""Timings of the exploration layer on a 100 × 100 map of 0.1 m cells.

The map is two 4 m × 4 m rooms joined by a 1 m door (SLAM values 0 / 255, unknown
outside), the coverage map random time steps; every figure is the median over repeated
calls [ms].
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from agent.coverage import footprint_mask
from agent.params import ExplorationParams
from agent.path import plan_path, steer_point
from agent.target import Vantage, candidate_mask, choose_target
from protocol.geometry import MapFrame

SIZE, CELL = 100, 0.1


def _two_rooms() -> np.ndarray:
    g = np.full((SIZE, SIZE), 127, dtype=np.uint8)
    g[29:71, 9:91] = 0
    g[30:70, 10:90] = 255
    g[30:70, 50] = 0
    g[45:55, 50] = 255  # the door
    return g


def _median_ms(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def run() -> dict[str, float]:
    p = ExplorationParams()
    g = _two_rooms()
    rng = np.random.default_rng(0)
    m = rng.integers(0, 120, size=(SIZE, SIZE)).astype(np.uint8)
    uav, cam = (-3.0, -1.0), (-2.5, -1.0)
    goal = (3.0, 1.5)  # in the other room
    frame = MapFrame(SIZE, CELL)
    at = Vantage(130, uav, cam, goal)
    straight = dataclasses.replace(p, geodesic=False)
    path = plan_path(g, CELL, uav, goal, p)
    return {
        "footprint_ms_median": _median_ms(lambda: footprint_mask(frame, (0.3, -0.2, 0.7), p), 500),
        "footprint_occluded_ms_median": _median_ms(
            lambda: footprint_mask(frame, (0.3, -0.2, 0.7), p, g), 300
        ),
        "candidate_mask_ms_median": _median_ms(lambda: candidate_mask(g, CELL, uav, p), 50),
        "choose_target_ms_median": _median_ms(lambda: choose_target(m, g, CELL, at, straight), 50),
        "choose_target_geodesic_ms_median": _median_ms(
            lambda: choose_target(m, g, CELL, at, p), 50
        ),
        "plan_path_ms_median": _median_ms(lambda: plan_path(g, CELL, uav, goal, p), 50),
        "plan_path_waypoints": float(len(path)) if path is not None else float("nan"),
        "steer_point_ms_median": _median_ms(lambda: steer_point(g, CELL, uav, goal, path, p), 100),
    }


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v:.3f}")

"""Benchmark: the SLAM's C kernels against their numpy references (``tests/reference_slam.py``).

Per call [µs], reference and kernel, on the inputs a short in-process mission gives them
(two_rooms, 3 agents, 40 s): the map update of one tick, one batch of candidate poses
scored, one whole random-walk match, one structure tensor and its eigen-decomposition. And the
slam-log replay of ``tests/data/exp2.dat`` through :func:`deploy.slam_log.slam_log` with the
reference and with the kernels: scans per second and candidate poses scored per second of
matching. All times are CPU times.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np

import agent.slam
import deploy.slam_log
from agent import slam_gating, slam_map, slam_match
from agent.slam_map import Rays
from deploy.local import fly_local
from deploy.slam_log import read_log, slam_log
from tests import reference_slam
from world.worldfile import load_world

EXP2 = Path(__file__).resolve().parents[1] / "tests" / "data" / "exp2.dat"


def _capture(n: int = 200) -> dict[str, list[tuple[Any, ...]]]:
    """Up to ``n`` inputs of each kernel from a 40 s two_rooms mission."""
    calls: dict[str, list[tuple[Any, ...]]] = {"update": [], "match": [], "structure": []}
    structure = slam_gating._structure

    def keep(name: str, args: tuple[Any, ...]) -> None:
        if len(calls[name]) < n:
            calls[name].append(tuple(np.copy(a) if isinstance(a, np.ndarray) else a for a in args))

    def update(grid: Any, cell_m: Any, pose: Any, hits: Any, params: Any, free: Any = None) -> None:
        keep("update", (grid, cell_m, pose, Rays(*map(np.copy, hits)), params,
                        None if free is None else Rays(*map(np.copy, free))))  # fmt: skip
        slam_map.update_map(grid, cell_m, pose, hits, params, free)

    def match(grid: Any, cell_m: Any, pts: Any, start: Any, rng: Any, config: Any) -> Any:
        keep("match", (grid, cell_m, pts, start, rng.bit_generator.state, config))
        return slam_match.match_scan(grid, cell_m, pts, start, rng, config)

    def struct(grid: Any, cell_m: Any, pts: Any) -> Any:
        keep("structure", (grid, cell_m, pts))
        return structure(grid, cell_m, pts)

    with (
        mock.patch.object(agent.slam, "update_map", update),
        mock.patch.object(agent.slam, "match_scan", match),
        mock.patch.object(slam_gating, "_structure", struct),
    ):
        fly_local(load_world("two_rooms"), 3, 0, 40.0)
    return calls


def _us_per_call(fn: Callable[[Any], object], inputs: list[Any], repeat: int = 5) -> float:
    """The least over ``repeat`` passes of the mean CPU time of ``fn`` over ``inputs`` [µs]
    (CPU time: the figure a shared machine disturbs least)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        for a in inputs:
            fn(a)
        best = min(best, (time.process_time() - t0) / len(inputs))
    return best * 1e6


def _pair(out: dict[str, float], name: str, ref: float, kernel: float) -> None:
    out[f"{name}_reference_us"] = ref
    out[f"{name}_kernel_us"] = kernel
    out[f"{name}_speedup"] = ref / kernel


def _update(impl: Any) -> Callable[[tuple[Any, ...]], object]:
    def call(a: tuple[Any, ...]) -> None:
        grid = a[0].copy()
        impl(grid, *a[1:])

    return call


def _match(impl: Any) -> Callable[[tuple[Any, ...]], object]:
    def call(a: tuple[Any, ...]) -> object:
        grid, cell_m, pts, start, state, config = a
        rng = np.random.default_rng()
        rng.bit_generator.state = state
        return impl(grid, cell_m, pts, start, rng, config)

    return call


def _scoring(calls: list[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
    """One batch of 51 candidate poses per captured match (a round's batch and the start)."""
    rng = np.random.default_rng(0)
    out = []
    for grid, cell_m, pts, start, _state, config in calls:
        sig = np.array([config.sigma_xy_m, config.sigma_xy_m, config.sigma_theta_rad])
        poses = np.asarray(start) + rng.standard_normal((config.batch + 1, 3)) * sig
        out.append((grid, cell_m, pts, config.interp, poses))
    return out


def _slam_log(reference: bool) -> tuple[float, float, int]:
    """``(scans per CPU s, candidate poses scored per CPU s of matching, scans)`` on
    exp2.dat."""
    t, odo, r = read_log(EXP2)
    spent = [0.0]
    match = reference_slam.match_scan if reference else slam_match.match_scan

    def timed(*args: Any) -> Any:
        t0 = time.process_time()
        out = match(*args)
        spent[0] += time.process_time() - t0
        return out

    update = reference_slam.update_map if reference else slam_map.update_map
    with (
        mock.patch.object(deploy.slam_log, "match_scan", timed),
        mock.patch.object(deploy.slam_log, "update_map", update),
    ):
        t0 = time.process_time()
        slam_log(t, odo, r)
        seconds = time.process_time() - t0
    c = deploy.slam_log.MATCH
    per_match = 1 + -(-(c.n_steps - 1) // c.batch) * c.batch
    return len(t) / seconds, (len(t) - 1) * per_match / spent[0], len(t)


def run() -> dict[str, float]:
    """Per-call µs of each kernel and its reference; slam-log scans/s and poses/s."""
    calls = _capture()
    out: dict[str, float] = {}
    _pair(
        out, "update_map",
        _us_per_call(_update(reference_slam.update_map), calls["update"]),
        _us_per_call(_update(slam_map.update_map), calls["update"]),
    )  # fmt: skip
    scoring = _scoring(calls["match"])
    _pair(
        out, "score_51_poses",
        _us_per_call(lambda a: reference_slam.Scorer(*a[:4])(a[4]), scoring),
        _us_per_call(lambda a: slam_match.Scorer(*a[:4])(a[4]), scoring),
    )  # fmt: skip
    _pair(
        out, "match_scan",
        _us_per_call(_match(reference_slam.match_scan), calls["match"], 3),
        _us_per_call(_match(slam_match.match_scan), calls["match"], 3),
    )  # fmt: skip
    _pair(
        out, "structure",
        _us_per_call(lambda a: reference_slam.structure(*a), calls["structure"]),
        _us_per_call(lambda a: slam_gating._structure(*a), calls["structure"]),
    )  # fmt: skip
    tensors = [J for a in calls["structure"] if (J := slam_gating._structure(*a)) is not None]
    _pair(
        out, "eigh_2x2",
        _us_per_call(np.linalg.eigh, tensors),
        _us_per_call(slam_gating._eigh, tensors),
    )  # fmt: skip
    if EXP2.is_file():
        for name, ref in (("reference", True), ("kernel", False)):
            scans, poses, _n = _slam_log(ref)
            out[f"slam_log_exp2_{name}_scans_per_s"] = scans
            out[f"slam_log_exp2_{name}_poses_scored_per_s"] = poses
    return out


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v:.3f}")

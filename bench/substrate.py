"""Substrate benchmarks: the world's tick time against the number of UAVs."""

from __future__ import annotations

import time

import numpy as np

from protocol.messages import RadioCounters, Telemetry, Truth, decode
from world.sim import Simulation
from world.worldfile import World, build_world


def _hall(n: int) -> World:
    """A 20 m × 20 m hall with ``n`` starts on a 1 m grid and a few interior walls."""
    walls = [[0, 0, 20, 0], [20, 0, 20, 20], [20, 20, 0, 20], [0, 20, 0, 0]]
    walls += [[5, 5, 5, 15], [15, 5, 15, 15], [8, 10, 12, 10]]
    starts = [[1.0 + (k % 8), 1.0 + (k // 8), 90.0] for k in range(n)]
    return build_world({"name": "bench_hall", "walls": walls, "starts": starts}, "bench_hall")


def world_tick_ms(n: int, ticks: int = 300) -> float:
    """Median wall time [ms] of one world tick (sense, command, step) with ``n`` UAVs."""
    sim = Simulation(_hall(n), n, seed=0)
    rng = np.random.default_rng(0)
    times = []
    for _ in range(ticks):
        t0 = time.perf_counter()
        sim.sense()
        for i in range(n):
            sim.command(i, 0.2, 0.0, float(rng.uniform(-0.5, 0.5)), (b"x" * 20,))
        sim.step()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1000.0)


def decode_us(n: int, reps: int = 2000) -> dict[str, float]:
    """Mean decode time [µs] of the monitor's per-tick messages with ``n`` UAVs:
    a `Truth` and one agent's `Telemetry` (two 100 × 100 maps, ``n - 1`` others and transforms)."""
    poses = tuple((1.0 * i, 2.0, 0.3) for i in range(n))
    truth = Truth(
        5, 0.5, poses, poses, (True,) * n, 0, 0, RadioCounters(*(1,) * 7), False, (100,) * n
    )
    rows = tuple((float(i), 1.0, 2.0, 0.3) for i in range(n - 1))
    tel = Telemetry(5, 0, (1.0, 2.0, 0.1), rows, bytes(10_000), bytes(10_000), 100, 0.1, 0, rows)
    out = {}
    for name, msg in (("truth", truth), ("telemetry", tel)):
        data = msg.encode()
        t0 = time.perf_counter()
        for _ in range(reps):
            decode(data)
        out[f"decode_{name}_us_{n}_uavs"] = round((time.perf_counter() - t0) / reps * 1e6, 1)
    return out


def run() -> dict[str, float]:
    out = {f"world_tick_ms_{n}_uavs": round(world_tick_ms(n), 4) for n in (1, 8, 32)}
    for n in (3, 64):
        out.update(decode_us(n))
    return out

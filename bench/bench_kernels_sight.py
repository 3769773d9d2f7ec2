"""The sight kernels (``agent/csrc/sight.c``) against their numpy reference
(``tests/reference_sight.py``) on the calls a mission makes.

The calls are captured from short in-process missions: the paper's (two_rooms, 3 UAVs) and a
64-UAV warehouse one, whose stamps of the others carry 64 footprints (``64_stamp_poses``).
Each figure is the mean time of one call [µs] over all captured calls, the best of a few
repeats; ``*_speedup`` is reference over kernel. ``mission_agent_cpu_*`` is the agents' CPU
time [s] over the paper mission's first minute with the kernels and with the reference in
their place (the same flight: the results are the same bit for bit).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

import agent.avoidance
import agent.coverage
import agent.path
import agent.target
import agent.traversable
from agent.onboard import AgentParams, Onboard
from deploy.local import fly_local
from tests import reference_sight as ref
from world.worldfile import load_world

Calls = list[tuple[Any, ...]]
#: the functions timed: the name a mission calls, where to patch it, its reference
TARGETS: dict[str, tuple[list[Any], Callable[..., Any]]] = {
    "stamp_poses": ([agent.coverage], ref.stamp_poses),
    "visible_from": ([agent.path], ref.visible_from),
    "within": ([agent.traversable, agent.target], ref.within),
    "map_obstacle": ([agent.avoidance], ref.nearest_occupied),
    "wall_ends_and_directions": ([agent.traversable], ref.wall_ends),
    "extend_wall_ends": ([agent.traversable], ref.extend_wall_ends),
}
KEEP = 300  # calls kept of each


@contextmanager
def _patched(functions: dict[str, Callable[..., Any]]) -> Iterator[None]:
    """``functions`` (by name) in place of the modules' own within the block."""
    before = [(m, name, getattr(m, name)) for name in functions for m in TARGETS[name][0]]
    try:
        for module, name, _ in before:
            setattr(module, name, functions[name])
        yield
    finally:
        for module, name, fn in before:
            setattr(module, name, fn)


def _capture(fly: Callable[[], object]) -> dict[str, Calls]:
    calls: dict[str, Calls] = {name: [] for name in TARGETS}

    def record(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapped(*args: Any) -> Any:
            if len(calls[name]) < KEEP:
                calls[name].append(
                    tuple(np.copy(a) if isinstance(a, np.ndarray) else a for a in args)
                )
            return fn(*args)

        return wrapped

    kernels = {name: getattr(TARGETS[name][0][0], name) for name in TARGETS}
    with _patched({name: record(name, fn) for name, fn in kernels.items()}):
        fly()
    return calls


def _us_per_call(fn: Callable[..., Any], calls: Calls, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for args in calls:
            fn(*args)
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best / max(len(calls), 1)


def _fly_64() -> None:
    w = load_world("warehouse")
    layout = tuple(tuple(float(v) for v in s) for s in w.starts[:64])
    params = AgentParams(map_size=min(w.map_cells_needed(64), 1024), layout=layout)
    fly_local(w, 64, 0, 3.0, agent_params=params)


def _agent_cpu_s(duration_s: float) -> float:
    spent = [0.0]
    tick = Onboard.tick

    def timed(self: Onboard, frame: Any) -> Any:
        t0 = time.process_time()
        try:
            return tick(self, frame)
        finally:
            spent[0] += time.process_time() - t0

    Onboard.tick = timed  # type: ignore[method-assign]
    try:
        fly_local(load_world("two_rooms"), 3, 0, duration_s)
    finally:
        Onboard.tick = tick  # type: ignore[method-assign]
    return spent[0]


def run() -> dict[str, float]:
    out: dict[str, float] = {}
    paper = _capture(lambda: fly_local(load_world("two_rooms"), 3, 0, 40.0))
    many = _capture(_fly_64)
    others = [c for c in many["stamp_poses"] if len(c[1]) > 1]  # own and 63 others' footprints
    for label, calls in (("", paper), ("64_", {"stamp_poses": others})):
        for name, found in calls.items():
            kernel = getattr(TARGETS[name][0][0], name)
            k_us, r_us = _us_per_call(kernel, found), _us_per_call(TARGETS[name][1], found)
            out[f"{label}{name}_kernel_us"] = round(k_us, 2)
            out[f"{label}{name}_reference_us"] = round(r_us, 2)
            out[f"{label}{name}_speedup"] = round(r_us / k_us, 1)
    out["mission_agent_cpu_kernel_s"] = round(_agent_cpu_s(60.0), 2)
    with _patched({name: TARGETS[name][1] for name in TARGETS}):
        out["mission_agent_cpu_reference_s"] = round(_agent_cpu_s(60.0), 2)
    return out


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key}: {value}")

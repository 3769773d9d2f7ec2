"""Cost of the monitor's Rerun logging (deploy.recording.Recorder) on a synthetic mission."""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import numpy as np


def _mission(n_agents: int, ticks: int, out: Path) -> dict[str, float]:
    from deploy.recording import Recorder
    from deploy.recording_scene import Scene

    rng = np.random.default_rng(0)
    walls = np.array([[0, 0, 10, 0], [10, 0, 10, 6], [10, 6, 0, 6], [0, 6, 0, 0]], float)
    starts = np.stack([np.ones(n_agents), 1.0 + 0.4 * np.arange(n_agents), np.zeros(n_agents)], 1)
    slam = rng.integers(0, 256, (100, 100), dtype=np.uint8)
    cov = rng.integers(0, 256, (100, 100), dtype=np.uint8)
    alive = np.ones(n_agents, dtype=bool)
    t_truth = t_pose = t_maps = 0.0
    n_maps = 0
    t0 = time.perf_counter()
    with Recorder(out, Scene("bench", walls, starts, n_agents)) as rec:
        t_open = time.perf_counter() - t0
        for k in range(ticks):
            t = 0.1 * k
            poses = starts + np.array([0.01 * k, 0.005 * k, 0.02 * k])
            a = time.perf_counter()
            rec.log_truth(k, t, poses, alive)
            b = time.perf_counter()
            for i in range(n_agents):
                others = {j: poses[j] - starts[i] for j in range(n_agents) if j != i}
                rec.log_agent_pose(k, t, i, poses[i] - starts[i], others)
            c = time.perf_counter()
            if k % 10 == 0:
                for i in range(n_agents):
                    rec.log_agent_maps(k, t, i, (slam, cov))
                    n_maps += 1
                rec.log_scalars(k, t, {"coverage": k / ticks, "radio/packets_sent": 3.0 * k})
            t_truth += b - a
            t_pose += c - b
            t_maps += time.perf_counter() - c
        c0 = time.perf_counter()
    t_close = time.perf_counter() - c0
    return {
        "open_s": t_open,
        "log_truth_us_per_tick": 1e6 * t_truth / ticks,
        "log_agent_pose_us_per_call": 1e6 * t_pose / (ticks * n_agents),
        "log_agent_maps_us_per_call": 1e6 * t_maps / max(n_maps, 1),
        "total_us_per_tick": 1e6 * (t_truth + t_pose + t_maps) / ticks,
        "close_s": t_close,
        "rrd_mb": out.stat().st_size / 1e6,
    }


def run() -> dict[str, float]:
    """Per-call costs for 3 and 10 agents over 1800 ticks (180 s at 10 Hz).

    ``log_truth_us_per_tick`` includes the amortised batch flush (which also sends the
    buffered agent poses); maps are random (worst case for the file size).
    """
    t0 = time.perf_counter()
    import rerun  # noqa: F401

    out: dict[str, float] = {"import_rerun_s": time.perf_counter() - t0}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (3, 10):
            r = _mission(n, 1800, Path(tmp) / f"bench_{n}.rrd")
            out.update({f"n{n}_{k}": v for k, v in r.items()})
    return {k: (round(v, 3) if math.isfinite(v) else v) for k, v in out.items()}


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:40s} {value}")

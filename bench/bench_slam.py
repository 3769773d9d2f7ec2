"""Benchmark: four-beam SLAM tick cost and accuracy, slam-log speed on exp2.dat."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from agent.slam import FourBeamSlam
from deploy.slam_log import read_log, slam_log

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"


def run() -> dict[str, float]:
    """Measured figures: per-tick median/p95 [ms], ATE [m] on the two-room simulation, scans/s."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_slam import ate, simulate

    out: dict[str, float] = {}
    ticks, errs, odom_errs = [], [], []
    for seed in (0, 1, 2):
        truth, odom, ranges = simulate(seed)
        slam = FourBeamSlam(seed=seed)
        est = np.zeros_like(truth)
        for i in range(len(truth)):
            t0 = time.perf_counter()
            est[i] = slam.step(ranges[i], tuple(odom[i]))
            ticks.append(time.perf_counter() - t0)
        est[:, :2] -= slam.offset  # the map frame is the start frame shifted by it
        errs.append(ate(est, truth))
        odom_errs.append(ate(odom, truth))
        out["slam_state_bytes"] = float(slam.state_bytes())
    out["slam_tick_ms_median"] = float(np.median(ticks) * 1e3)
    out["slam_tick_ms_p95"] = float(np.percentile(ticks, 95) * 1e3)
    out["slam_sim_ate_rmse_m_median"] = float(np.median(errs))
    out["slam_sim_odometry_ate_rmse_m_median"] = float(np.median(odom_errs))
    exp2 = DATA / "exp2.dat"
    if exp2.is_file():
        t, odo, r = read_log(exp2)
        _poses, _grid, seconds = slam_log(t, odo, r)
        out["slam_log_exp2_scans_per_s"] = len(t) / seconds
    return out


if __name__ == "__main__":
    print(run())

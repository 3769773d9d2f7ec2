"""The whole onboard pipeline on the paper's two rooms, in one process (deploy.local).

One 180 s mission of three agents, scored like the monitor scores a real run: tinySLAM
beats the flow deck, every agent places every other by ICP, the camera covers both rooms,
the UAVs keep apart and off the walls, and the state fits a Crazyflie.
"""

from __future__ import annotations

import numpy as np
import pytest

from deploy.local import LocalRun, fly_local
from world.worldfile import load_world


@pytest.fixture(scope="module")
def mission() -> LocalRun:
    return fly_local(load_world("two_rooms"), 3, seed=0, duration_s=180.0)


def test_that_slam_beats_the_flow_deck_by_a_wide_factor(mission: LocalRun) -> None:
    per = mission.summary["per_agent"]
    slam = np.array([a["ate_rmse_m"] for a in per])
    odo = np.array([a["odometry_ate_rmse_m"] for a in per])
    assert np.median(slam) < 0.06
    assert np.median(slam) < 0.5 * np.median(odo)
    assert slam.max() < 0.12


def test_that_every_agent_places_every_other_by_icp(mission: LocalRun) -> None:
    pairs = mission.summary["icp"]["pairs"]
    assert {(p["i"], p["j"]) for p in pairs} == {
        (i, j) for i in range(3) for j in range(3) if i != j
    }
    assert max(p["trans_err_m"] for p in pairs) < 0.15
    assert max(p["rot_err_deg"] for p in pairs) < 3.0


def test_that_the_cameras_cover_both_rooms(mission: LocalRun) -> None:
    cov = mission.scorer.coverage
    free = mission.scorer.world.free
    centres = free.centres()
    seen = cov.seen[free.mask]
    left = centres[:, 0] < 3.6
    assert seen[left].mean() > 0.8
    assert seen[~left].mean() > 0.5
    assert mission.summary["coverage"]["final"] > 0.75


def test_that_the_uavs_keep_off_walls_and_apart(mission: LocalRun) -> None:
    safety = mission.summary["safety"]
    assert safety["wall_contacts"] == 0
    assert safety["uav_contacts"] == 0
    assert safety["uav_min_distance_m"] > 0.2


def test_that_maps_draw_true_walls(mission: LocalRun) -> None:
    for a in mission.summary["per_agent"]:
        assert a["map_precision"] > 0.85
        assert a["map_wall_coverage"] > 0.5


def test_that_the_state_fits_a_crazyflie_and_the_radio_budget(mission: LocalRun) -> None:
    for a in mission.summary["per_agent"]:
        assert 10_000 < a["state_bytes"] <= 29 * 1024
        assert a["radio_packets_received"] > 0
    assert mission.summary["radio"]["max_bytes_per_s_per_agent"] <= 1500
    assert mission.summary["radio"]["oversize_dropped"] == 0

"""The seed-sweep tool's arithmetic: seed lists, overrides and the summary of missions."""

from __future__ import annotations

from typing import Any

import pytest

from bench.sweep import _overrides, _seeds, other_plans, summarise


def test_that_seed_lists_expand_ranges_and_singles() -> None:
    assert _seeds("0-3,7,9-10") == [0, 1, 2, 3, 7, 9, 10]


def test_that_overrides_parse_numbers_and_reject_a_missing_value() -> None:
    assert _overrides(["min_points=24", "yaw_mode=sweep", "hole=0.5"]) == {
        "min_points": 24,
        "yaw_mode": "sweep",
        "hole": 0.5,
    }
    with pytest.raises(SystemExit, match="min_points"):
        _overrides(["min_points"])


def _run(seed: int, coverage: float, walls: int, ates: list[float | None]) -> dict[str, Any]:
    return {
        "world": "two_rooms",
        "seed": seed,
        "cpu_s": 10.0,
        "coverage": coverage,
        "t90_s": 120.0,
        "wall_contacts": walls,
        "uav_contacts": 0,
        "uav_min_distance_m": 0.4 - 0.01 * seed,
        "ate_m": ates,
        "odometry_ate_m": [0.3, 0.2, None],
        "icp_trans_err_m_median": 0.02,
    }


def test_that_the_summary_counts_contacts_and_finds_the_worst_seed_and_agent() -> None:
    runs = [
        _run(0, 0.99, 0, [0.02, 0.03, 0.04]),
        _run(1, 0.93, 2, [0.05, 0.12, None]),
        _run(2, 0.98, 0, [0.01, 0.02, 0.03]),
    ]
    s = summarise(runs)
    assert s["missions"] == 3
    assert s["wall_contacts"] == 2
    assert s["contact_seeds"] == [("two_rooms", 1)]
    assert s["coverage_worst"].startswith("0.9300 (two_rooms seed 1)")
    assert s["below_95_percent"] == 1
    assert s["agents_above_10cm"] == "1 of 8"
    assert s["ate_worst_m"] == pytest.approx(0.12)
    assert s["ate_median_of_runs_m"] == pytest.approx(0.03)  # run medians 0.03, 0.085, 0.02
    assert s["uav_min_distance_m"] == pytest.approx(0.38)
    assert s["odometry_below_25cm"] == "3 of 6"
    assert s["t90_s_median"] == 120.0


def test_that_a_summary_of_missions_that_never_reached_90_percent_has_no_t90() -> None:
    run = {**_run(0, 0.7, 0, [0.02, 0.03, 0.04]), "t90_s": None}
    s = summarise([run])
    assert s["t90_s_median"] is None
    assert s["t90_not_reached"] == 1


def test_that_the_other_plans_are_office_and_three_houseexpo_plans_in_the_repository() -> None:
    from world.worldfile import load_world

    plans = other_plans()
    assert plans[0] == "office" and len(plans) == 4
    for plan in plans:
        world = load_world(plan)
        assert len(world.starts) >= 4  # the preset flies four UAVs

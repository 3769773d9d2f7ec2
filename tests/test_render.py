"""bench.render: the benchmark tables come from results.json, figure for figure."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from agent.params import params_table_markdown
from bench.render import (
    DASH,
    PARAMS_BEGIN,
    PARAMS_END,
    RESULTS_BEGIN,
    RESULTS_END,
    main,
    replace_between,
)


def _run(seed: int, coverage: float, ate: float, speed: float) -> dict[str, Any]:
    return {
        "seed": seed,
        "realtime_factor": speed,
        "wall_phases": {"startup_s": 0.61, "mission_s": 11.0, "shutdown_s": 0.72},
        "coverage": coverage,
        "t90_s": 120.0 + seed,
        "ate_rmse_m_max": ate + 0.004,
        "ate_rmse_m_median": ate,
        "odometry_ate_rmse_m_median": 0.21,
        "icp_trans_err_m_median": 0.033,
        "wall_contacts": seed,
        "uav_contacts": 0,
        "uav_min_distance_m": 0.38 - 0.01 * seed,
        "max_bytes_per_s_per_agent": 320.0,
    }


def _results() -> dict[str, Any]:
    """A small results.json: two paper missions, one other plan, some per-step figures, two
    swarm sizes, a part of the faults; no ICP, parallel or recording figures at all."""
    return {
        "machine": {
            "cpu": "Test CPU 9000",
            "arch": "x86_64",
            "cpus": 2,
            "os": "Debian GNU/Linux 12 (bookworm)",
            "python": "3.11.7",
        },
        "when": "2030-01-02T03:04:05",
        "mission_two_rooms_3_agents_180s": {
            "runs": [_run(0, 0.9891, 0.0173, 16.24), _run(1, 0.9902, 0.0211, 17.4)]
        },
        "mission_houseexpo_4debe413_4_agents_240s": {"runs": [_run(0, 0.838, 0.071, 6.5)]},
        "mission_office_4_agents_240s": {"runs": [{"seed": 0, "error": "it crashed"}]},
        "bench_slam": {"slam_tick_ms_median": 0.25, "slam_log_exp2_scans_per_s": 286.4},
        "bench_faults": {"loss30_coverage": 0.9892, "loss0_coverage": 0.9895},
        "scale": {
            "warehouse_30s": [
                {"agents": 3, "realtime_factor": 9.71, "agent_rss_mb_max": 47.2},
                {"agents": 64, "realtime_factor": 0.696, "agent_rss_mb_max": float("nan")},
            ],
            "depot_100_30s": {
                "agents": 100,
                "realtime_factor": 0.9,
                "agent_rss_mb_max": 51.7,
                "wall_contacts": 0,
                "uav_contacts": 2,
            },
        },
    }


@pytest.fixture
def rendered(tmp_path: Path) -> tuple[str, str]:
    results = tmp_path / "results.json"
    results.write_text(json.dumps(_results()))
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n{RESULTS_BEGIN}\nold results\n{RESULTS_END}\nafter\n")
    params = tmp_path / "design.md"
    params.write_text(f"# y\n\nbetween\n{PARAMS_BEGIN}\nold parameters\n{PARAMS_END}\nafter\n")
    docs = tmp_path / "benchmarks.md"
    args = ["--results", str(results), "--docs", str(docs), "--readme", str(readme)]
    assert main([*args, "--params", str(params)]) == 0
    return docs.read_text(), readme.read_text() + params.read_text()


def test_that_the_benchmark_tables_hold_the_figures_of_results_json(
    rendered: tuple[str, str],
) -> None:
    docs, _ = rendered
    machine = "Test CPU 9000 (x86_64), 2 cores, Debian GNU/Linux 12 (bookworm), Python 3.11.7"
    assert f"{machine}, on 2030-01-02T03:04:05" in docs
    # the paper mission over its two seeds: ranges, totals, extremes
    assert "| the paper's: 3 UAVs, `two_rooms`, 180 s | 0–1 | 98.9–99.0 % | 120–121 s |" in docs
    assert "| 1.7–2.1 cm | 2.5 cm | 21 cm | 3.3 cm | 1 / 0 | 0.37 m | 16.2–17.4× |" in docs
    # seed by seed
    assert (
        "| 1 | 99.0 % | 121 s | 2.1 / 2.5 cm | 21 cm | 3.3 cm | 1 / 0 | 0.37 m | 320 B/s |" in docs
    )
    assert "0.61 s / 11.00 s / 0.72 s | 16.2× |" in docs
    # the other plans by name; a failed mission says so
    assert "| `houseexpo_4debe413`, 4 UAVs, 240 s | 0 | 83.8 % |" in docs
    assert "| `office`, 4 UAVs, 240 s | 0 (1 failed) | — |" in docs
    assert "| SLAM tick, four beams: median | 0.25 ms |" in docs
    assert "| tinySLAM on `exp2.dat` | 286 scans/s |" in docs
    assert "| UAVs | 3 | 64 | 100 on `depot` |" in docs
    assert "| real-time factor | 9.71× | 0.70× | 0.90× |" in docs
    assert "| UAV contacts | — | — | 2 |" in docs
    assert "coverage 98.9 % (99.0 % without)" in docs


def test_that_a_figure_results_json_lacks_shows_as_a_dash(rendered: tuple[str, str]) -> None:
    docs, readme = rendered
    assert "| a full alignment | — |" in docs  # no bench_icp at all
    assert "## Bitcraze's cflib examples\n\nEach against" in docs and "\nNot run.\n" in docs
    assert "| in one process | — |" in docs  # no parallel
    assert "| agent memory, max RSS | 47 MB | — |" in docs  # NaN
    assert "the kill seen in — s" not in docs and "the kill seen in —, the freeze in —" in docs
    # the flow-drift and thick-wall missions were not run
    assert f"| the same, walls 10 cm thick | {DASH} | {DASH} |" in docs
    assert "| walls 10 cm thick | coverage —; SLAM ATE —, worst agent —" in readme


def test_that_the_readme_tables_are_replaced_between_their_markers(
    rendered: tuple[str, str],
) -> None:
    _, readme = rendered
    assert "old results" not in readme and "old parameters" not in readme
    assert readme.startswith("# x\n\nbefore\n" + RESULTS_BEGIN + "\n| mission | measured |")
    assert "\n" + RESULTS_END + "\nafter\n# y\n\nbetween\n" + PARAMS_BEGIN + "\n" in readme
    assert params_table_markdown() + PARAMS_END + "\nafter\n" in readme
    assert "the paper's, seeds 0–1" in readme
    assert "SLAM ATE 1.7–2.1 cm, worst agent 2.5 cm" in readme
    assert "coverage `office` —, `4debe413` 83.8 %; contacts 0 / 0" in readme
    assert "real-time factor 9.71× / 0.70×" in readme
    assert (
        "| 100 UAVs, `depot`, 30 s | real-time factor 0.90×; contacts 0 / 2; agent RSS 52 MB |"
        in readme
    )
    assert "On Test CPU 9000 (x86_64), 2 cores" in readme


def test_that_rendering_twice_gives_the_same_readme(tmp_path: Path) -> None:
    body = "| a | b |"
    once = replace_between(
        f"x\n{RESULTS_BEGIN}\nold\n{RESULTS_END}\ny\n", RESULTS_BEGIN, RESULTS_END, body
    )
    assert replace_between(once, RESULTS_BEGIN, RESULTS_END, body) == once
    assert once == f"x\n{RESULTS_BEGIN}\n{body}\n{RESULTS_END}\ny\n"


def test_that_a_readme_without_the_markers_is_refused(tmp_path: Path) -> None:
    results = tmp_path / "results.json"
    results.write_text("{}")
    readme = tmp_path / "README.md"
    readme.write_text("# no markers\n")
    args = ["--results", str(results), "--docs", str(tmp_path / "b.md"), "--readme", str(readme)]
    assert main(args) == 2
    assert readme.read_text() == "# no markers\n"


def test_that_the_kernel_tables_show_each_kernel_against_its_reference() -> None:
    from bench.render_kernels import kernels_section

    part = {"update_map_reference_us": 150.0, "update_map_kernel_us": 7.5, "other": 1}
    shown = "\n".join(kernels_section({"bench_kernels_slam": part}))
    assert "| `update_map` | 150.0 µs | 7.5 µs | 20.0× |" in shown
    assert "Not measured" in "\n".join(kernels_section({}))


def test_that_the_exploration_sweeps_show_their_figures_and_dashes_without_them() -> None:
    from bench.render_explore import explore_readme_rows, explore_section
    from bench.sweep import summarise

    def mission(world: str, coverage: float, unseen: int, uav: int) -> dict[str, Any]:
        return {
            "world": world, "seed": 0, "cpu_s": 1.0, "coverage": coverage, "t50_s": 60.0,
            "t90_s": 200.0 if coverage >= 0.9 else None, "unseen_regions": unseen,
            "unseen_m2": 2.0 * unseen, "wall_contacts": 0, "uav_contacts": uav,
            "uav_min_distance_m": 0.31, "ate_m": [0.04, 0.12], "odometry_ate_m": [0.2, 0.3],
            "icp_trans_err_m_median": 0.02,
        }  # fmt: skip

    runs = [mission("office_0", 0.97, 0, 0), mission("office_1", 0.80, 2, 1)]
    results = {"explore_sweep": {"office_plan_seeds": "0-29", "offices": summarise(runs)}}
    section = "\n".join(explore_section(results))
    assert "plan\nseeds 0-29." in section
    assert "coverage 88.5 % mean, worst 80.0 % (office_1 seed 0), 1 of 2 below 85 %" in section
    assert "ended with unseen regions 1; t50 60 s, t90 200 s (1 never)" in section
    assert "contacts 0 / 1, closest pair 31.0 cm; SLAM ATE median 8.0 cm, worst 12.0 cm" in section
    assert "| the ten HouseExpo plans, 4 UAVs, 600 s, seeds 0-2 | — |" in section
    rows = explore_readme_rows(results)
    assert rows[0][1].endswith("unseen regions left in 1 of 2; contacts 0 / 1")
    assert rows[1][1] == DASH
    assert all(row[1] == DASH for row in explore_readme_rows({}))

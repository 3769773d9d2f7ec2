"""report.png (figures 3 and 4) and the terminal output."""

from __future__ import annotations

import io
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from deploy.report import (
    DPI,
    AgentPanel,
    ReportData,
    figure_size_in,
    walls_in_map_frame,
    write_report,
)
from deploy.terminal import ALERT, Progress, summary_table, timing_warnings

WALLS = np.array([[0, 0, 8, 0], [8, 0, 8, 5], [8, 5, 0, 5], [0, 5, 0, 0], [4, 0, 4, 3]], float)
STARTS = np.array([[1.0, 1.0, 0.0], [1.0, 2.0, math.pi / 2], [1.0, 3.0, math.pi]])


def report_size_px(n_agents: int) -> tuple[int, int]:
    """(width, height) in pixels of the report for ``n_agents`` agents."""
    width, height = figure_size_in(n_agents)
    return round(width * DPI), round(height * DPI)


def _agents(with_maps: bool) -> list[AgentPanel]:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 60.0, 61)
    agents: list[AgentPanel] = []
    for i, s in enumerate(STARTS):
        path_map = np.stack([0.05 * t, 0.02 * t * (i - 1), 0 * t], axis=1)
        slam = np.full((100, 100), 127, np.uint8)
        slam[40:60, 40:60] = 255
        slam[40, 40:60] = 0
        cov = rng.integers(0, 256, (100, 100), dtype=np.uint8)
        c, sn = math.cos(s[2]), math.sin(s[2])
        path_true = np.stack(
            [s[0] + c * path_map[:, 0] - sn * path_map[:, 1],
             s[1] + sn * path_map[:, 0] + c * path_map[:, 1], s[2] + path_map[:, 2]], axis=1
        )  # fmt: skip
        agents.append(
            AgentPanel(
                id=i,
                slam_map=slam if with_maps else None,
                coverage_map=cov if with_maps else None,
                path_map=path_map,
                path_true=path_true,
            )
        )
    return agents


@pytest.mark.parametrize("with_maps", [True, False])
def test_that_report_has_the_expected_size_and_is_not_blank(
    tmp_path: Path, with_maps: bool
) -> None:
    import matplotlib.image as mpimg

    out = tmp_path / "run" / "report.png"

    data = ReportData(
        world_name="box",
        seed=4,
        walls=WALLS,
        map_origins=STARTS,
        agents=_agents(with_maps),
        coverage_truth=[[0.0, 0.0], [60.0, 0.6]],
        metrics={"coverage": 0.6, "t90_s": None, "ate_rmse_m": 0.123},
    )
    write_report(out, data)

    img = mpimg.imread(out)
    assert (img.shape[1], img.shape[0]) == report_size_px(len(STARTS))
    rgb = img[..., :3]
    assert rgb.std() > 0.05  # not a flat picture
    dark = (rgb.max(axis=2) < 0.2).mean()
    assert 0.002 < dark < 0.6  # some ink, not all ink


def test_that_walls_in_map_frame_put_the_start_at_the_origin_facing_x() -> None:
    start = np.array([2.0, 1.0, math.pi / 2])
    wall = np.array([[2.0, 1.0, 2.0, 3.0]])  # from the start, 2 m along its heading

    assert walls_in_map_frame(wall, start)[0] == pytest.approx([0.0, 0.0, 2.0, 0.0], abs=1e-12)


def test_that_progress_draws_only_on_a_tty_unless_forced() -> None:
    quiet, loud = io.StringIO(), io.StringIO()
    clock = iter(np.arange(0.0, 100.0, 1.0)).__next__

    p = Progress(180.0, stream=quiet)
    p.update(10.0, 0.1)
    p.close(180.0, 0.5)
    f = Progress(180.0, stream=loud, force=True, min_interval_s=0.5, clock=lambda: float(clock()))
    f.update(90.0, 0.5)  # t = 1 s: draws, 90 s sim in 1 s wall
    f.close()

    assert quiet.getvalue() == ""
    assert loud.getvalue() == "\r" + f.line(90.0, 0.5, 90.0) + "\n"
    assert "[##############..............]" in f.line(90.0, 0.5, 90.0)


def test_that_progress_is_throttled() -> None:
    out = io.StringIO()
    now = [0.0]
    p = Progress(10.0, stream=out, force=True, min_interval_s=1.0, clock=lambda: now[0])

    for k in range(50):  # 5 s of wall time in 0.1 s steps
        now[0] = 0.1 * (k + 1)
        p.update(0.1 * k, None)

    assert p.draws == 5


def test_that_summary_table_tolerates_nulls_and_lists_every_agent() -> None:
    summary = {
        "world": "two_rooms",
        "agents": 2,
        "seed": 0,
        "sim_seconds": 180.0,
        "wall_seconds": 6.0,
        "realtime_factor": 30.0,
        "coverage": {"final": 0.8, "t50_s": 50.0, "t90_s": None, "series": []},
        "per_agent": [
            {"id": 0, "alive_at_end": True, "ate_rmse_m": None, "state_bytes": 21000},
            {"id": 1, "alive_at_end": False, "ate_rmse_m": 0.25},
        ],
        "icp": {"pairs": [], "trans_err_m_median": None, "rot_err_deg_median": None},
        "radio": {"packets_sent": 10},
        "safety": {"uav_min_distance_m": None},
    }

    text = summary_table(summary)

    assert "two_rooms" in text and "80.0 %" in text and "t90 –" in text
    rows = text.splitlines()[-2:]
    assert rows[0].split()[:2] == ["0", "yes"] and rows[1].split()[:2] == ["1", "no"]
    assert "0.250" in rows[1]
    assert summary_table({}).count("–") > 5


def test_that_a_large_swarms_report_draws_the_first_agents_maps_only(tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    from deploy.report import MAX_AGENT_PANELS

    base = _agents(True)
    agents = [replace(base[i % len(base)], id=i) for i in range(20)]
    starts = np.array([STARTS[i % len(STARTS)] for i in range(20)])
    out = tmp_path / "report.png"
    write_report(out, ReportData("box", 0, WALLS, starts, agents))
    img = mpimg.imread(out)
    assert (img.shape[1], img.shape[0]) == report_size_px(MAX_AGENT_PANELS)
    assert report_size_px(20) == report_size_px(MAX_AGENT_PANELS) != report_size_px(3)


def test_that_contacts_stand_out_in_the_results_table() -> None:
    calm = {"safety": {"wall_contacts": 0, "uav_contacts": 0}}
    hit = {"safety": {"wall_contacts": 2, "uav_contacts": 0}}

    assert "CONTACT" not in summary_table(calm) and ALERT not in summary_table(calm, color=True)
    assert "wall contacts 2" in summary_table(hit) and "<- CONTACT" in summary_table(hit)
    assert f"{ALERT}safety wall contacts 2" in summary_table(hit, color=True)


def test_that_a_real_time_run_with_missed_setpoints_says_it_does_not_reproduce() -> None:
    agents = [{"missed_setpoints": 13}, {"missed_setpoints": 0}]
    real_time = {"options": {"speed": 4.0, "viewer": True}, "per_agent": agents}
    lockstep = {"options": {"speed": 0.0}, "per_agent": agents}
    clean = {"options": {"speed": 4.0}, "per_agent": [{"missed_setpoints": 0}]}

    (warning,) = timing_warnings(real_time)
    assert "13 setpoints missed at --speed 4" in warning
    assert "only lockstep runs (--speed 0) reproduce exactly" in warning
    assert "live viewer" in warning
    assert timing_warnings(lockstep) == [] and timing_warnings(clean) == []
    interrupted = {"interrupted": True, "sim_seconds": 42.0, "options": {"duration_s": 180.0}}
    assert timing_warnings(interrupted) == [
        "the mission was interrupted at 42.0 s of 180 s: the figures cover the ticks flown"
    ]


def test_that_the_end_of_a_run_prints_the_table_unless_told_not_to(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from deploy.cli import _results

    (tmp_path / "summary.json").write_text('{"world": "box", "coverage": {"final": 0.5}}')
    _results(tmp_path, table=True)
    with_table = capsys.readouterr().err
    _results(tmp_path, table=False)
    without = capsys.readouterr().err

    assert "coverage final 50.0 %" in with_table and "wrote" in with_table
    assert "coverage final" not in without and "wrote" in without


def test_that_the_report_is_also_a_vector_drawing_with_readable_labels(tmp_path: Path) -> None:
    data = ReportData(
        world_name="box",
        seed=4,
        walls=WALLS,
        map_origins=STARTS,
        agents=_agents(True),
        coverage_truth=[[0.0, 0.0], [30.0, 0.55], [60.0, 0.92]],
        metrics={"coverage": "92.0 %", "t90": "60 s"},
        t50_s=30.0,
        t90_s=60.0,
    )
    write_report(tmp_path / "report.png", data)
    svg = (tmp_path / "report.svg").read_text()

    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    for text in ("box · 3 UAVs · 60 s · seed 4", "coverage 92.0 % · t90 60 s", "t50 = 30 s",
                 "t90 = 60 s", "x [m]", "last seen at [s]", "start", "end"):  # fmt: skip
        assert f"<!-- {text}" in svg or text in svg, text


def test_that_a_map_panel_is_cropped_to_the_building_and_the_path() -> None:
    from deploy.report import CROP_MARGIN_M, _crop

    walls = walls_in_map_frame(WALLS, STARTS[0])  # the 8 x 5 m box seen from start 0
    path = np.array([[0.5, 0.5, 0.0], [9.0, 0.5, 0.0]])  # leaves it through a wall, east
    x0, x1, y0, y1 = _crop(walls, path, half=5.0)

    assert (x0, y0) == pytest.approx((-1.0 - CROP_MARGIN_M, -1.0 - CROP_MARGIN_M))
    assert x1 == 5.0  # the path goes beyond the map: the map's edge
    assert y1 == pytest.approx(4.0 + CROP_MARGIN_M)
    assert _crop(walls[:0], path[:0], half=5.0) == (-5.0, 5.0, -5.0, 5.0)

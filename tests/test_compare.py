"""bench.compare flies every onboard on the same missions; bench.render_compare turns its
figures into docs/benchmarks.md's section and the README's row."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from bench.compare import Case, fly_all, plot, rows
from bench.render import benchmarks_md, readme_table
from bench.render_compare import compare_section


def _row(onboard: str, coverage: float, t90: float | None, reached: int) -> dict[str, Any]:
    return {
        "case": "two_rooms, 3 UAVs, 180 s",
        "onboard": onboard,
        "seeds": 3,
        "coverage": coverage,
        "t50_s": 50.0,
        "t90_s": t90,
        "reached_t90": reached,
        "distance_m_per_uav": 23.4,
        "wall_contacts": 1,
        "uav_contacts": 2,
        "radio_bytes_per_s_per_uav": 301.2,
        "slam_ate_m_median": 0.0183 if onboard != "random_walk" else None,
    }


RESULTS = {
    "compare": {
        "rows": [
            _row("paper", 0.9893, 121.0, 3),
            _row("frontier", 0.9600, 115.0, 3),
            _row("random_walk", 0.7801, 150.0, 1),
        ],
        "plot": "docs/compare.png",
    }
}


def test_that_the_section_holds_a_row_per_onboard_and_names_the_winners() -> None:
    text = "\n".join(compare_section(RESULTS))
    assert "| two_rooms, 3 UAVs, 180 s | `paper` | 3 | 98.9 % | 50 s | 121 s | 23.4 m |" in text
    assert "| 1 / 2 | 301 B/s | 1.8 cm |" in text
    assert "| `random_walk` | 3 | 78.0 % | 50 s | 150 s (1 of 3) |" in text
    assert "| 301 B/s | — |" in text  # no SLAM map: no SLAM ATE
    assert "highest coverage `paper`; first to 90 % `frontier`" in text
    assert "![Coverage against time](compare.png)" in text


def test_that_the_documents_carry_the_comparison_or_dashes() -> None:
    assert "## Onboards compared" in benchmarks_md(RESULTS)
    assert "`paper` 98.9 %, `frontier` 96.0 %, `random_walk` 78.0 %" in readme_table(RESULTS)
    assert "| onboards, the paper's world | — |" in readme_table({})
    assert "| — | — | — |" in "\n".join(compare_section({}))


def test_that_every_onboard_flies_the_same_missions_and_the_plot_is_drawn(
    tmp_path: Path,
) -> None:
    case = Case("two_rooms", 2, 6.0, (0, 1))
    runs = fly_all(("paper", "random_walk"), (case,), jobs=1)
    assert [(r["onboard"], r["seed"]) for r in runs] == [
        ("paper", 0),
        ("random_walk", 0),
        ("paper", 1),
        ("random_walk", 1),
    ]
    by = {(r["onboard"], r["seed"]): r for r in runs}
    assert by[("paper", 0)]["slam_ate_m_median"] is not None
    assert by[("random_walk", 0)]["slam_ate_m_median"] is None
    assert by[("random_walk", 0)]["radio_bytes_per_s_per_uav"] == 0.0
    assert by[("paper", 0)]["radio_bytes_per_s_per_uav"] > 50.0
    assert [t for t, _ in by[("paper", 1)]["series"]] == pytest.approx([0.0, 5.0])
    table = rows(runs)
    assert [(r["onboard"], r["seeds"]) for r in table] == [("paper", 2), ("random_walk", 2)]
    mean = (by[("paper", 0)]["coverage"] + by[("paper", 1)]["coverage"]) / 2
    assert table[0]["coverage"] == pytest.approx(mean, abs=1e-4)
    plot(runs, tmp_path / "compare.png")
    assert (tmp_path / "compare.png").stat().st_size > 10_000

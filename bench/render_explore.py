"""The exploration sweeps' tables (`bench.explore_sweep`) for ``bench.render``."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

DASH = "—"

#: (the table's label, the set's key in results.json)
SETS = (
    ("30 generated offices of 60-120 m², 4 UAVs, 240 s, seed 0", "offices"),
    (
        "the ten largest of those offices (101-120 m²), 4 UAVs, 480 s, seed 0",
        "offices_largest_480s",
    ),
    ("the ten HouseExpo plans, 4 UAVs, 600 s, seeds 0-2", "houses"),
)


def _pct(v: Any) -> str:
    return f"{100.0 * v:.1f} %" if isinstance(v, int | float) else DASH


def _worst(v: Any) -> str:
    """``"0.6123 (office_4 seed 0)"`` as ``61.2 % (office_4 seed 0)``."""
    if not isinstance(v, str) or " " not in v:
        return DASH
    value, _, where = v.partition(" ")
    try:
        return f"{100.0 * float(value):.1f} % {where}"
    except ValueError:
        return DASH


def _cm(v: Any) -> str:
    return f"{100.0 * v:.1f} cm" if isinstance(v, int | float) else DASH


def _s(v: Any) -> str:
    return f"{v:.0f} s" if isinstance(v, int | float) else DASH


def _cell(s: dict[str, Any]) -> str:
    """One set's figures, as a table cell."""
    return (
        f"coverage {_pct(s.get('coverage_mean'))} mean, worst {_worst(s.get('coverage_worst'))}, "
        f"{s.get('below_85_percent', DASH)} of {s.get('missions', DASH)} below 85 %; ended with "
        f"unseen regions {s.get('ended_with_unseen_regions', DASH)}; t50 "
        f"{_s(s.get('t50_s_median'))}, t90 {_s(s.get('t90_s_median'))} "
        f"({s.get('t90_not_reached', DASH)} never); contacts {s.get('wall_contacts', DASH)} / "
        f"{s.get('uav_contacts', DASH)}, closest pair {_cm(s.get('uav_min_distance_m'))}; SLAM "
        f"ATE median {_cm(s.get('ate_median_m'))}, worst {_cm(s.get('ate_worst_m'))}, agents "
        f"above 10 cm {s.get('agents_above_10cm', DASH)}"
    )


def _sets(results: dict[str, Any]) -> Iterator[tuple[str, dict[str, Any] | None]]:
    """Each set's label and figures (None: not measured)."""
    r = results.get("explore_sweep")
    for label, key in SETS:
        s = r.get(key) if isinstance(r, dict) else None
        yield label, s if isinstance(s, dict) else None


def explore_section(results: dict[str, Any]) -> list[str]:
    """docs/benchmarks.md's section on the exploration sweeps."""
    r = results.get("explore_sweep")
    lines = [
        "## Buildings nobody tuned for",
        "",
        "In process (`python -m bench.explore_sweep`, the same poses as `nanoswarm run` in",
        "lockstep), with the flown parameters. Coverage is the share of the free space reachable",
        "from the first start that a camera saw; an unseen region is a connected piece of it of",
        "1 m² or more that none saw. The offices are `nanoswarm worlds --generate office` of plan",
        f"seeds {r.get('office_plan_seeds', DASH) if isinstance(r, dict) else DASH}.",
        "",
        "| buildings | measured |",
        "|---|---|",
    ]
    for label, s in _sets(results):
        lines.append(f"| {label} | {DASH if s is None else _cell(s)} |")
    return [*lines, ""]


def explore_readme_rows(results: dict[str, Any]) -> list[list[str]]:
    """The README's rows of the sweeps (coverage, unseen regions, contacts)."""
    rows = []
    for label, s in _sets(results):
        if s is None:
            rows.append([label, DASH])
            continue
        rows.append(
            [
                label,
                f"coverage {_pct(s.get('coverage_mean'))} mean, worst "
                f"{_worst(s.get('coverage_worst'))}; unseen regions left in "
                f"{s.get('ended_with_unseen_regions', DASH)} of {s.get('missions', DASH)}; "
                f"contacts {s.get('wall_contacts', DASH)} / {s.get('uav_contacts', DASH)}",
            ]
        )
    return rows

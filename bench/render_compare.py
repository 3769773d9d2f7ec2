"""The comparison of onboards (``bench.compare``) as docs/benchmarks.md's section and the
README's row, from results.json's ``compare`` (`bench.render` calls it)."""

from __future__ import annotations

from typing import Any

from bench.render import DASH, dig, fmt, number, table

HEADER = [
    "world",
    "onboard",
    "seeds",
    "coverage",
    "t50",
    "t90",
    "flown per UAV",
    "contacts wall / UAV",
    "radio per UAV",
    "SLAM ATE",
]


def compare_rows(results: dict[str, Any]) -> list[dict[str, Any]]:
    rows = dig(results, "compare", "rows") or []
    return [r for r in rows if isinstance(r, dict)]


def _t90(r: dict[str, Any]) -> str:
    seeds, reached = r.get("seeds") or 0, r.get("reached_t90") or 0
    if not reached:
        return DASH
    cell = fmt(r.get("t90_s"), "{:.0f} s")
    return cell if reached == seeds else f"{cell} ({reached} of {seeds})"


def compare_table(results: dict[str, Any]) -> list[str]:
    """One row per world and onboard."""
    cells = [
        [
            str(r.get("case", DASH)),
            f"`{r.get('onboard', DASH)}`",
            fmt(r.get("seeds"), "{:.0f}"),
            fmt(r.get("coverage"), "{:.1f} %", 100),
            fmt(r.get("t50_s"), "{:.0f} s"),
            _t90(r),
            fmt(r.get("distance_m_per_uav"), "{:.1f} m"),
            f"{fmt(r.get('wall_contacts'), '{:.0f}')} / {fmt(r.get('uav_contacts'), '{:.0f}')}",
            fmt(r.get("radio_bytes_per_s_per_uav"), "{:.0f} B/s"),
            fmt(r.get("slam_ate_m_median"), "{:.1f} cm", 100),
        ]
        for r in compare_rows(results)
    ]
    return table(HEADER, cells or [[DASH] * len(HEADER)])


def _best(rows: list[dict[str, Any]], key: str, lowest: bool) -> str:
    scored = [(number(r.get(key)), r["onboard"]) for r in rows if number(r.get(key)) is not None]
    if not scored:
        return DASH
    value, _ = min(scored) if lowest else max(scored)
    return ", ".join(f"`{o}`" for v, o in scored if v == value)


def winners(results: dict[str, Any]) -> list[str]:
    """Per world, the onboard of the highest coverage and the one first to 90 %."""
    rows = compare_rows(results)
    out = []
    for case in dict.fromkeys(r.get("case") for r in rows):
        mine = [r for r in rows if r.get("case") == case]
        full = [r for r in mine if r.get("reached_t90") == r.get("seeds")]
        out.append(
            f"- {case}: highest coverage {_best(mine, 'coverage', lowest=False)}; first to "
            f"90 % {_best(full, 't90_s', lowest=True)}"
        )
    return out


def compare_section(results: dict[str, Any]) -> list[str]:
    """docs/benchmarks.md's section."""
    plot = dig(results, "compare", "plot")
    picture = [f"![Coverage against time]({plot.removeprefix('docs/')})", ""] if plot else []
    return [
        "## Onboards compared",
        "",
        "`python -m bench.compare` flies the paper's onboard and two baselines built on the",
        "onboard interface ([onboard.md](onboard.md)) on the same worlds and seeds, in process:",
        "`frontier` flies to the nearest frontier of its own tinySLAM map (Yamauchi 1997),",
        "sharing its goal by radio; `random_walk` flies straight and turns at random where its",
        "front beam meets a wall. Figures are means over the seeds, contacts their sums; radio",
        "is what a UAV put on the air; the SLAM ATE is the agents' median where the onboard",
        "maps (a random walk has only the flow deck's pose).",
        "",
        *compare_table(results),
        "",
        *winners(results),
        "",
        *picture,
    ]


def readme_cell(results: dict[str, Any]) -> str:
    """The README's row: each onboard's coverage of the paper's world."""
    rows = [r for r in compare_rows(results) if str(r.get("case", "")).startswith("two_rooms")]
    if not rows:
        return DASH
    return ", ".join(f"`{r['onboard']}` {fmt(r.get('coverage'), '{:.1f} %', 100)}" for r in rows)

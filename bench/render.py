"""Render ``bench/results.json`` into ``docs/benchmarks.md`` and the README's results table.

``make bench`` runs it after ``bench.run``; by hand::

    python -m bench.render [--results bench/results.json] [--docs docs/benchmarks.md]
                           [--readme README.md] [--params docs/design.md]

Every table states the machine it was measured on (``results.json``'s ``machine``). A figure
that ``results.json`` does not hold (a part not run, a mission that failed) shows as "—".
The README's table lies between :data:`RESULTS_BEGIN` and :data:`RESULTS_END`; the
exploration parameters' table, in ``docs/design.md`` between :data:`PARAMS_BEGIN` and
:data:`PARAMS_END`, is rewritten from :func:`agent.params.params_table_markdown` at the
same time.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from bench.render_explore import explore_readme_rows, explore_section
from bench.render_kernels import kernels_section, readme_rows
from bench.scale import LARGEST, LARGEST_KEY

ROOT = Path(__file__).resolve().parents[1]
DASH = "—"
RESULTS_BEGIN = "<!-- results: written by bench/render.py from bench/results.json -->"
RESULTS_END = "<!-- end of results -->"
PARAMS_BEGIN = "<!-- parameters: written by bench/render.py from agent/params.py -->"
PARAMS_END = "<!-- end of parameters -->"

PAPER = "mission_two_rooms_3_agents_180s"
#: the fixed missions of ``bench.run`` and their labels; the other plans follow, by name
MISSIONS = {
    PAPER: "the paper's: 3 UAVs, `two_rooms`, 180 s",
    f"{PAPER}_flow_drift_2": "the same, the flow deck's errors doubled (`--flow-drift 2`)",
    "mission_two_rooms_thick_walls_3_agents_180s": "the same, walls 10 cm thick",
}
OTHER_PLAN = re.compile(r"mission_(.+)_(\d+)_agents_(\d+)s$")

# the key-value tables: (label, "part.key" in results.json, format with its unit, scale)
Row = tuple[str, str, str, float]
PER_STEP: list[Row] = [
    ("SLAM tick, four beams: median", "bench_slam.slam_tick_ms_median", "{:.2f} ms", 1),
    ("SLAM tick: 95th percentile", "bench_slam.slam_tick_ms_p95", "{:.2f} ms", 1),
    ("SLAM state", "bench_slam.slam_state_bytes", "{:,.0f} B", 1),
    ("SLAM ATE, simulated rooms", "bench_slam.slam_sim_ate_rmse_m_median", "{:.1f} cm", 100),
    ("… the flow deck alone", "bench_slam.slam_sim_odometry_ate_rmse_m_median", "{:.1f} cm", 100),
    ("tinySLAM on `exp2.dat`", "bench_slam.slam_log_exp2_scans_per_s", "{:.0f} scans/s", 1),
    ("ICP refinement, 48 points", "bench_icp.icp_48pts_ms_median", "{:.1f} ms", 1),
    ("a full alignment", "bench_icp.icp_align_ms_median", "{:.1f} ms", 1),
    ("alignments within 10 cm and 2°", "bench_icp.icp_success_rate", "{:.0f} %", 100),
    ("… point-to-point ICP instead", "bench_icp.icp_p2p_success_rate", "{:.0f} %", 100),
    ("wrong alignments accepted", "bench_icp.icp_false_accept_rate", "{:.1f} %", 100),
    ("alignments across two houses", "bench_icp.icp_unrelated_accept_rate", "{:.1f} %", 100),
    ("camera footprint", "bench_explore.footprint_occluded_ms_median", "{:.2f} ms", 1),
    ("candidate camera points", "bench_explore.candidate_mask_ms_median", "{:.2f} ms", 1),
    ("choosing a target", "bench_explore.choose_target_geodesic_ms_median", "{:.2f} ms", 1),
    ("a path to the other room", "bench_explore.plan_path_ms_median", "{:.2f} ms", 1),
    ("steering along it", "bench_explore.steer_point_ms_median", "{:.2f} ms", 1),
    ("world tick, 1 UAV", "substrate.world_tick_ms_1_uavs", "{:.2f} ms", 1),
    ("world tick, 8 UAVs", "substrate.world_tick_ms_8_uavs", "{:.2f} ms", 1),
    ("world tick, 32 UAVs", "substrate.world_tick_ms_32_uavs", "{:.2f} ms", 1),
    ("decoding telemetry, 64 UAVs", "substrate.decode_telemetry_us_64_uavs", "{:.0f} µs", 1),
]
PARALLEL: list[Row] = [
    ("in one process", "parallel.in_process_speed", "{:.1f}×", 1),
    ("a process per agent, one core", "parallel.pipes_one_core_speed", "{:.1f}×", 1),
    ("a process per agent, every core", "parallel.pipes_every_core_speed", "{:.1f}×", 1),
    ("an agent's CPU, one process", "parallel.in_process_agent_cpu_s", "{:.2f} s", 1),
    ("an agent's CPU, its own process", "parallel.pipes_every_core_agent_cpu_s", "{:.2f} s", 1),
    ("every core against one", "parallel.every_core_over_one_core", "{:.2f}×", 1),
]
RECORDING: list[Row] = [
    ("importing rerun", "recording.import_rerun_s", "{:.2f} s", 1),
    ("a tick of 3 agents", "recording.n3_total_us_per_tick", "{:.0f} µs", 1),
    ("a tick of 10 agents", "recording.n10_total_us_per_tick", "{:.0f} µs", 1),
    ("3 agents' recording, 180 s", "recording.n3_rrd_mb", "{:.1f} MB", 1),
]


# ---------------------------------------------------------------- reading and formatting


def dig(d: Any, *path: str | int) -> Any:
    """``d[path[0]][path[1]]...``, or None where a key or an index is missing."""
    for p in path:
        try:
            d = d[p]
        except (KeyError, IndexError, TypeError):
            return None
    return d


def number(v: Any) -> float | None:
    """``v`` as a finite float, or None (missing, NaN, not a number)."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def fmt(v: Any, spec: str = "{:.1f}", scale: float = 1.0) -> str:
    """``v`` times ``scale`` in ``spec`` (which holds the unit), or "—"."""
    x = number(v)
    return DASH if x is None else spec.format(x * scale)


def span(values: Sequence[Any], spec: str = "{:.1f}", scale: float = 1.0, unit: str = "") -> str:
    """``lo–hi unit`` over the finite values (one figure when they agree), or "—"."""
    xs = [x for x in map(number, values) if x is not None]
    if not xs:
        return DASH
    lo, hi = spec.format(min(xs) * scale), spec.format(max(xs) * scale)
    return (lo if lo == hi else f"{lo}–{hi}") + unit


def extreme(values: Sequence[Any], pick: Callable[[list[float]], float]) -> float | None:
    xs = [x for x in map(number, values) if x is not None]
    return pick(xs) if xs else None


def total(values: Sequence[Any]) -> str:
    xs = [x for x in map(number, values) if x is not None]
    return f"{sum(xs):.0f}" if xs else DASH


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(r) + " |" for r in rows]


def key_values(results: dict[str, Any], rows: list[Row]) -> list[str]:
    cells = [[label, fmt(dig(results, *path.split(".")), spec, k)] for label, path, spec, k in rows]
    return table(["quantity", "measured"], cells)


def machine_line(results: dict[str, Any]) -> str:
    """``CPU (arch), N cores, OS, Python X.Y.Z, on DATE``."""
    m = results.get("machine") or {}
    cores = m.get("cpus")
    return (
        f"{m.get('cpu') or DASH} ({m.get('arch') or DASH}), "
        f"{cores if cores is not None else DASH} cores, {m.get('os') or DASH}, "
        f"Python {m.get('python') or DASH}, on {results.get('when') or DASH}"
    )


# ---------------------------------------------------------------- missions


def runs_of(results: dict[str, Any], key: str) -> list[dict[str, Any]]:
    """The missions of one benchmark that ran to their end."""
    runs = dig(results, key, "runs") or []
    return [r for r in runs if isinstance(r, dict) and "error" not in r]


def mission_keys(results: dict[str, Any]) -> list[str]:
    """The fixed missions, then every other plan's, by name."""
    others = [k for k in results if OTHER_PLAN.match(k) and k not in MISSIONS]
    others.sort(key=lambda k: (k.startswith("mission_houseexpo_"), k))  # built-in plans first
    return [*MISSIONS, *others]


def mission_label(key: str) -> str:
    if key in MISSIONS:
        return MISSIONS[key]
    m = OTHER_PLAN.match(key)
    return f"`{m.group(1)}`, {m.group(2)} UAVs, {m.group(3)} s" if m else f"`{key}`"


def seeds_of(results: dict[str, Any], key: str) -> str:
    runs = [r for r in dig(results, key, "runs") or [] if isinstance(r, dict)]
    failed = sum("error" in r for r in runs)
    return span([r.get("seed") for r in runs], "{:.0f}") + (f" ({failed} failed)" if failed else "")


MISSION_HEADER = [
    "mission",
    "seeds",
    "coverage",
    "t90",
    "SLAM ATE, run medians",
    "worst agent",
    "flow deck alone, run medians",
    "ICP pair error, median",
    "contacts wall / UAV",
    "closest UAVs",
    "speed",
]


def mission_row(results: dict[str, Any], key: str) -> list[str]:
    runs = runs_of(results, key)

    def col(name: str) -> list[Any]:
        return [r.get(name) for r in runs]

    return [
        mission_label(key),
        seeds_of(results, key),
        span(col("coverage"), "{:.1f}", 100, " %"),
        span(col("t90_s"), "{:.0f}", 1, " s"),
        span(col("ate_rmse_m_median"), "{:.1f}", 100, " cm"),
        fmt(extreme(col("ate_rmse_m_max"), max), "{:.1f} cm", 100),
        span(col("odometry_ate_rmse_m_median"), "{:.0f}", 100, " cm"),
        span(col("icp_trans_err_m_median"), "{:.1f}", 100, " cm"),
        f"{total(col('wall_contacts'))} / {total(col('uav_contacts'))}",
        fmt(extreme(col("uav_min_distance_m"), min), "{:.2f} m"),
        span(col("realtime_factor"), "{:.1f}", 1, "×"),
    ]


SEED_HEADER = [
    "seed",
    "coverage",
    "t90",
    "SLAM ATE median / worst",
    "flow deck alone, median",
    "ICP pair error, median",
    "contacts wall / UAV",
    "closest UAVs",
    "radio, busiest agent",
    "start-up / mission / shut-down",
    "speed",
]


def seed_row(r: dict[str, Any]) -> list[str]:
    phases = r.get("wall_phases") or {}
    return [
        fmt(r.get("seed"), "{:.0f}"),
        fmt(r.get("coverage"), "{:.1f} %", 100),
        fmt(r.get("t90_s"), "{:.0f} s"),
        f"{fmt(r.get('ate_rmse_m_median'), '{:.1f}', 100)} / "
        f"{fmt(r.get('ate_rmse_m_max'), '{:.1f} cm', 100)}",
        fmt(r.get("odometry_ate_rmse_m_median"), "{:.0f} cm", 100),
        fmt(r.get("icp_trans_err_m_median"), "{:.1f} cm", 100),
        f"{fmt(r.get('wall_contacts'), '{:.0f}')} / {fmt(r.get('uav_contacts'), '{:.0f}')}",
        fmt(r.get("uav_min_distance_m"), "{:.2f} m"),
        fmt(r.get("max_bytes_per_s_per_agent"), "{:.0f} B/s"),
        " / ".join(
            fmt(phases.get(p), "{:.2f} s") for p in ("startup_s", "mission_s", "shutdown_s")
        ),
        fmt(r.get("realtime_factor"), "{:.1f}×"),
    ]


# ---------------------------------------------------------------- faults and scale


def _yes_no(v: Any) -> str:
    x = number(v)
    return DASH if x is None else ("yes" if x else "no")


def fault_rows(results: dict[str, Any]) -> list[list[str]]:
    f = results.get("bench_faults") or {}

    def g(key: str, spec: str, scale: float = 1.0) -> str:
        return fmt(f.get(key), spec, scale)

    pct, cm, s = "{:.1f} %", "{:.1f} cm", "{:.2f} s"
    loss = (
        f"coverage {g('loss30_coverage', pct, 100)} ({g('loss0_coverage', pct, 100)} without); "
        f"{g('loss30_icp_pairs', '{:.0f}')} ICP pairs, median {g('loss30_icp_median_m', cm, 100)}"
        f", worst {g('loss30_icp_max_m', cm, 100)}"
    )
    kill = (
        f"coverage {g('kill_coverage_180s', pct, 100)}; the kill seen in "
        f"{g('kill_detection_latency_s', s)}, the freeze in {g('freeze_detection_latency_s', s)};"
        f" the frozen agent back {g('freeze_readmission_latency_s', s)} after it resumes"
    )
    restart = (
        f"alive at the end: {_yes_no(f.get('restart_alive_at_end'))}; re-aligned "
        f"{g('restart_realign_after_s', '{:.1f} s')} after its restart; "
        f"{g('restart_icp_pairs', '{:.0f}')} pairs with it, worst {g('restart_icp_max_m', cm, 100)}"
        f"; coverage {g('restart_coverage', pct, 100)}"
    )
    flood = (
        f"{g('flood_process_deaths', '{:.0f}')} processes died; "
        f"{g('flood_rejected', '{:,.0f}')} counted and dropped of "
        f"{g('flood_rejected_expected', '{:,.0f}')} sent to a subscriber"
    )
    return [
        ["30 % random loss", loss],
        ["agent 1 killed at 60 s, agent 2 frozen 30–35 s, burst loss", kill],
        ["agent 1 killed at 40 s, restarted at 60 s; a partition 90–110 s", restart],
        [f"{g('flood_messages', '{:,.0f}')} malformed messages on every topic", flood],
    ]


def _scale_runs(results: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """``bench.scale``'s runs, each with its column's heading: the UAVs on `warehouse`,
    then the largest swarm on its own plan."""
    out = [
        (fmt(r.get("agents"), "{:.0f}"), r)
        for r in dig(results, "scale", "warehouse_30s") or []
        if isinstance(r, dict)
    ]
    big = _largest(results)
    if big is not None:
        out.append((f"{LARGEST[0]} on `{LARGEST[1]}`", big))
    return out


def _largest(results: dict[str, Any]) -> dict[str, Any] | None:
    """``bench.scale``'s run of the largest swarm, if it was flown."""
    r = dig(results, "scale", LARGEST_KEY)
    return r if isinstance(r, dict) else None


def scale_table(results: dict[str, Any]) -> list[str]:
    labelled = _scale_runs(results)
    runs = [r for _, r in labelled]

    def row(label: str, key: str, spec: str, scale: float = 1.0) -> list[str]:
        return [label, *(fmt(r.get(key), spec, scale) for r in runs)]

    def phases(r: dict[str, Any]) -> str:
        p = r.get("wall_phases") or {}
        return f"{fmt(p.get('startup_s'), '{:.2f}')} / {fmt(p.get('shutdown_s'), '{:.2f} s')}"

    rows = [
        row("real-time factor", "realtime_factor", "{:.2f}×"),
        row("agent memory, max RSS", "agent_rss_mb_max", "{:.0f} MB"),
        row("agent memory, mean PSS", "agent_pss_mb_mean", "{:.0f} MB"),
        ["start-up / shut-down", *(phases(r) for r in runs)],
        row("coverage after 30 s", "coverage", "{:.1f} %", 100),
        row("pairs placed", "icp_pairs", "{:.0f}"),
        row("their ICP error, median", "icp_trans_err_m_median", "{:.1f} cm", 100),
        row("wall contacts", "wall_contacts", "{:.0f}"),
        row("UAV contacts", "uav_contacts", "{:.0f}"),
    ]
    return table(["UAVs", *(label for label, _ in labelled)], rows)


# ---------------------------------------------------------------- the documents


LONG_HEADER = ["simulated", "wall", "monitor, peak RSS", "recording", "output", "thinned from"]


def long_rows(results: dict[str, Any]) -> list[list[str]]:
    """One row per run of ``long_run``, then the growth of the monitor's memory."""
    rows = []
    for r in dig(results, "long_run", "runs") or []:
        thinned = dig(r, "recording", "decimated_from_s")
        rows.append([
            fmt(r.get("duration_s"), "{:.0f} s"), fmt(r.get("wall_s"), "{:.0f} s"),
            fmt(r.get("monitor_rss_mb_max"), "{:.0f} MB"), fmt(r.get("recording_mb"), "{:.1f} MB"),
            fmt(r.get("output_mb"), "{:.1f} MB"),
            "not thinned" if thinned is None and "error" not in r else fmt(thinned, "{:.0f} s"),
        ])  # fmt: skip
    growth = fmt(dig(results, "long_run", "monitor_rss_growth"), "{:.2f}×")
    return [*rows, ["the hour against the ten minutes", "", growth, "", "", ""]]


def benchmarks_md(results: dict[str, Any]) -> str:
    """docs/benchmarks.md: every table of ``results``."""
    paper = runs_of(results, PAPER)
    lines = [
        "# Benchmarks",
        "",
        "Written by `bench/render.py` from the `bench/results.json` that `make bench` writes;",
        "do not edit it by hand. A dash marks a figure this run of the benchmarks did not measure.",
        "",
        f"**Machine:** {machine_line(results)}.",
        "",
        "Speeds are real-time factors (simulated seconds over wall seconds, start-up and",
        "shut-down included): they depend on the machine and on its load. Every other mission",
        "figure does not: in lockstep the same seed flies the same mission on any machine.",
        "",
        "## Missions",
        "",
        "Each mission is a `nanoswarm run` in lockstep. Coverage is the share of free space seen",
        "by a camera; the SLAM's absolute trajectory error (ATE) is each agent's pose against",
        "truth in its own map frame, beside the flow deck's estimate alone.",
        "",
        *table(MISSION_HEADER, [mission_row(results, k) for k in mission_keys(results)]),
        "",
        "## The paper's mission, seed by seed",
        "",
        *table(SEED_HEADER, [seed_row(r) for r in paper] or [[DASH] * len(SEED_HEADER)]),
        "",
        "## Faults",
        "",
        "The paper's mission (seed 0, 180 s) under each fault schedule.",
        "",
        *table(["scenario", "measured"], fault_rows(results)),
        "",
        "## A long run",
        "",
        "The paper's mission through the CLI in lockstep, 10 minutes against an hour simulated,",
        "with the default recording budget: the monitor's peak resident memory and the output.",
        "",
        *table(LONG_HEADER, long_rows(results)),
        "",
        "## Scale",
        "",
        "`warehouse` (20 × 20 m), and 100 UAVs on `depot` (25 × 25 m), 30 s, `--known-starts`,",
        "the paper's 100 × 100 maps. PSS counts each memory page the agents share (they fork",
        "from one process) once.",
        "",
        *scale_table(results),
        "",
        "## Per step",
        "",
        *key_values(results, PER_STEP),
        "",
        "## One process per agent",
        "",
        "The paper's mission (seed 0) without Zenoh: in one process, and with each agent in a",
        "process of its own, frames and setpoints over pipes.",
        "",
        *key_values(results, PARALLEL),
        "",
        "## Recording",
        "",
        "The monitor's Rerun recording of a synthetic mission (1,800 ticks, random maps).",
        "",
        *key_values(results, RECORDING),
        "",
        *explore_section(results),
        *_compare(results, "compare_section"),
        *kernels_section(results),
        "## On the Crazyflie",
        "",
        "The on-board C kernels cross-compiled for the STM32F405 (`make firmware-size`), beside",
        "the RAM a Crazyflie 2.1 leaves to an application and the agent's own state.",
        "",
        *firmware_table(results),
        "",
        "## Bitcraze's cflib examples",
        "",
        "Each against a `nanoswarm crazyflies` of its own, unmodified but for the URI",
        "(`python -m bench.cflib_examples`): whether it exits 0 and does what it says.",
        "",
        *cflib_examples_section(results),
        "",
    ]
    return "\n".join(lines)


def cflib_examples_section(results: dict[str, Any]) -> list[str]:
    """The examples' table, or the line saying why they were not run."""
    from bench.cflib_examples import table as examples_table

    r = results.get("cflib_examples")
    if not isinstance(r, dict) or "examples" not in r:
        why = r.get("skipped") if isinstance(r, dict) else None
        return [f"Not run{': ' + why if why else ''}."]
    heads = ", ".join(f"{k} `{v[:12]}`" for k, v in r["library_commits"].items())
    passed = f"{r['passed']} of {r['total']} pass"
    head = f"crazyflie-lib-python ({heads}), cflib {r['cflib']}: {passed}."
    return [head, "", *examples_table(r)]


def _compare(results: dict[str, Any], part: str) -> Any:
    """``bench.render_compare``'s ``part`` of ``results`` (it imports this module)."""
    import bench.render_compare as rc

    return getattr(rc, part)(results)


def firmware_table(results: dict[str, Any]) -> list[str]:
    """The kernels' flash and static RAM on the Cortex-M4, or why they were not measured."""
    fw = results.get("firmware")
    if not isinstance(fw, dict) or "kernels" not in fw:
        why = fw.get("skipped") if isinstance(fw, dict) else None
        return [f"Not measured{': ' + why if why else ''}."]
    rows = [
        [f"`{name}`", fmt(v.get("text"), "{:,.0f} B"), fmt(v.get("data"), "{:,.0f} B"),
         fmt(v.get("bss"), "{:,.0f} B")]
        for name, v in fw["kernels"].items()
    ]  # fmt: skip
    state, free = number(fw.get("agent_state_bytes")), number(fw.get("free_ram_b"))
    ram = number(fw.get("ram_total_b"))
    return [
        *table(["kernels", ".text (flash)", ".data", ".bss"], rows),
        "",
        f"Static RAM of the kernels {fmt(ram, '{:,.0f} B')}; the agent's state (maps, point sets,"
        f" owned by the caller) {fmt(state, '{:,.0f} B')}; free RAM on a Crazyflie 2.1 about"
        f" {fmt(free, '{:,.0f} B')}. Compiled by {fw.get('compiler', DASH)}"
        f" with `{fw.get('flags', DASH)}`.",
    ]


def _plans_seed_0(results: dict[str, Any]) -> str:
    parts, walls, uavs = [], [], []
    for key in mission_keys(results)[len(MISSIONS) :]:
        m = OTHER_PLAN.match(key)
        runs = runs_of(results, key)[:1]
        name = m.group(1).removeprefix("houseexpo_") if m else key
        parts.append(f"`{name}` {fmt(dig(runs, 0, 'coverage'), '{:.1f} %', 100)}")
        walls.append(dig(runs, 0, "wall_contacts"))
        uavs.append(dig(runs, 0, "uav_contacts"))
    if not parts:
        return DASH
    return f"coverage {', '.join(parts)}; contacts {total(walls)} / {total(uavs)}"


def _slam_cell(runs: list[dict[str, Any]]) -> str:
    def col(name: str) -> list[Any]:
        return [r.get(name) for r in runs]

    return (
        f"coverage {span(col('coverage'), '{:.1f}', 100, ' %')}; SLAM ATE "
        f"{span(col('ate_rmse_m_median'), '{:.1f}', 100, ' cm')}, worst agent "
        f"{fmt(extreme(col('ate_rmse_m_max'), max), '{:.1f} cm', 100)}; flow deck alone "
        f"{span(col('odometry_ate_rmse_m_median'), '{:.0f}', 100, ' cm')}; contacts "
        f"{total(col('wall_contacts'))} / {total(col('uav_contacts'))}"
    )


def _per_step_cell(results: dict[str, Any]) -> str:
    def g(path: str, spec: str) -> str:
        return fmt(dig(results, *path.split(".")), spec)

    return (
        f"SLAM tick {g('bench_slam.slam_tick_ms_median', '{:.2f} ms')}; `exp2.dat` "
        f"{g('bench_slam.slam_log_exp2_scans_per_s', '{:.0f} scans/s')}; ICP "
        f"{g('bench_icp.icp_48pts_ms_median', '{:.1f} ms')}, full alignment "
        f"{g('bench_icp.icp_align_ms_median', '{:.1f} ms')}"
    )


def _largest_row(results: dict[str, Any]) -> list[list[str]]:
    """The README's row of the largest swarm (none when it was not flown)."""
    r = _largest(results)
    if r is None:
        return []
    return [[
        f"{LARGEST[0]} UAVs, `{LARGEST[1]}`, 30 s",
        f"real-time factor {fmt(r.get('realtime_factor'), '{:.2f}×')}; contacts "
        f"{fmt(r.get('wall_contacts'), '{:.0f}')} / {fmt(r.get('uav_contacts'), '{:.0f}')}; "
        f"agent RSS {fmt(r.get('agent_rss_mb_max'), '{:.0f} MB')}",
    ]]  # fmt: skip


def readme_table(results: dict[str, Any]) -> str:
    """The README's one results table and the line naming the machine."""
    paper, drift, thick = (runs_of(results, k) for k in MISSIONS)
    t90 = span([r.get("t90_s") for r in paper], "{:.0f}", 1, " s")
    speed = span([r.get("realtime_factor") for r in paper], "{:.1f}", 1, "×")
    scale = [r for r in dig(results, "scale", "warehouse_30s") or [] if isinstance(r, dict)]
    counts = " / ".join(fmt(r.get("agents"), "{:.0f}") for r in scale) or DASH
    factors = " / ".join(fmt(r.get("realtime_factor"), "{:.2f}×") for r in scale) or DASH
    rows = [
        [f"the paper's, seeds {seeds_of(results, PAPER)}",
         f"{_slam_cell(paper)}; t90 {t90}; speed {speed}"],
        ["flow deck's errors doubled", _slam_cell(drift)],
        ["walls 10 cm thick", _slam_cell(thick)],
        ["other plans, 4 UAVs, 240 s, seed 0", _plans_seed_0(results)],
        *explore_readme_rows(results),
        ["30 % radio loss", fault_rows(results)[0][1]],
        [f"{counts} UAVs, `warehouse`, 30 s", f"real-time factor {factors}"],
        *_largest_row(results),
        ["per step", _per_step_cell(results)],
        ["onboards, the paper's world", _compare(results, "readme_cell")], *readme_rows(results),
    ]  # fmt: skip
    lines = [
        *table(["mission", "measured"], rows),
        "",
        f"ATE: run medians; contacts: with walls / between UAVs. On {machine_line(results)}.",
    ]
    return "\n".join(lines)


def replace_between(text: str, begin: str, end: str, body: str) -> str:
    """``text`` with what lies between the lines ``begin`` and ``end`` replaced by ``body``."""
    i, j = text.find(begin), text.find(end)
    if i < 0 or j < i:
        raise ValueError(f"the markers {begin!r} and {end!r} are not both there, in order")
    return text[: i + len(begin)] + "\n" + body.rstrip("\n") + "\n" + text[j:]


def render(results_path: Path, docs_path: Path, readme_path: Path, params_path: Path) -> None:
    """``docs_path`` from ``results_path``, the results table of ``readme_path``, and the
    exploration parameters' table of ``params_path``."""
    from agent.params import params_table_markdown

    results = json.loads(results_path.read_text())
    text = readme_path.read_text()
    text = replace_between(text, RESULTS_BEGIN, RESULTS_END, readme_table(results))
    params = params_path.read_text()
    params = replace_between(params, PARAMS_BEGIN, PARAMS_END, params_table_markdown())
    docs_path.write_text(benchmarks_md(results))
    readme_path.write_text(text)
    params_path.write_text(params)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.render", description=__doc__.split("\n")[0])
    ap.add_argument("--results", type=Path, default=ROOT / "bench" / "results.json")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "benchmarks.md")
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md")
    ap.add_argument("--params", type=Path, default=ROOT / "docs" / "design.md")
    a = ap.parse_args(argv)
    try:
        render(a.results, a.docs, a.readme, a.params)
    except (OSError, ValueError) as e:
        print(f"render: {e}", file=sys.stderr)
        return 2
    print(f"render: wrote {a.docs} and the tables of {a.readme} and {a.params}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

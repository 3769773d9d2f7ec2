"""The compiled kernels' tables of ``docs/benchmarks.md``: each kernel against its numpy
reference on captured mission inputs (``bench.bench_kernels_*``: ``NAME_reference_us``,
``NAME_kernel_us`` and ``NAME_speedup`` per kernel), and their size on the Crazyflie."""

from __future__ import annotations

from typing import Any

FAMILIES = {
    "bench_kernels_slam": "SLAM (`agent._slam`)",
    "bench_kernels_sight": "camera footprints and sight (`agent._sight`)",
    "bench_kernels_align": "alignment and swarm (`agent._align`)",
}


def _us(v: Any) -> str:
    return f"{v:,.1f} µs" if isinstance(v, int | float) else "—"


def kernel_rows(part: dict[str, Any]) -> list[list[str]]:
    """``[name, reference, kernel, speed-up]`` for every kernel a part measured."""
    rows = []
    for key, ref in part.items():
        if not key.endswith("_reference_us"):
            continue
        name = key.removesuffix("_reference_us")
        kernel = part.get(f"{name}_kernel_us")
        speedup = part.get(f"{name}_speedup")
        if not isinstance(speedup, int | float) and isinstance(ref, int | float):
            speedup = ref / kernel if isinstance(kernel, int | float) and kernel > 0 else None
        ratio = f"{speedup:.1f}×" if isinstance(speedup, int | float) else "—"
        rows.append([f"`{name}`", _us(ref), _us(kernel), ratio])
    return rows


def kernels_section(results: dict[str, Any]) -> list[str]:
    """Markdown lines: one table per kernel family measured, or a line saying none was."""
    lines = [
        "## Compiled kernels",
        "",
        "Each C kernel against its numpy reference (kept in `tests/`) on inputs captured from",
        "a mission, CPU time per call; both give the same numbers bit for bit.",
        "",
    ]
    measured = False
    for key, label in FAMILIES.items():
        part = results.get(key)
        if not isinstance(part, dict):
            continue
        rows = kernel_rows(part)
        if not rows:
            continue
        measured = True
        lines += [f"**{label}**", "", "| call | numpy | C | speed-up |", "|---|---|---|---|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows] + [""]
    if not measured:
        lines += ["Not measured in this run.", ""]
    return lines + ab_section(results)


#: the A/B rows of `bench.kernels_ab`: label, figure key, format (None: the speed-up only)
AB_ROWS = (
    ("agent tick, paper mission: median", "tick_paper.median_ms", "{:.2f} ms"),
    ("agent tick, paper mission: 95th percentile", "tick_paper.p95_ms", "{:.2f} ms"),
    ("agent tick, 64 UAVs: median", "tick_64.median_ms", "{:.2f} ms"),
    ("agent tick, 64 UAVs: 95th percentile", "tick_64.p95_ms", "{:.2f} ms"),
    ("64 UAVs, a tick's agents together: mean", "tick_64.swarm_mean_ms", "{:.1f} ms"),
    ("64 UAVs, a tick's agents together: 95th percentile", "tick_64.swarm_p95_ms", "{:.1f} ms"),
    ("scan matching on `exp2.dat`", "match_exp2.poses_per_s", "{:,.0f} poses/s"),
    ("paper mission, CLI lockstep: real-time factor", "cli_paper.realtime_factor", "{:.1f}×"),
    ("paper mission: agent RSS, largest", "cli_paper.agent_rss_mb_max", "{:.0f} MB"),
    ("64 UAVs, CLI lockstep: real-time factor", "cli_64_lockstep.realtime_factor", "{:.2f}×"),
    ("64 UAVs, CLI lockstep: flying phase", "cli_64_lockstep.flying_realtime_factor", "{:.2f}×"),
    ("64 UAVs at speed 1: missed setpoints, worst agent", "cli_64.missed_setpoints_max", "{:.0f}"),
    ("64 UAVs: agent RSS, largest", "cli_64.agent_rss_mb_max", "{:.0f} MB"),
)


def _fig(v: Any, spec: str) -> str:
    return spec.format(v) if isinstance(v, int | float) and v == v else "—"


def ab_section(results: dict[str, Any]) -> list[str]:
    """Markdown lines: the kernels' tree against the pure-numpy baseline (`bench.kernels_ab`)."""
    ab = results.get("kernels_ab")
    lines = ["## Kernels against the pure-numpy agent", ""]
    if not isinstance(ab, dict):
        return [*lines, "Not measured in this run.", ""]
    commit = ab.get("baseline_commit", "?")
    lines += [
        f"This tree and commit `{commit}` (the agent in numpy alone), measured in turn in the",
        "same run (`python -m bench.kernels_ab`); medians of the runs, agent ticks on their",
        "own CPU (\"a tick's agents together\": the 64 agents' CPU of one tick, summed, over",
        "the ticks: at `--speed 1` a tick's agents must all answer within the tick); speed-up",
        "above 1 is faster (or less memory) with the kernels.",
        "",
    ]
    if "baseline_note" in ab:
        lines += [str(ab["baseline_note"]) + ".", ""]
    lines += ["| figure | numpy | kernels | speed-up |", "|---|---|---|---|"]
    for label, key, spec in AB_ROWS:
        base, mine = ab.get(f"baseline.{key}"), ab.get(f"kernels.{key}")
        ratio = _fig(ab.get(f"speedup.{key}"), "{:.2f}×")
        lines.append(f"| {label} | {_fig(base, spec)} | {_fig(mine, spec)} | {ratio} |")
    return [*lines, ""]


def readme_rows(results: dict[str, Any]) -> list[list[str]]:
    """The README's row of `bench.kernels_ab`'s ratios (none when it was not run)."""
    ab = results.get("kernels_ab")
    if not isinstance(ab, dict) or not any(k.startswith("speedup.") for k in ab):
        return []

    def s(key: str) -> str:
        return _fig(ab.get(f"speedup.{key}"), "{:.1f}×")

    rss = _fig(ab.get("kernels.cli_64.agent_rss_mb_max"), "{:.0f} MB")
    cli = (
        f"{_fig(ab.get('kernels.cli_64_lockstep.realtime_factor'), '{:.2f}×')} real time "
        f"against {_fig(ab.get('baseline.cli_64_lockstep.realtime_factor'), '{:.2f}×')}"
    )
    cell = (
        f"agent tick {s('tick_paper.median_ms')} faster (95th percentile "
        f"{s('tick_paper.p95_ms')}), at 64 UAVs {s('tick_64.median_ms')}; scan matching "
        f"{s('match_exp2.poses_per_s')}; 64 UAVs through the CLI {cli}; agent RSS {rss}"
    )
    return [[f"C kernels against numpy (`{ab.get('baseline_commit', '?')}`)", cell]]

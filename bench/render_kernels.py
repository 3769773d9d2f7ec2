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
    return lines

"""``make bench``: run every benchmark and write ``bench/results.json``.

Each benchmark module has ``run() -> dict[str, float]``; the mission benchmarks run the real
CLI (start-up included) and read the summaries it writes. ``results.json`` also records the
machine (CPU model, cores, OS, Python), which ``bench.render`` states beside every table.
``--only NAME ...`` runs some of the parts (module names such as ``bench.substrate``, or
``missions``) and keeps the other parts of an existing ``results.json``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.sweep import other_plans

HERE = Path(__file__).resolve().parent
MODULES = [
    "bench.substrate",
    "bench.bench_slam",
    "bench.bench_icp",
    "bench.bench_explore",
    "bench.recording",
    "bench.bench_faults",
    "bench.scale",
    "bench.parallel",
    "bench.firmware",
    "bench.bench_kernels_slam",
    "bench.bench_kernels_sight",
    "bench.bench_kernels_align",
    "bench.compare",
    "bench.kernels_ab",
    "bench.long_run",
    "bench.cflib_examples",
    "bench.explore_sweep",
]


def mission(
    world: str = "two_rooms",
    agents: int = 3,
    duration: float = 180.0,
    seeds: tuple[int, ...] = (0, 1, 2),
    flow_drift: float = 1.0,
) -> dict[str, Any]:
    """The paper mission in lockstep: real-time factor (start-up included) and key metrics."""
    runs = []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.monotonic()
            proc = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "deploy.cli",
                    "run",
                    "--quiet",
                    "--world",
                    world,
                    "--agents",
                    str(agents),
                    "--duration",
                    str(duration),
                    "--seed",
                    str(seed),
                    "--flow-drift",
                    str(flow_drift),
                    "--out",
                    tmp,
                ],
                capture_output=True,
                text=True,
                timeout=1800,
            )
            wall = time.monotonic() - t0
            if proc.returncode != 0:
                runs.append({"seed": seed, "error": proc.stderr.strip()[-300:]})
                continue
            s = json.loads((Path(tmp) / "summary.json").read_text())
        ates = [a["ate_rmse_m"] for a in s["per_agent"] if a["ate_rmse_m"] is not None]
        odo = [
            a["odometry_ate_rmse_m"] for a in s["per_agent"] if a["odometry_ate_rmse_m"] is not None
        ]
        runs.append(
            {
                "seed": seed,
                "realtime_factor": round(duration / wall, 2),
                "wall_phases": s.get("wall_phases"),
                "coverage": s["coverage"]["final"],
                "t90_s": s["coverage"]["t90_s"],
                "ate_rmse_m_max": max(ates) if ates else None,
                "ate_rmse_m_median": sorted(ates)[len(ates) // 2] if ates else None,
                "odometry_ate_rmse_m_median": sorted(odo)[len(odo) // 2] if odo else None,
                "icp_trans_err_m_median": s["icp"]["trans_err_m_median"],
                "wall_contacts": s["safety"]["wall_contacts"],
                "uav_contacts": s["safety"]["uav_contacts"],
                "uav_min_distance_m": s["safety"]["uav_min_distance_m"],
                "max_bytes_per_s_per_agent": s["radio"]["max_bytes_per_s_per_agent"],
            }
        )
    ok = [r for r in runs if "error" not in r]
    return {
        "runs": runs,
        "realtime_factor_min": min((r["realtime_factor"] for r in ok), default=None),
    }


def _field(path: str, keys: tuple[str, ...], sep: str) -> str | None:
    """The value of the first ``KEY<sep>value`` line of ``path`` whose key is one of
    ``keys`` (quotes stripped), or None."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        key, found, value = line.partition(sep)
        if found and key.strip() in keys:
            return value.strip().strip('"')
    return None


def machine() -> dict[str, Any]:
    """What the figures were measured on: CPU model, cores, OS, kernel, Python."""
    cpu = _field("/proc/cpuinfo", ("model name", "Model", "Hardware"), ":")
    return {
        "cpu": cpu or platform.processor() or platform.machine(),
        "arch": platform.machine(),
        "cpus": os.cpu_count(),
        "os": _field("/etc/os-release", ("PRETTY_NAME",), "=") or platform.system(),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def missions() -> dict[str, Any]:
    """The mission benchmarks: the paper's, its variants and the other plans."""
    results: dict[str, Any] = {}
    print(
        "bench: paper mission (3 agents, two_rooms, 180 s, lockstep) ...",
        file=sys.stderr,
        flush=True,
    )
    results["mission_two_rooms_3_agents_180s"] = mission(seeds=tuple(range(10)))
    # the flow deck alone 25 cm off and more: where the SLAM has to do better than it
    print("bench: paper mission, flow-deck errors doubled ...", file=sys.stderr, flush=True)
    results["mission_two_rooms_3_agents_180s_flow_drift_2"] = mission(
        seeds=tuple(range(5)), flow_drift=2.0
    )
    print("bench: paper mission with 10 cm thick walls ...", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        thick = Path(tmp) / "two_rooms_thick.json"
        plan = json.loads((HERE.parent / "world" / "builtin" / "two_rooms.json").read_text())
        thick.write_text(json.dumps({**plan, "name": "two_rooms_thick", "wall_thickness_m": 0.1}))
        results["mission_two_rooms_thick_walls_3_agents_180s"] = mission(
            str(thick), seeds=tuple(range(10))
        )
    for world in other_plans():
        name = Path(world).stem
        print(f"bench: {name} (4 agents, 240 s) ...", file=sys.stderr, flush=True)
        results[f"mission_{name}_4_agents_240s"] = mission(world, 4, 240.0, seeds=(0,))
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.run", description=__doc__)
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these parts")
    ap.add_argument("--out", type=Path, default=HERE / "results.json")
    a = ap.parse_args(argv)
    parts = [*MODULES, "missions"]
    unknown = sorted(set(a.only or ()) - set(parts))
    if unknown:
        ap.error(f"unknown part(s) {', '.join(unknown)}; the parts: {', '.join(parts)}")
    results: dict[str, Any] = {}
    if a.only and a.out.exists():
        results = json.loads(a.out.read_text())
    results["machine"] = machine()
    results["when"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    for name in a.only or parts:
        if name == "missions":
            results.update(missions())
            continue
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        t0 = time.monotonic()
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        results[name.split(".")[-1]] = module.run()
        print(f"bench: {name} done in {time.monotonic() - t0:.1f} s", file=sys.stderr, flush=True)
    a.out.write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))
    print(f"bench: wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

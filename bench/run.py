"""``make bench``: run every benchmark and write ``bench/results.json``.

Each benchmark module has ``run() -> dict[str, float]``; the mission benchmark runs the real
CLI (start-up included) and reads the summary it writes.
"""

from __future__ import annotations

import importlib
import json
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


def main() -> int:
    results: dict[str, Any] = {
        "machine": {
            "python": platform.python_version(),
            "cpus": __import__("os").cpu_count(),
            "platform": platform.platform(),
        },
        "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    for name in MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        t0 = time.monotonic()
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        results[name.split(".")[-1]] = module.run()
        print(f"bench: {name} done in {time.monotonic() - t0:.1f} s", file=sys.stderr, flush=True)
    print(
        "bench: paper mission (3 agents, two_rooms, 180 s, lockstep) ...",
        file=sys.stderr,
        flush=True,
    )
    results["mission_two_rooms_3_agents_180s"] = mission(seeds=tuple(range(10)))
    # the regime the SLAM issue names: the flow deck alone off by 25 cm and more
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
    out = HERE / "results.json"
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))
    print(f"bench: wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

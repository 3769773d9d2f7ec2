"""Seed sweeps in one process per core: the many-seed measurements behind parameter choices.

``make bench`` flies a few seeds through the real CLI; deciding a parameter needs a hundred.
This flies missions with :func:`deploy.local.fly_local` (no transport, same poses), ``--jobs``
at a time, and prints what the exploration and SLAM targets ask about::

    python -m bench.sweep --preset paper --seeds 0-119 --jobs 2 --out /tmp/paper.jsonl
    python -m bench.sweep --preset others --seeds 0-11 --slam min_points=24
    python -m bench.sweep --preset offices --seeds 0 --out /tmp/offices.jsonl
    python -m bench.sweep --world office --agents 4 --duration 240 --explore wall_release=0
    python -m bench.sweep --preset paper --seeds 0-19 --flow-drift 2

``--slam K=V`` overrides an :class:`agent.slam.SlamConfig` field and ``--explore K=V`` an
:class:`agent.params.ExplorationParams` field, for every agent. ``--out`` writes one JSON line
per mission; ``--summarise FILE...`` prints the summary of files written before.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
PLANS = HERE.parent / "tests" / "data" / "worlds" / "houseexpo"
#: the office-like HouseExpo plans flown besides the built-in ``office``
OTHER_PLANS = ("4debe413", "604846b5", "f841045c")


#: the ``offices`` preset: generated offices of these plan seeds, areas evenly from 60 to
#: 120 m² (`world.generate`), 4 agents, 240 s
OFFICE_SEEDS = range(30)
OFFICE_AREAS_M2 = (60.0, 120.0)


def office_plans(seeds: range = OFFICE_SEEDS) -> list[str]:
    """World specs ``generated:office:SEED:AREA`` of the ``offices`` preset (see `world_of`)."""
    lo, hi = OFFICE_AREAS_M2
    n = max(len(seeds) - 1, 1)
    return [f"generated:office:{s}:{lo + (hi - lo) * i / n:.1f}" for i, s in enumerate(seeds)]


def world_of(spec: str) -> Any:
    """The world of a spec: a built-in name, a file, or ``generated:KIND:SEED:AREA``."""
    from world.worldfile import build_world, load_world

    if spec.startswith("generated:"):
        from world.generate import generate

        _, kind, seed, area = spec.split(":")
        plan = generate(kind, int(seed), area_m2=float(area))
        return build_world(plan, plan["name"])
    return load_world(spec)


def house_plans() -> list[str]:
    """The ten HouseExpo plans of ``tests/data/worlds/houseexpo``, by name."""
    return [str(p) for p in sorted(PLANS.glob("houseexpo_*.json"))]


def sweep(
    worlds: list[str],
    agents: int,
    duration: float,
    seeds: list[int],
    jobs: int = 2,
    changes: tuple[dict[str, Any], dict[str, Any], float] = ({}, {}, 1.0),
) -> Iterator[dict[str, Any]]:
    """`fly`'s figures of every world at every seed, ``jobs`` missions at once, in order as
    they finish; ``changes``: the SLAM and exploration overrides and the flow-drift factor
    (none: the flown parameters)."""
    cases = [(w, agents, duration, s, *changes) for w in worlds for s in seeds]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        yield from pool.map(fly, *zip(*cases, strict=True))


def other_plans() -> list[str]:
    """``office`` and the three HouseExpo plans: the worlds of the ``others`` preset."""
    return ["office"] + [str(PLANS / f"houseexpo_{h}.json") for h in OTHER_PLANS]


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _overrides(items: list[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep:
            raise SystemExit(f"sweep: {item!r}: expected KEY=VALUE")
        out[key] = _value(val)
    return out


def _seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        seeds.extend(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    return seeds


def fly(
    world: str,
    agents: int,
    duration: float,
    seed: int,
    slam: dict[str, Any],
    explore: dict[str, Any],
    flow_drift: float = 1.0,
) -> dict[str, Any]:
    """One mission in this process; the figures the targets are stated in."""
    import agent.onboard as onboard
    from agent.params import ExplorationParams
    from agent.slam import SlamConfig
    from deploy.local import fly_local
    from protocol.messages import MAX_MAP_SIDE
    from world.estimator import EstimatorParams
    from world.sim import SimConfig

    w = world_of(world)
    params = onboard.AgentParams(
        map_size=min(w.map_cells_needed(agents), MAX_MAP_SIDE),
        slam=dataclasses.replace(SlamConfig(), **slam),
        exploration=dataclasses.replace(ExplorationParams(), **explore),
    )
    t0 = time.process_time()
    sim = SimConfig(estimator=EstimatorParams().scaled(flow_drift))
    s = fly_local(w, agents, seed, duration, sim_params=sim, agent_params=params).summary
    return {
        "world": w.name if world.startswith("generated:") else Path(world).stem,
        "seed": seed,
        "flow_drift": flow_drift,
        "cpu_s": round(time.process_time() - t0, 2),
        "coverage": s["coverage"]["final"],
        "t50_s": s["coverage"]["t50_s"],
        "t90_s": s["coverage"]["t90_s"],
        "unseen_regions": s["coverage"]["unseen_regions"],
        "unseen_m2": s["coverage"]["unseen_m2"],
        "wall_contacts": s["safety"]["wall_contacts"],
        "uav_contacts": s["safety"]["uav_contacts"],
        "uav_min_distance_m": s["safety"]["uav_min_distance_m"],
        "ate_m": [a["ate_rmse_m"] for a in s["per_agent"]],
        "odometry_ate_m": [a["odometry_ate_rmse_m"] for a in s["per_agent"]],
        "icp_trans_err_m_median": s["icp"]["trans_err_m_median"],
    }


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Totals and extremes over missions: what the exploration and SLAM targets ask about."""
    ates = [a for r in runs for a in r["ate_m"] if a is not None]
    odo = [a for r in runs for a in r["odometry_ate_m"] if a is not None]
    run_medians = [statistics.median([a for a in r["ate_m"] if a is not None]) for r in runs]
    worst = min(runs, key=lambda r: r["coverage"])
    t50 = [r["t50_s"] for r in runs if r.get("t50_s") is not None]
    t90 = [r["t90_s"] for r in runs if r["t90_s"] is not None]
    return {
        "missions": len(runs),
        "coverage_mean": round(statistics.fmean(r["coverage"] for r in runs), 4),
        "coverage_worst": f"{worst['coverage']:.4f} ({worst['world']} seed {worst['seed']})",
        "below_95_percent": sum(r["coverage"] < 0.95 for r in runs),
        "below_85_percent": sum(r["coverage"] < 0.85 for r in runs),
        "ended_with_unseen_regions": sum(r.get("unseen_regions", 0) > 0 for r in runs),
        "wall_contacts": sum(r["wall_contacts"] for r in runs),
        "uav_contacts": sum(r["uav_contacts"] for r in runs),
        "contact_seeds": sorted(
            {(r["world"], r["seed"]) for r in runs if r["wall_contacts"] or r["uav_contacts"]}
        ),
        "uav_min_distance_m": min(r["uav_min_distance_m"] for r in runs),
        "ate_median_of_runs_m": round(statistics.median(run_medians), 4),
        "ate_median_m": round(statistics.median(ates), 4),
        "agents_above_10cm": f"{sum(a > 0.10 for a in ates)} of {len(ates)}",
        "ate_worst_m": round(max(ates), 4),
        "odometry_ate_median_m": round(statistics.median(odo), 4),
        "odometry_below_25cm": f"{sum(a < 0.25 for a in odo)} of {len(odo)}",
        "t50_s_median": statistics.median(t50) if t50 else None,
        "t90_s_median": statistics.median(t90) if t90 else None,
        "t90_not_reached": len(runs) - len(t90),
        "cpu_s_total": round(sum(r["cpu_s"] for r in runs), 1),
    }


def _print(summary: dict[str, Any], by_world: dict[str, dict[str, Any]]) -> None:
    for key, val in summary.items():
        print(f"{key:24s} {val}")
    if len(by_world) > 1:
        keys = ("coverage_mean", "wall_contacts", "uav_contacts", "ate_median_of_runs_m")
        print()
        print(f"{'world':24s} " + " ".join(f"{k:>20s}" for k in keys))
        for world, s in by_world.items():
            print(f"{world:24s} " + " ".join(f"{s[k]!s:>20s}" for k in keys))


def _report(runs: list[dict[str, Any]]) -> None:
    worlds: dict[str, list[dict[str, Any]]] = {}
    for r in runs:
        worlds.setdefault(r["world"], []).append(r)
    _print(summarise(runs), {w: summarise(rs) for w, rs in worlds.items()})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.sweep", description=__doc__.split("\n")[0])
    ap.add_argument(
        "--preset",
        choices=("paper", "others", "offices"),
        help="paper: two_rooms, 3 agents, 180 s; others: office and three HouseExpo plans, "
        "4 agents, 240 s; offices: 30 generated offices of 60-120 m², 4 agents, 240 s",
    )
    ap.add_argument("--world", action="append", default=[], help="a world name or file (repeat)")
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--duration", type=float, default=180.0, help="simulated seconds")
    ap.add_argument("--seeds", default="0-9", help="e.g. 0-119 or 0,5,7-9")
    ap.add_argument("--jobs", type=int, default=2, help="missions at once (one per core)")
    ap.add_argument("--slam", action="append", default=[], metavar="K=V")
    ap.add_argument("--explore", action="append", default=[], metavar="K=V")
    ap.add_argument(
        "--flow-drift", type=float, default=1.0, help="the flow deck's errors times this"
    )
    ap.add_argument("--out", type=Path, help="write one JSON line per mission")
    ap.add_argument(
        "--summarise",
        nargs="+",
        type=Path,
        metavar="FILE",
        help="summarise files written by --out instead of flying",
    )
    a = ap.parse_args(argv)
    if a.summarise:
        _report([json.loads(line) for f in a.summarise for line in f.read_text().splitlines()])
        return 0
    worlds, agents, duration = a.world, a.agents, a.duration
    if a.preset == "paper":
        worlds, agents, duration = ["two_rooms"], 3, 180.0
    elif a.preset == "others":
        worlds, agents, duration = other_plans(), 4, 240.0
    elif a.preset == "offices":
        worlds, agents, duration = office_plans(), 4, 240.0
    if not worlds:
        ap.error("give --preset or --world")
    changes = (_overrides(a.slam), _overrides(a.explore), a.flow_drift)
    runs = []
    out = a.out.open("w") if a.out else None
    t0 = time.monotonic()
    for r in sweep(worlds, agents, duration, _seeds(a.seeds), a.jobs, changes):
        runs.append(r)
        if out:
            out.write(json.dumps(r) + "\n")
            out.flush()
        print(
            f"sweep: {r['world']} seed {r['seed']}: coverage {r['coverage']:.3f}, "
            f"contacts {r['wall_contacts']}/{r['uav_contacts']}, "
            f"ATE max {max(x for x in r['ate_m'] if x is not None):.3f} m",
            file=sys.stderr,
            flush=True,
        )
    if out:
        out.close()
    print(f"sweep: {len(runs)} missions in {time.monotonic() - t0:.0f} s", file=sys.stderr)
    _report(runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``python -m bench.compare``: the paper's onboard against the baselines on the same worlds.

Each onboard (``paper``; the baselines ``frontier`` and ``random_walk``, `agent.baselines`;
or any ``module:Class``) flies the same missions in process (`deploy.local.fly_local`, the
same poses as ``nanoswarm run`` in lockstep): the paper's mission (3 UAVs, ``two_rooms``,
180 s, seeds 0-2) and two HouseExpo plans (4 UAVs, 240 s, seed 0). Per mission it keeps the
final coverage, t50 and t90, the distance flown per UAV, the contacts, the bytes each UAV
put on the air per second (the radio medium's count), the SLAM's ATE (only where the
onboard sends a SLAM map: a random walk's pose is the flow deck's) and the coverage series;
it draws coverage against time, one panel per world, into ``--plot`` (docs/compare.png).
``make bench`` runs it through `bench.run` (``compare`` in results.json, rendered by
`bench.render`); on your own world::

    python -m bench.compare --world my_flat.json --agents 4 --duration 240 --seeds 0-2 \\
        --onboard paper frontier mypkg.explore:MyOnboard --plot my_compare.png
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
PLANS = HERE.parent / "tests" / "data" / "worlds" / "houseexpo"
PLOT = HERE.parent / "docs" / "compare.png"
ONBOARDS = ("paper", "frontier", "random_walk")
SERIES_EVERY_S = 5.0  # the coverage series kept for the plot


@dataclass(frozen=True)
class Case:
    """A world flown by every onboard: its swarm, its duration and its seeds."""

    world: str
    agents: int
    duration_s: float
    seeds: tuple[int, ...]

    @property
    def label(self) -> str:
        return f"{Path(self.world).stem}, {self.agents} UAVs, {self.duration_s:g} s"


CASES = (
    Case("two_rooms", 3, 180.0, (0, 1, 2)),
    Case(str(PLANS / "houseexpo_4debe413.json"), 4, 240.0, (0,)),
    Case(str(PLANS / "houseexpo_604846b5.json"), 4, 240.0, (0,)),
)


def fly(onboard: str, case: Case, seed: int) -> dict[str, Any]:
    """One mission of ``onboard`` in this process: its figures."""
    from agent.interface import OnboardConfig
    from agent.loader import OnboardChoice
    from deploy.local import fly_local
    from protocol.messages import MAX_MAP_SIDE
    from world.worldfile import load_world

    w = load_world(case.world)
    config = OnboardConfig(map_size=min(w.map_cells_needed(case.agents), MAX_MAP_SIDE))
    t0 = time.process_time()
    run = fly_local(
        w, case.agents, seed, case.duration_s, agent_params=config, onboard=OnboardChoice(onboard)
    )
    s = run.summary
    agents = s["per_agent"]
    mapped = [a["ate_rmse_m"] for a in agents if a["map_precision"] is not None]
    on_air = float(run.sim.medium.bytes_by_uav.sum())
    cov = s["coverage"]
    return {
        "onboard": onboard,
        "world": Path(case.world).stem,
        "case": case.label,
        "seed": seed,
        "cpu_s": round(time.process_time() - t0, 2),
        "coverage": cov["final"],
        "t50_s": cov["t50_s"],
        "t90_s": cov["t90_s"],
        "distance_m_per_uav": round(statistics.fmean(a["distance_m"] for a in agents), 2),
        "wall_contacts": s["safety"]["wall_contacts"],
        "uav_contacts": s["safety"]["uav_contacts"],
        "radio_bytes_per_s_per_uav": round(on_air / case.agents / max(s["sim_seconds"], 1e-9), 1),
        "slam_ate_m_median": round(statistics.median(mapped), 4) if mapped else None,
        "failed_agents": sum(a["error"] is not None for a in agents),
        "series": [[t, c] for t, c in cov["series"] if _on_grid(t)],
    }


def _on_grid(t: float) -> bool:
    k = t / SERIES_EVERY_S
    return abs(k - round(k)) < 1e-6


def fly_all(onboards: tuple[str, ...], cases: tuple[Case, ...], jobs: int) -> list[dict[str, Any]]:
    """Every onboard on every case and seed, ``jobs`` missions at a time."""
    work = [(o, c, s) for c in cases for s in c.seeds for o in onboards]
    if jobs <= 1:
        return [fly(*w) for w in work]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(fly, *w) for w in work]
        return [f.result() for f in futures]


def rows(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (case, onboard): the means over its seeds (contacts summed)."""
    out = []
    keys = list(dict.fromkeys((r["case"], r["onboard"]) for r in runs))
    for case, onboard in keys:
        mine = [r for r in runs if r["case"] == case and r["onboard"] == onboard]
        row: dict[str, Any] = {"case": case, "onboard": onboard, "seeds": len(mine)}
        for k in ("coverage", "t50_s", "t90_s", "distance_m_per_uav"):
            row[k] = _mean([r[k] for r in mine])
        row["radio_bytes_per_s_per_uav"] = _mean([r["radio_bytes_per_s_per_uav"] for r in mine])
        row["slam_ate_m_median"] = _mean([r["slam_ate_m_median"] for r in mine])
        row["reached_t90"] = sum(r["t90_s"] is not None for r in mine)
        for k in ("wall_contacts", "uav_contacts", "failed_agents"):
            row[k] = sum(r[k] for r in mine)
        out.append(row)
    return out


def _mean(values: list[Any]) -> float | None:
    xs = [float(v) for v in values if v is not None]
    return round(statistics.fmean(xs), 4) if xs else None


def plot(runs: list[dict[str, Any]], path: Path) -> None:
    """Coverage against time, one panel per case, one line per onboard (mean over seeds,
    the band between the lowest and the highest)."""
    import numpy as np
    from matplotlib.figure import Figure

    cases = list(dict.fromkeys(r["case"] for r in runs))
    onboards = list(dict.fromkeys(r["onboard"] for r in runs))
    fig = Figure(figsize=(4.2 * len(cases), 3.4), constrained_layout=True)
    axes = fig.subplots(1, len(cases), squeeze=False)[0]
    for ax, case in zip(axes, cases, strict=True):
        for k, onboard in enumerate(onboards):
            series = [r["series"] for r in runs if r["case"] == case and r["onboard"] == onboard]
            n = min(len(s) for s in series)
            t = np.array([p[0] for p in series[0][:n]])
            c = np.array([[p[1] for p in s[:n]] for s in series]) * 100.0
            colour = f"C{k}"
            ax.plot(t, c.mean(axis=0), color=colour, label=onboard)
            if len(series) > 1:
                ax.fill_between(t, c.min(axis=0), c.max(axis=0), color=colour, alpha=0.2)
        ax.set_title(case, fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("coverage [%]")
    axes[0].legend(loc="lower right", fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def run(
    onboards: tuple[str, ...] = ONBOARDS,
    cases: tuple[Case, ...] = CASES,
    jobs: int | None = None,
    plot_path: Path | None = PLOT,
) -> dict[str, Any]:
    """``make bench``'s part: every mission's figures, the table's rows, the plot's path."""
    runs = fly_all(onboards, cases, jobs or os.cpu_count() or 1)
    if plot_path is not None:
        plot(runs, plot_path)
    return {
        "rows": rows(runs),
        "runs": runs,
        "plot": str(plot_path.relative_to(HERE.parent)) if plot_path is not None else None,
    }


def _seeds(text: str) -> tuple[int, ...]:
    out: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        out.extend(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    return tuple(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.compare", description=__doc__)
    ap.add_argument("--onboard", nargs="+", default=list(ONBOARDS), help="the onboards")
    ap.add_argument("--world", default=None, help="one world (a name or a file) instead")
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--seeds", type=_seeds, default=(0,), help="e.g. 0-2 or 0,3")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--plot", type=Path, default=None, help="the plot (default: none)")
    a = ap.parse_args(argv)
    cases = CASES if a.world is None else (Case(a.world, a.agents, a.duration, a.seeds),)
    plot_path = a.plot.resolve() if a.plot is not None else None
    runs = fly_all(tuple(a.onboard), cases, a.jobs)
    if plot_path is not None:
        plot(runs, plot_path)
    from bench.render_compare import compare_table, winners

    table = {"compare": {"rows": rows(runs)}}
    print("\n".join([*compare_table(table), "", *winners(table)]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``make bench``'s exploration sweeps: buildings nobody tuned for, flown in process.

Three sets, each with the flown parameters (`bench.sweep`, one mission per core):

- ``offices``: the 30 generated offices of ``bench.sweep``'s ``offices`` preset (plan seeds
  0-29, areas evenly from 60 to 120 m², `world.generate`), 4 UAVs, 240 s, seed 0;
- ``offices_largest_480s``: the ten largest of those offices (101-120 m²) flown twice as long,
  480 s: whether exploration finishes there, given the time;
- ``houses``: the ten HouseExpo plans of ``tests/data/worlds/houseexpo``, 4 UAVs, 600 s,
  seeds 0-2.

Each keeps `bench.sweep.summarise`'s figures: coverage (the share of the free space reachable
from the first start), t50 and t90, the runs that ended with unseen regions left, contacts
and the closest pair, and the SLAM's ATE. ``bench.render`` writes them into
docs/benchmarks.md and a README row.
"""

from __future__ import annotations

import os
import sys
from typing import Any

from bench.sweep import OFFICE_SEEDS, house_plans, office_plans, summarise, sweep

#: how many of the largest offices fly the long set
LARGEST_OFFICES = 10


def largest_office_plans() -> list[str]:
    """The ``LARGEST_OFFICES`` largest plans of `bench.sweep.office_plans`."""
    return office_plans()[-LARGEST_OFFICES:]


SETS = {
    "offices": (office_plans, 4, 240.0, [0]),
    "offices_largest_480s": (largest_office_plans, 4, 480.0, [0]),
    "houses": (house_plans, 4, 600.0, [0, 1, 2]),
}


def run() -> dict[str, Any]:
    jobs = max(1, min(2, os.cpu_count() or 1))
    out: dict[str, Any] = {
        "office_plan_seeds": f"{OFFICE_SEEDS.start}-{OFFICE_SEEDS.stop - 1}",
    }
    for name, (plans, agents, duration, seeds) in SETS.items():
        runs = list(sweep(plans(), agents, duration, seeds, jobs))
        out[name] = summarise(runs)
        out[name]["runs"] = [
            {k: r[k] for k in ("world", "seed", "coverage", "unseen_regions", "uav_contacts")}
            for r in runs
        ]
        print(f"explore_sweep: {name}: {out[name]['coverage_mean']}", file=sys.stderr)
    return out

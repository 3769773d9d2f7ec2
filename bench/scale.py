"""Scale: real-time factor and agent memory against the number of UAVs (``make bench``).

Missions on the ``warehouse`` world, and 100 UAVs on ``depot``, through the CLI (start-up
included), with the paper's 100 × 100 agent maps so that the cost per agent stays the
paper's; agents' resident memory is sampled from /proc while they fly.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from bench.procs import comm, pids_with, pss_mb, rss_mb
from deploy.forkserver import SERVER_NAME

COUNTS = (3, 8, 16, 32, 64)
DURATION_S = 30.0


PSS_EVERY = 5  # RSS samples per PSS sample: smaps_rollup of 64 agents costs ~70 ms of CPU


def _rss_sampler(marker: str, stop: threading.Event, out: list[float], pss: list[float]) -> None:
    k = 0
    while not stop.wait(1.0):
        for pid in pids_with(marker, "agent.process"):
            if comm(pid) == SERVER_NAME:  # the fork server shares the agents' command line
                continue
            mb = rss_mb(pid)
            if mb is not None:
                out.append(mb)
            p = pss_mb(pid) if k % PSS_EVERY == 0 else None
            if p is not None:
                pss.append(p)
        k += 1


def mission(n: int, world: str = "warehouse", duration: float = DURATION_S) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "deploy.cli",
                "run",
                "--quiet",
                "--world",
                world,
                "--agents",
                str(n),
                "--duration",
                str(duration),
                "--map-size",
                "100",
                "--known-starts",  # spread over the plan: see agent.swarm.Swarm.layout_prior
                "--out",
                tmp,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        rss: list[float] = []
        pss: list[float] = []
        stop = threading.Event()
        sampler = threading.Thread(target=_rss_sampler, args=(f"--run r{proc.pid}", stop, rss, pss))
        sampler.start()
        try:
            code = proc.wait(timeout=1800)
        finally:
            stop.set()
            sampler.join()
        wall = time.monotonic() - t0
        s = json.loads((Path(tmp) / "summary.json").read_text()) if code == 0 else {}
    return {
        "agents": n,
        "exit_status": code,
        "realtime_factor": round(duration / wall, 3),
        "agent_rss_mb_max": round(max(rss), 1) if rss else float("nan"),
        "agent_rss_mb_mean": round(sum(rss) / len(rss), 1) if rss else float("nan"),
        "agent_pss_mb_max": round(max(pss), 1) if pss else float("nan"),
        "agent_pss_mb_mean": round(sum(pss) / len(pss), 1) if pss else float("nan"),
        "wall_phases": s.get("wall_phases"),
        "coverage": s.get("coverage", {}).get("final", float("nan")),
        "wall_contacts": s.get("safety", {}).get("wall_contacts", -1),
        "uav_contacts": s.get("safety", {}).get("uav_contacts", -1),
        # how well the swarm places its members: aliases in warehouse's aisles show here
        "icp_pairs": len(s.get("icp", {}).get("pairs", [])),
        "icp_trans_err_m_median": s.get("icp", {}).get("trans_err_m_median"),
    }


#: the largest swarm, on a plan with room for it (25 × 25 m, 120 starts), and its result's key
LARGEST = (100, "depot")
LARGEST_KEY = f"{LARGEST[1]}_{LARGEST[0]}_30s"


def run() -> dict[str, object]:
    return {"warehouse_30s": [mission(n) for n in COUNTS], LARGEST_KEY: mission(*LARGEST)}


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))

"""Interleaved A/B of two source trees through the real CLI: is a change faster?

This machine's speed moves by up to 2x within an hour, so two runs minutes apart say little.
This flies the same mission from tree A and tree B in turn (A B, B A, A B, ...), each with
``PYTHONPATH`` set to its tree, and compares adjacent pairs: the CPU of all the run's
processes (``getrusage`` of the children, waited for) and the mission phase's wall time::

    git worktree add /tmp/base HEAD~1
    python -m bench.ab /tmp/base . --pairs 5
    python -m bench.ab /tmp/base . --pairs 3 -- --world warehouse --agents 64 --duration 30 \\
        --map-size 100 --known-starts

Arguments after ``--`` go to ``nanoswarm run`` (default: the paper mission, seed 0). Pairs
of the paper mission spread by about 15 %: an effect of a few per cent needs many of them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

PAPER = ["--world", "two_rooms", "--agents", "3", "--duration", "180", "--seed", "0"]
RUN_TIMEOUT_S = 1800.0


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def fly(tree: Path, run_args: list[str], out: Path) -> dict[str, Any]:
    """One ``nanoswarm run`` with ``tree`` first on the path: its figures and its CPU [s]."""
    shutil.rmtree(out, ignore_errors=True)
    env = dict(os.environ, PYTHONPATH=str(tree))
    cli = [sys.executable, "-m", "deploy.cli", "run", *run_args, "--out", str(out.resolve())]
    before = _children_cpu_s()
    proc = subprocess.run(
        cli,
        env=env,
        # `-m` puts the working folder first on the path, before PYTHONPATH: run in the tree
        cwd=tree,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        timeout=RUN_TIMEOUT_S,
        check=False,
    )
    cpu = _children_cpu_s() - before
    if proc.returncode != 0:
        raise SystemExit(f"bench.ab: {tree}: nanoswarm run exited {proc.returncode}: {proc.stderr}")
    s = json.loads((out / "summary.json").read_text())
    return {
        "realtime_factor": s["realtime_factor"],
        "mission_s": s["wall_phases"]["mission_s"],
        "cpu_s": round(cpu, 2),
        "coverage": s["coverage"]["final"],
    }


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    run_args = PAPER
    if "--" in argv:
        cut = argv.index("--")
        argv, run_args = argv[:cut], argv[cut + 1 :]
    p = argparse.ArgumentParser(prog="python -m bench.ab", description=__doc__.split("\n")[0])
    p.add_argument("a", type=Path, help="tree A (a checkout of the project)")
    p.add_argument("b", type=Path, help="tree B")
    p.add_argument("--pairs", type=int, default=5)
    args = p.parse_args(argv)
    trees = [args.a.resolve(), args.b.resolve()]
    for t in trees:
        if not (t / "deploy" / "cli.py").is_file():
            p.error(f"{t}: not a nanoswarm tree (no deploy/cli.py)")
    if args.pairs < 1:
        p.error("--pairs must be at least 1")
    runs: dict[int, list[dict[str, Any]]] = {0: [], 1: []}
    with tempfile.TemporaryDirectory(prefix="nanoswarm-ab-") as tmp:
        for k in range(args.pairs):
            for v in (0, 1) if k % 2 == 0 else (1, 0):
                r = fly(trees[v], run_args, Path(tmp) / "out")
                runs[v].append(r)
                print("AB"[v], json.dumps(r), flush=True)
    for v in (0, 1):
        med = {key: statistics.median(r[key] for r in runs[v]) for key in runs[v][0]}
        print(f"{'AB'[v]} {trees[v]}: median {json.dumps(med)}")
    for key in ("cpu_s", "mission_s"):
        ratios = [b[key] / a[key] for a, b in zip(runs[0], runs[1], strict=True)]
        print(
            f"{key} B/A per pair {[round(x, 3) for x in ratios]}, "
            f"median {statistics.median(ratios):.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

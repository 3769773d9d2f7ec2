"""Whole cflib scripts (``tests/cflib_scripts``, written as a user writes one) run against
``nanoswarm crazyflies`` in their own processes, the URI in ``CFLIB_URI``: their exit codes,
what they print, and the true path in truth.csv."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import REPO, child_env
from tests.test_crazyflies import Server, serving

SCRIPTS = REPO / "tests" / "cflib_scripts"
COUNT = 3
SCRIPT_TIMEOUT_S = 60.0


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving(tmp_path_factory.mktemp("scripts"), COUNT) as s:
        yield s


def run_script(uri: str, name: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = child_env()
    env["CFLIB_URI"] = uri
    return subprocess.run(
        [sys.executable, str(SCRIPTS / name), *args],
        cwd=SCRIPTS,
        env=env,
        capture_output=True,
        text=True,
        timeout=SCRIPT_TIMEOUT_S,
    )


def highest(rows: list[dict[str, Any]], after_s: float) -> float:
    """The highest true z [m] flown after ``after_s`` [s]."""
    return max((r["z"] for r in rows if r["t"] > after_s), default=0.0)


def end_of(server: Server, uav: int) -> float:
    """The time [s] of truth.csv's latest row of ``uav`` (flushed five times a second, so
    at most 0.2 s behind the script that just ended: less than its connection takes)."""
    rows = server.truth(uav)
    return rows[-1]["t"] if rows else 0.0


def on_the_floor(server: Server, uav: int, timeout_s: float = 3.0) -> list[dict[str, Any]]:
    """The rows of ``uav`` once its latest is on the floor (a UAV whose motors were just
    cut falls for a moment, and truth.csv is flushed five times a second), or at the
    timeout."""
    deadline = time.monotonic() + timeout_s
    rows = server.truth(uav)
    while not (rows and rows[-1]["z"] <= 0.0) and time.monotonic() < deadline:
        time.sleep(0.05)
        rows = server.truth(uav)
    return rows


def test_that_an_armed_motion_commander_hover_reaches_its_height(server: Server) -> None:
    r = run_script(server.uris[0], "arm_and_hover.py")
    assert r.returncode == 0, r.stderr
    rows = on_the_floor(server, 0)
    assert highest(rows, 0.0) == pytest.approx(0.4, abs=0.02)
    assert rows[-1]["z"] == pytest.approx(0.0, abs=1e-6)  # landed


def test_that_after_a_script_the_high_level_flies_only_after_notify_setpoint_stop(
    server: Server,
) -> None:
    first = run_script(server.uris[1], "high_level_hop.py")
    assert first.returncode == 0, first.stderr
    t1 = end_of(server, 1)
    # cflib's close_link sent a zero RPYT setpoint: the link keeps the priority
    second = run_script(server.uris[1], "high_level_hop.py")
    assert second.returncode == 0, second.stderr
    t2 = end_of(server, 1)
    third = run_script(server.uris[1], "high_level_hop.py", "--notify")
    assert third.returncode == 0, third.stderr
    rows = server.truth_until(1, end_of(server, 1))
    flown = [
        max((r["z"] for r in rows if lo < r["t"] <= hi), default=0.0)
        for lo, hi in ((0.0, t1), (t1, t2), (t2, rows[-1]["t"]))
    ]
    assert flown[0] == pytest.approx(0.5, abs=0.03)
    assert flown[1] < 0.01
    assert flown[2] == pytest.approx(0.5, abs=0.03)
    printed = [float(p.stdout.split()[-1]) for p in (first, second, third)]
    assert printed[0] == pytest.approx(0.5, abs=0.05) and printed[1] < 0.01
    assert printed[2] == pytest.approx(0.5, abs=0.05)


def test_that_the_led_rings_effect_is_stored_as_a_persistent_parameter(server: Server) -> None:
    r = run_script(server.uris[2], "store_ring_effect.py")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ring.effect: stored True, default 6, stored value 10" in r.stdout


def test_that_the_summary_counts_the_arming_request_as_handled(server: Server) -> None:
    server.proc.send_signal(signal.SIGINT)
    _, err = server.proc.communicate(timeout=60.0)
    assert server.proc.returncode == 0, err
    s = json.loads((server.out / "summary.json").read_text())
    by_uav = {u["uav"]: u for u in s["uavs"]}
    assert by_uav[0]["counters"]["arming_requests"] == 1
    assert s["unhandled_packets"] == 0
    stored = json.loads((Path(server.out) / "persistent.json").read_text())
    assert stored["2"] == {"ring.effect": 10.0}

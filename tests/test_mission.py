"""End to end: the launcher flies real processes over Zenoh on loopback."""

from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path
from typing import Any

import pytest

from agent.onboard import TELEMETRY_EVERY, TELEMETRY_MAP_EVERY
from tests.conftest import child_env, nanoswarm_cmd, processes_with, read_until, run_cli

TOP_KEYS = {
    "world",
    "agents",
    "seed",
    "sim_seconds",
    "wall_seconds",
    "realtime_factor",
    "coverage",
    "per_agent",
    "icp",
    "radio",
    "safety",
}
AGENT_KEYS = {
    "id",
    "alive_at_end",
    "distance_m",
    "ate_rmse_m",
    "odometry_ate_rmse_m",
    "map_precision",
    "map_wall_coverage",
    "radio_packets_sent",
    "radio_bytes_sent",
    "radio_packets_received",
    "state_bytes",
}


def assert_complete(s: dict[str, Any], agents: int) -> None:
    assert s.keys() >= TOP_KEYS
    assert {"final", "t50_s", "t90_s", "series"} <= s["coverage"].keys()
    assert {"pairs", "trans_err_m_median", "rot_err_deg_median"} <= s["icp"].keys()
    assert {
        "packets_sent",
        "packets_delivered",
        "packets_dropped",
        "oversize_dropped",
        "max_bytes_per_s_per_agent",
    } <= s["radio"].keys()
    assert {"wall_contacts", "uav_contacts", "uav_min_distance_m"} <= s["safety"].keys()
    assert len(s["per_agent"]) == agents
    for a in s["per_agent"]:
        assert a.keys() >= AGENT_KEYS


@pytest.fixture(scope="module")
def mission_60s(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[subprocess.CompletedProcess[str], dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("m60")
    proc = run_cli(
        [
            "--world",
            "two_rooms",
            "--agents",
            "3",
            "--duration",
            "60",
            "--seed",
            "1",
            "--out",
            str(out),
        ]
    )
    return proc, json.loads((out / "summary.json").read_text()), out


def test_that_a_three_agent_mission_runs_to_its_end_with_everyone_alive(mission_60s: Any) -> None:
    proc, s, _ = mission_60s
    assert proc.returncode == 0, proc.stderr
    assert_complete(s, 3)
    assert s["sim_seconds"] == pytest.approx(60.0)
    assert all(a["alive_at_end"] for a in s["per_agent"])
    assert all(a["distance_m"] > 1.0 for a in s["per_agent"])  # they fly after the sync phase


def test_that_the_summary_says_where_the_wall_time_went(mission_60s: Any) -> None:
    _, s, _ = mission_60s
    ph = s["wall_phases"]
    assert set(ph) == {"startup_s", "mission_s", "shutdown_s"}
    assert all(v > 0.0 for v in ph.values())
    assert sum(ph.values()) == pytest.approx(s["wall_seconds"], abs=0.01)


def test_that_the_summary_says_what_was_run(mission_60s: Any) -> None:
    from deploy.summary import software_version

    proc, s, _ = mission_60s
    assert "coverage final" in proc.stderr  # --quiet keeps the results table
    assert s["software_version"] == software_version()
    assert (s["world"], s["agents"], s["seed"], s["interrupted"]) == ("two_rooms", 3, 1, False)
    assert s["options"] == {
        "duration_s": 60.0,
        "speed": 0.0,
        "loss": 0.0,
        "flow_drift": 1.0,
        "map_size": 100,
        "known_starts": False,
        "viewer": False,
        "faults_file": None,
        "faults_sha256": None,
    }
    radio = s["radio"]
    assert radio["packets_delivered"] > radio["packets_sent"]  # broadcast: several receivers
    ratio = radio["packets_delivered"] / radio["packets_sent"]
    assert radio["deliveries_per_packet"] == pytest.approx(ratio, abs=5e-4)


def test_that_the_mission_touches_no_wall(mission_60s: Any) -> None:
    _, s, _ = mission_60s
    assert s["safety"]["wall_contacts"] == 0


def test_that_coverage_grows_and_is_a_share_of_free_space(mission_60s: Any) -> None:
    _, s, _ = mission_60s
    series = s["coverage"]["series"]
    fractions = [f for _, f in series]
    assert fractions == sorted(fractions)
    assert 0.2 < s["coverage"]["final"] <= 1.0
    assert series[-1][0] == pytest.approx(60.0)


def _log_tails(out: Path) -> str:
    return "\n".join(
        f"{f.name}: {f.read_text().strip().splitlines()[-1:]}"
        for f in sorted((out / "logs").glob("*.log"))
        if f.read_text().strip()
    )


def test_that_the_same_seed_gives_the_same_summary(tmp_path: Path) -> None:
    summaries = []
    for k in range(2):
        out = tmp_path / f"s{k}"
        proc = run_cli(["--duration", "20", "--seed", "4", "--out", str(out)])
        assert proc.returncode == 0, proc.stderr
        s = json.loads((out / "summary.json").read_text())
        # lockstep: every answer arrived and every pose reached the monitor (ticks 0..200:
        # a pose every other tick, and one with the maps each second, staggered by id), else
        # the comparison below is of two different runs
        got = [(a["missed_setpoints"], a["pose_samples"]) for a in s["per_agent"]]
        due = [
            sum(t % TELEMETRY_EVERY == 0 or (t + i) % TELEMETRY_MAP_EVERY == 0 for t in range(201))
            for i in range(3)
        ]
        assert got == [(0, d) for d in due], _log_tails(out)
        # and the monitor had every agent's last pose when the world ended (none waited for)
        assert "gave up waiting" not in (out / "logs" / "monitor.log").read_text()
        for key in ("wall_seconds", "realtime_factor", "wall_phases"):
            s.pop(key)
        summaries.append(s)
    differ = {k for k in summaries[0] if summaries[0][k] != summaries[1][k]}
    assert not differ, (
        {k: (summaries[0][k], summaries[1][k]) for k in differ if k != "per_agent"},
        [
            {k: (a[k], b[k]) for k in a if a[k] != b[k]}
            for a, b in zip(summaries[0]["per_agent"], summaries[1]["per_agent"], strict=True)
        ],
        _log_tails(tmp_path / "s0"),
        _log_tails(tmp_path / "s1"),
    )


def test_that_sigint_leaves_a_summary_and_no_process_behind(tmp_path: Path) -> None:
    out = tmp_path / "int"
    with subprocess.Popen(
        [*nanoswarm_cmd(), "run", "--duration", "600", "--speed", "1", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=child_env(),
    ) as proc:
        marker = f"--run r{proc.pid}"
        code = _interrupt_when_flying(proc)
    assert code == 130
    s = json.loads((out / "summary.json").read_text())
    assert_complete(s, 3)
    assert s["sim_seconds"] > 0 and s["interrupted"] is True
    assert processes_with(marker) == {}


def _interrupt_when_flying(proc: subprocess.Popen[bytes]) -> int:
    try:
        # readiness: the launcher's line once the world steps
        assert proc.stderr is not None
        seen = read_until(proc.stderr, b"mission started")
        assert b"mission started" in seen, seen
        proc.send_signal(signal.SIGINT)
        return proc.wait(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_that_the_run_leaves_a_recording_and_a_report_with_every_agent(mission_60s: Any) -> None:
    from rerun.chunk import RrdReader

    _, _, out = mission_60s
    paths = {
        c.entity_path.lstrip("/") for c in RrdReader(out / "recording.rrd").stream().to_chunks()
    }
    for i in range(3):
        assert f"world/uav/{i}" in paths
        assert f"agent/{i}/map" in paths
        assert f"agent/{i}/pose" in paths
    assert (out / "report.png").stat().st_size > 20_000


def test_that_every_agent_hears_the_others_and_places_them(mission_60s: Any) -> None:
    _, s, _ = mission_60s
    for a in s["per_agent"]:
        assert a["radio_packets_sent"] > 500
        assert a["radio_packets_received"] > 500
    assert s["radio"]["packets_delivered"] > 0
    # every ordered pair, each within the mission's per-pair bound (3.1 cm and 0.7 deg at most
    # on this seed)
    pairs = {(p["i"], p["j"]): p for p in s["icp"]["pairs"]}
    assert set(pairs) == {(i, j) for i in range(3) for j in range(3) if i != j}
    for p in pairs.values():
        assert p["trans_err_m"] <= 0.10, p
        assert p["rot_err_deg"] <= 2.0, p

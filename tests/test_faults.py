"""Fault injection: the schedule parser, the radio faults, sensor dropout, and missions under
every fault kind end to end (kill, restart, freeze, partition, blackout, burst, loss sweep,
SIGINT during a freeze)."""

from __future__ import annotations

import json
import math
import signal
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from protocol.messages import NO_RETURN_MM
from tests.conftest import child_env, nanoswarm_cmd, processes_with, read_until, run_cli
from world.faults import FaultError, FaultSchedule, RadioFaults, load_faults, parse_faults
from world.sim import Simulation
from world.worldfile import load_world


def write(tmp_path: Path, obj: Any, name: str = "faults.json") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(obj))
    return p


# --- the schedule -----------------------------------------------------------------------


def test_that_a_schedule_of_every_kind_parses_with_windows_defaulting_to_the_whole_run(
    tmp_path: Path,
) -> None:
    path = write(
        tmp_path,
        {
            "faults": [
                {"kind": "loss", "p": 0.3, "agents": [0, 2]},
                {"kind": "burst", "p_enter": 0.05, "p_exit": 0.2, "start_s": 10},
                {"kind": "partition", "groups": [[0], [1, 2]], "start_s": 5, "end_s": 9},
                {"kind": "blackout", "start_s": 1, "end_s": 2},
                {"kind": "kill", "agent": 1, "at_s": 60},
                {"kind": "restart", "agent": 1, "at_s": 90},
                {"kind": "freeze", "agent": 2, "at_s": 30, "for_s": 5},
                {"kind": "sensor_dropout", "agent": 0, "comment": "deck unplugged"},
            ]
        },
    )
    s = load_faults(path, n_agents=3)
    assert [f.kind for f in s.faults][:4] == ["loss", "burst", "partition", "blackout"]
    loss, burst = s.faults[0], s.faults[1]
    assert (loss.start_s, loss.end_s, loss.agents) == (0.0, math.inf, (0, 2))
    assert (burst.start_s, burst.end_s, burst.p_bad) == (10.0, math.inf, 1.0)
    freeze = s.faults[6]
    assert (freeze.start_s, freeze.end_s) == (30.0, 35.0)
    assert [f.kind for f in s.process] == ["freeze", "kill", "restart"]
    assert s.restarts_of(1) == [90.0]
    assert s.describe()[0]["end_s"] is None


@pytest.mark.parametrize(
    ("entry", "needle"),
    [
        ({"kind": "lost", "p": 0.1}, "unknown kind"),
        ({"kind": "loss"}, "missing 'p'"),
        ({"kind": "loss", "p": 1.5}, "p must be in [0, 1]"),
        ({"kind": "loss", "p": True}, "finite number"),
        ({"kind": "loss", "p": 0.1, "start": 3}, "unknown key 'start'"),
        ({"kind": "loss", "p": 0.1, "start_s": 5, "end_s": 5}, "must be after"),
        ({"kind": "burst", "p_enter": 0.0, "p_exit": 0.2}, "p_enter must be in (0, 1]"),
        ({"kind": "partition", "groups": [[0, 1], [1, 2]]}, "in two groups"),
        ({"kind": "partition", "groups": []}, "non-empty"),
        ({"kind": "kill", "agent": -1, "at_s": 3}, "agent id"),
        ({"kind": "kill", "agent": 7, "at_s": 3}, "agent 7 does not exist"),
        ({"kind": "freeze", "agent": 1, "at_s": 3, "for_s": 0}, "for_s must be positive"),
        ({"kind": "restart", "agent": 1, "at_s": -2}, "at_s must be >= 0"),
        ("loss", "expected an object"),
    ],
)
def test_that_a_malformed_entry_names_the_file_and_its_index(
    tmp_path: Path, entry: Any, needle: str
) -> None:
    path = write(tmp_path, {"faults": [{"kind": "blackout"}, entry]})
    with pytest.raises(FaultError) as err:
        load_faults(path, n_agents=3)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: faults[1]")
    assert needle in msg


def test_that_a_file_that_is_not_a_schedule_is_rejected_with_its_name(tmp_path: Path) -> None:
    for text in ("{not json", "[]", '{"faults": 3}', '{"faults": [], "extra": 1}'):
        p = tmp_path / "f.json"
        p.write_text(text)
        with pytest.raises(FaultError, match=str(p)):
            load_faults(p)


def test_that_the_cli_exits_2_on_a_malformed_schedule_naming_the_entry(tmp_path: Path) -> None:
    path = write(tmp_path, {"faults": [{"kind": "loss", "p": 0.1}, {"kind": "freeze"}]})
    proc = run_cli(["--faults", str(path), "--duration", "5", "--out", str(tmp_path / "o")])
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "faults[1] (freeze)" in lines[0] and "missing 'agent'" in lines[0]
    assert not (tmp_path / "o" / "summary.json").exists()


# --- radio faults and sensor dropout ------------------------------------------------------


def radio(obj: dict[str, Any], n: int = 3, seed: int = 0) -> RadioFaults:
    s = parse_faults({"faults": [obj]})
    return RadioFaults(s.radio, n, 0.1, np.random.default_rng(seed))


def test_that_blackout_partition_and_loss_set_the_link_loss_inside_their_window() -> None:
    b = radio({"kind": "blackout", "start_s": 1.0, "end_s": 2.0})
    assert b.extra_loss(0, 1, 9) == 0.0
    assert b.extra_loss(0, 1, 10) == 1.0 and b.extra_loss(2, 0, 19) == 1.0
    assert b.extra_loss(0, 1, 20) == 0.0
    p = radio({"kind": "partition", "groups": [[0], [1, 2]]})
    assert p.extra_loss(0, 1, 0) == 1.0 and p.extra_loss(2, 0, 0) == 1.0
    assert p.extra_loss(1, 2, 0) == 0.0
    lone = radio({"kind": "partition", "groups": [[0, 1]]})
    assert lone.extra_loss(0, 1, 0) == 0.0 and lone.extra_loss(2, 1, 0) == 1.0
    loss = radio({"kind": "loss", "p": 0.3, "agents": [2]})
    assert loss.extra_loss(0, 2, 0) == pytest.approx(0.3)
    assert loss.extra_loss(2, 1, 0) == pytest.approx(0.3)
    assert loss.extra_loss(0, 1, 0) == 0.0


def test_that_gilbert_elliott_bursts_lose_the_stationary_share_in_runs() -> None:
    p_enter, p_exit = 0.05, 0.2
    g = radio({"kind": "burst", "p_enter": p_enter, "p_exit": p_exit}, n=2, seed=3)
    bad = np.array([g.extra_loss(0, 1, k) for k in range(20000)]) == 1.0
    share = p_enter / (p_enter + p_exit)  # 0.2
    assert bad.mean() == pytest.approx(share, abs=0.03)
    starts = np.count_nonzero(bad[1:] & ~bad[:-1])
    mean_run = bad.sum() / max(starts, 1)
    assert mean_run == pytest.approx(1.0 / p_exit, rel=0.15)  # bursts of 5 ticks on average
    again = radio({"kind": "burst", "p_enter": p_enter, "p_exit": p_exit}, n=2, seed=3)
    assert np.array_equal(bad, np.array([again.extra_loss(0, 1, k) for k in range(20000)]) == 1.0)


def test_that_sensor_dropout_reports_no_return_for_that_agent_in_its_window() -> None:
    world = load_world("two_rooms")
    sched = parse_faults(
        {"faults": [{"kind": "sensor_dropout", "agent": 1, "start_s": 0.5, "end_s": 1.0}]}
    )
    sim = Simulation(world, 3, 0, faults=sched)
    for tick in range(15):
        r = sim.sense()
        out = np.all(r.ranges_mm[:, :5] == NO_RETURN_MM, axis=1)
        assert out[1] == (5 <= tick < 10)
        assert not out[0] and not out[2]
        assert r.ranges_mm[1, 5] < NO_RETURN_MM  # the flow deck's down beam still works
        sim.step()


def test_that_a_schedule_without_radio_faults_leaves_the_run_unchanged() -> None:
    world = load_world("two_rooms")
    a = Simulation(world, 2, 5)
    b = Simulation(world, 2, 5, faults=FaultSchedule())
    for _ in range(20):
        ra, rb = a.sense(), b.sense()
        assert np.array_equal(ra.ranges_mm, rb.ranges_mm)
        a.step()
        b.step()


# --- missions ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def process_faults_mission(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("pf")
    path = write(
        tmp,
        {
            "faults": [
                {"kind": "freeze", "agent": 2, "at_s": 6, "for_s": 4},
                {"kind": "kill", "agent": 1, "at_s": 8},
                {"kind": "restart", "agent": 1, "at_s": 12},
                {"kind": "partition", "groups": [[0, 1], [2]], "start_s": 14, "end_s": 18},
                {"kind": "blackout", "start_s": 20, "end_s": 23},
                {"kind": "burst", "p_enter": 0.05, "p_exit": 0.3, "start_s": 23},
                {"kind": "sensor_dropout", "agent": 0, "start_s": 3, "end_s": 5},
            ]
        },
    )
    out = tmp / "out"
    # 240 s: after the freeze and the restart (wall-clock faults) the lockstep mission must
    # still run long enough in wall time to re-admit them (a reconnection takes about a
    # second; 120 s of a 3-UAV mission can take under 4 s of wall time)
    mission = ["--duration", "240", "--seed", "2", "--out", str(out)]
    proc = run_cli(["--faults", str(path), *mission])
    assert proc.returncode == 0, proc.stderr
    s: dict[str, Any] = json.loads((out / "summary.json").read_text())
    s["_logs"] = sorted(p.name for p in (out / "logs").iterdir())
    return s


def test_that_the_world_drops_a_dead_or_frozen_agent_within_about_a_second(
    process_faults_mission: dict[str, Any],
) -> None:
    proc = {r["kind"]: r for r in process_faults_mission["faults"]["process"]}
    for kind in ("freeze", "kill"):
        assert proc[kind]["applied_at_s"] == pytest.approx(proc[kind]["at_s"], abs=0.3)
        assert proc[kind]["detection_latency_s"] is not None
        assert proc[kind]["detection_latency_s"] < 1.6
    # the others kept flying while agent 2 was frozen: the sim clock went on past its freeze
    assert proc["freeze"]["resumed_at_s"] == pytest.approx(10.0, abs=0.3)
    assert process_faults_mission["sim_seconds"] == pytest.approx(240.0)


def test_that_a_frozen_agent_that_resumes_is_readmitted(
    process_faults_mission: dict[str, Any],
) -> None:
    proc = {r["kind"]: r for r in process_faults_mission["faults"]["process"]}
    assert proc["freeze"]["readmission_latency_s"] is not None
    assert proc["freeze"]["readmission_latency_s"] < 2.0
    assert process_faults_mission["per_agent"][2]["alive_at_end"]


def test_that_a_restarted_agent_is_a_new_process_that_rejoins_with_a_new_map(
    process_faults_mission: dict[str, Any],
) -> None:
    s = process_faults_mission
    proc = {r["kind"]: r for r in s["faults"]["process"]}
    assert proc["restart"]["readmitted_at_s"] is not None
    assert "agent1.1.log" in s["_logs"]
    restarts = s["faults"]["observed"]["restarts"]
    assert [r["agent"] for r in restarts] == [1]
    assert s["per_agent"][1]["alive_at_end"]
    # its trajectory is scored in its new map frame: no jump of metres
    assert s["per_agent"][1]["ate_rmse_m"] < 0.3


def test_that_radio_windows_lose_packets_and_the_agents_keep_flying(
    process_faults_mission: dict[str, Any],
) -> None:
    windows = {w["kind"]: w for w in process_faults_mission["faults"]["observed"]["windows"]}
    assert windows["blackout"]["delivered"] == 0
    assert windows["blackout"]["lost"] > 0
    assert windows["partition"]["lost"] > 0
    assert windows["burst"]["lost"] > 0
    # the freeze, kill and restart act on wall-clock time, so the run is not reproducible; a
    # wall contact in any of them is a failure (none in 20 runs of this schedule)
    assert process_faults_mission["safety"]["wall_contacts"] == 0
    assert [w["agent"] for w in process_faults_mission["faults"]["observed"]["world_transitions"]]


def test_that_packet_loss_degrades_the_mission_gracefully(tmp_path: Path) -> None:
    got = {}
    for p in (0.0, 0.1, 0.3, 0.5):
        out = tmp_path / f"l{p}"
        proc = run_cli(["--loss", str(p), "--duration", "40", "--seed", "1", "--out", str(out)])
        assert proc.returncode == 0, proc.stderr
        got[p] = json.loads((out / "summary.json").read_text())
    delivered = [
        got[p]["radio"]["packets_delivered"] / max(got[p]["radio"]["packets_sent"], 1) for p in got
    ]
    assert delivered == sorted(delivered, reverse=True)
    for p, s in got.items():
        assert all(a["alive_at_end"] for a in s["per_agent"]), p
        assert s["safety"]["wall_contacts"] == 0, p
        assert s["coverage"]["final"] >= 0.5 * got[0.0]["coverage"]["final"], p


def test_that_sigint_during_a_freeze_leaves_a_complete_summary_and_recording(
    tmp_path: Path,
) -> None:
    path = write(tmp_path, {"faults": [{"kind": "freeze", "agent": 1, "at_s": 2, "for_s": 600}]})
    out = tmp_path / "int"
    with subprocess.Popen(
        [
            *nanoswarm_cmd(),
            "run",
            "--duration",
            "600",
            "--speed",
            "2",
            "--faults",
            str(path),
            "--out",
            str(out),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=child_env(),
    ) as proc:
        try:
            assert proc.stderr is not None
            seen = read_until(proc.stderr, b"fault: froze agent 1", timeout=90)
            assert b"fault: froze agent 1" in seen, seen
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=90)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert code == 130
    s = json.loads((out / "summary.json").read_text())
    assert s["sim_seconds"] > 0
    assert s["faults"]["process"][0]["kind"] == "freeze"
    assert (out / "recording.rrd").stat().st_size > 0
    assert processes_with(f"--run r{proc.pid}") == {}

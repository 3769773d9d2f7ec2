"""A slow computer: late setpoints are discarded, the UAV holds on the watchdog, none collide."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from agent.avoidance import guard_setpoint
from agent.host import OnboardHost
from agent.interface import OnboardConfig
from agent.loader import OnboardChoice, resolve
from deploy.local import local_options
from deploy.scoring import Mission, Scorer
from deploy.summary import to_json
from protocol import keys
from protocol.messages import SensorFrame, Setpoint
from tests.conftest import child_env, nanoswarm_cmd, read_until
from world.inbox import Inbox, admit
from world.process import truth_message
from world.sim import Simulation
from world.worldfile import load_world

#: one busy loop, ending on its own after the seconds it is given
HOG = (
    "import sys, time\n"
    "end = time.monotonic() + float(sys.argv[1])\n"
    "while time.monotonic() < end: pass"
)


class _Sample:
    """What the world's setpoint callback reads of a Zenoh sample."""

    def __init__(self, key: str, data: bytes) -> None:
        self.key_expr = key
        self.payload = zenoh.ZBytes(data)


def _arrive(inbox: Inbox, sp: Setpoint) -> None:
    inbox.on_setpoint(_Sample(keys.setpoint("r", sp.uav), sp.encode()))  # type: ignore[arg-type]


def _take_all(inbox: Inbox, sim: Simulation, expected: set[int]) -> list[bool]:
    taken = []
    while (item := inbox.get(timeout=0.01)) is not None:
        assert isinstance(item, Setpoint)
        taken.append(admit(sim, item, expected))
    return taken


def test_that_the_world_discards_a_setpoint_for_a_tick_it_has_stepped_past() -> None:
    sim = Simulation(load_world("two_rooms"), 2, seed=0)
    for _ in range(3):
        sim.sense()
        sim.step()  # ticks 0-2: no answer
    sim.sense()  # tick 3
    inbox = Inbox()
    _arrive(inbox, Setpoint(1, 0, 0.3, 0.0, 0.0))  # UAV 0's answer to tick 1: two ticks late
    _arrive(inbox, Setpoint(3, 1, 0.0, 0.0, 0.8))  # UAV 1's answer to this tick
    _arrive(inbox, Setpoint(3, 1, 0.3, 0.0, 0.0))  # and a second one to it
    assert _take_all(inbox, sim, {0, 1}) == [False, True, False]
    assert sim.late_setpoints.tolist() == [1, 0]
    assert sim.discarded_setpoints.tolist() == [1, 1]
    before = sim.motion.pose.copy()
    for _ in range(3):
        sim.step()
        sim.sense()
    moved = np.hypot(*(sim.motion.pose[:, :2] - before[:, :2]).T)
    assert moved[0] < 1e-9  # the late setpoint did not steer UAV 0: it hovers
    assert moved[1] < 1e-9 and sim.motion.pose[1, 2] - before[1, 2] > 0.05  # UAV 1 turned


def test_that_an_answer_repeated_after_it_was_taken_is_neither_counted_nor_sent_again() -> None:
    # in lockstep the world sends an unanswered frame again after 0.5 s and a slow agent
    # then answers twice, the same answer: the second may come a tick or two later
    sim = Simulation(load_world("two_rooms"), 2, seed=0)
    sim.sense()  # tick 0
    packet = bytes(20)
    answer = Setpoint(0, 0, 0.1, 0.0, 0.0, (packet,))
    inbox = Inbox()
    _arrive(inbox, answer)
    _arrive(inbox, Setpoint(0, 1, 0.0, 0.0, 0.0))
    assert _take_all(inbox, sim, {0, 1}) == [True, True]
    sent = sim.medium.sent
    for _ in range(2):
        sim.step()
        sim.sense()  # ticks 1, 2
        _arrive(inbox, answer)  # the repeat
        assert _take_all(inbox, sim, {0, 1}) == [False]
    assert sim.medium.sent == sent  # its packet went on the air once
    assert sim.late_setpoints.tolist() == [0, 0] and sim.discarded_setpoints.tolist() == [0, 0]
    # another answer to an old tick is late, as before
    _arrive(inbox, Setpoint(0, 0, 0.2, 0.0, 0.0, (packet,)))
    assert _take_all(inbox, sim, {0, 1}) == [False]
    assert sim.late_setpoints.tolist() == [1, 0] and sim.medium.sent == sent + 1


def test_that_a_uav_without_setpoints_levels_then_stops_its_motors_and_lies_on_the_floor() -> None:
    sim = Simulation(load_world("two_rooms"), 2, seed=0)
    sim.sense()
    sim.command(0, 0.3, 0.0, 0.0)
    sim.command(1, 0.3, 0.0, 0.0)
    sim.step()
    flying = []
    for _ in range(40):  # UAV 0 answers every tick, UAV 1 never again
        sim.sense()
        sim.command(0, 0.0, 0.0, 0.0)
        sim.step()
        flying.append(bool(sim.airborne[1]))
    # motors stop 2 s after the last setpoint; the fall from 0.5 m takes 0.32 s (4 ticks)
    assert flying.index(False) == pytest.approx(20 + 4 - 1, abs=1)
    assert not any(flying[flying.index(False) :])
    assert sim.airborne[0]
    sim.sense()
    assert sim.command(1, 0.0, 0.0, 0.5)  # a restarted agent: its motors start again
    sim.step()
    assert sim.airborne[1]


@contextmanager
def cpu_hog(per_core: int, seconds: float) -> Iterator[None]:
    """``per_core`` busy processes for every core, each ending after ``seconds`` at most,
    killed when the block ends."""
    procs = [
        subprocess.Popen([sys.executable, "-c", HOG, str(seconds)])
        for _ in range(per_core * (os.cpu_count() or 1))
    ]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=10)


def test_that_on_an_overloaded_machine_late_setpoints_are_discarded_and_no_uav_collides(
    tmp_path: Path,
) -> None:
    out = tmp_path / "hog"
    duration = 25.0
    # the run below the hog's priority (nice 3): the hog takes the cores from it, but
    # starts only once the mission has (a starved start-up times out instead)
    cmd = [*nanoswarm_cmd(), "run", "--quiet", "--agents", "2", "--world", "two_rooms"]
    cmd += ["--duration", str(duration), "--speed", "1", "--out", str(out)]
    with subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=child_env(),
        preexec_fn=lambda: os.nice(3),
    ) as proc:
        try:
            assert proc.stderr is not None
            seen = read_until(proc.stderr, b"mission started", timeout=120)
            assert b"mission started" in seen, seen
            t0 = time.monotonic()
            with cpu_hog(per_core=3, seconds=duration + 60):
                code = proc.wait(timeout=duration * 8 + 120)
            wall = time.monotonic() - t0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert code == 0, wall
    s = json.loads((out / "summary.json").read_text())
    # how many answers come late depends on the machine (the in-process tests below make
    # them certain); every late one was discarded, and is a tick stepped without an answer
    for a in s["per_agent"]:
        assert a["discarded_setpoints"] >= a["late_setpoints"]
        assert a["late_setpoints"] <= a["missed_setpoints"]
    assert s["safety"]["uav_contacts"] == 0
    assert not s["interrupted"]


def test_that_no_setpoint_closes_in_on_a_wall_within_what_a_held_setpoint_travels() -> None:
    # front 0.15 m, back 0.5 m, left none, right 0.1 m: the motion forward and right goes
    assert guard_setpoint((0.2, -0.1, 0.4), [0.15, 0.5, np.inf, 0.1]) == (0.0, 0.0, 0.4)
    assert guard_setpoint((-0.2, 0.1, 0.0), [0.15, 0.5, np.inf, 0.1]) == (-0.2, 0.1, 0.0)
    assert guard_setpoint((0.2, 0.0, 0.0), [0.25, 0.5, 1.0, 1.0]) == (0.2, 0.0, 0.0)


def test_that_a_setpoint_is_kept_from_a_crowd_as_from_each_neighbour_in_turn() -> None:
    import math

    from agent.avoidance import GUARD_UAV_M

    far = [np.inf] * 4

    def one_by_one(cmd: tuple[float, float, float], pose: np.ndarray, o: np.ndarray) -> tuple:
        # each neighbour alone: the guard's loop over them, without the crowd's prefilter
        for neighbour in o:
            cmd = guard_setpoint(cmd, far, pose, neighbour[None, :])
        return cmd

    rng = np.random.default_rng(9)
    closed = 0
    for _ in range(300):
        pose = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi)])
        crowd = pose[:2] + rng.uniform(-0.5, 0.5, (int(rng.integers(0, 100)), 2))
        if len(crowd) and rng.random() < 0.3:
            crowd[0, 0] = pose[0] + GUARD_UAV_M  # on the filter's edge
        cmd = (float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.3, 0.3)), 0.2)
        got = guard_setpoint(cmd, far, pose, crowd)
        assert got == one_by_one(cmd, pose, crowd)
        closed += got != cmd
    assert closed > 50  # most crowds held some motion back


def _fly_with_late_bursts(
    seed: int, duration_s: float, begin: float = 0.1, stay: float = 0.9
) -> dict[str, Any]:
    """Two paper agents in process whose answers reach the world a tick late in bursts (a
    burst begins with ``begin`` a tick and goes on with ``stay``), as an overloaded
    machine's do: the world discards their setpoints, their packets go on the air late."""
    world = load_world("two_rooms")
    hosts = [OnboardHost(resolve(OnboardChoice()), i, seed, OnboardConfig()) for i in range(2)]
    sim = Simulation(world, 2, seed)
    scorer = Scorer(Mission(world, 2, seed, options=local_options(duration_s)))
    rng = np.random.default_rng(1000 + seed)
    late = np.zeros(2, dtype=bool)
    pending: list[Setpoint | None] = [None, None]
    n_ticks = round(duration_s / sim.p.dt)
    for tick in range(n_ticks + 1):
        reading = sim.sense()
        scorer.on_truth(truth_message(sim, tick, tick == n_ticks, reading.est))
        for i, host in enumerate(hosts):
            x, y, yaw = (float(v) for v in reading.est[i])
            ranges = tuple(int(v) for v in reading.ranges_mm[i])
            radio, rssi = tuple(reading.inbox[i]), tuple(reading.rssi[i])
            frame = SensorFrame(tick, sim.t_s, i, ranges, (x, y, yaw), radio, rssi)
            sp, tel = host.tick(frame)
            if tel is not None:
                scorer.on_telemetry(tel)
            old = pending[i]
            if old is not None:  # last tick's answer, come after the world stepped on
                assert not sim.command(i, old.vx, old.vy, old.yaw_rate, old.radio, old.tick)
            late[i] = rng.random() < (stay if late[i] else begin)
            pending[i] = sp if late[i] else None
            if not late[i]:
                sim.command(i, sp.vx, sp.vy, sp.yaw_rate, sp.radio)
        if tick < n_ticks:
            sim.step()
    return to_json(scorer.summary(wall_seconds=0.0))


def test_that_agents_answering_late_in_bursts_touch_no_wall() -> None:
    # seed 2: three wall contacts without the guard (an escape backing into a wall 5 cm away)
    s = _fly_with_late_bursts(seed=2, duration_s=60.0)
    assert sum(a["late_setpoints"] for a in s["per_agent"]) > 200
    assert s["safety"]["wall_contacts"] == 0
    assert s["safety"]["uav_contacts"] == 0


def test_that_agents_answering_late_in_long_bursts_do_not_touch_each_other() -> None:
    # seed 1, most answers late: two contacts without the guard's neighbours and both
    # holding (an escape into the other; the lower id flying on into one that held for it)
    s = _fly_with_late_bursts(seed=1, duration_s=60.0, begin=0.2, stay=0.96)
    assert sum(a["late_setpoints"] for a in s["per_agent"]) > 600
    assert s["safety"]["uav_contacts"] == 0
    assert s["safety"]["uav_min_distance_m"] > 0.15

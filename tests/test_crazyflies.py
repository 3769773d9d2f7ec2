"""``nanoswarm crazyflies`` against cflib's own API: the tables, memories, setpoints and the
high-level commander of the simulated Crazyflies, and the true path they fly (truth.csv)."""

from __future__ import annotations

import csv
import json
import math
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cflib.crtp
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import CompressedSegment, CompressedStart, MemoryElement, Poly4D
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crtp.crtpstack import CRTPPacket
from cflib.positioning.motion_commander import MotionCommander

from bench.cflib_examples import free_udp_base
from tests.conftest import REPO, child_env
from world.worldfile import load_world

COUNT = 4
START_TIMEOUT_S = 20.0
WORLD = load_world("two_rooms")


@dataclass
class Server:
    proc: subprocess.Popen[str]
    uris: list[str]
    out: Path

    def truth(self, uav: int) -> list[dict[str, Any]]:
        rows = []
        with (self.out / "truth.csv").open() as f:
            for r in csv.DictReader(f):
                if (
                    r["uav"] == str(uav)
                    and r["yaw"] != ""
                    and r.get("sp_yaw_rate") not in (None, "")
                ):
                    rows.append({k: (r[k] if k == "setpoint" else _num(r[k])) for k in r})
        return rows

    def truth_until(self, uav: int, t_s: float, timeout_s: float = 5.0) -> list[dict[str, Any]]:
        """The rows of ``uav`` once truth.csv reaches time ``t_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            rows = self.truth(uav)
            if rows and rows[-1]["t"] >= t_s:
                return rows
            if time.monotonic() > deadline:
                raise AssertionError(f"truth.csv has not reached t = {t_s}")
            time.sleep(0.05)


def _num(text: str) -> float:
    return math.nan if text == "" else float(text)


@contextmanager
def serving(out: Path, count: int, *options: str) -> Iterator[Server]:
    """``nanoswarm crazyflies`` serving ``count`` UAVs on a free run of UDP ports, with
    ``options``, until the block ends (then Ctrl-C, else killed)."""
    base = free_udp_base(count)
    cmd = [sys.executable, "-m", "deploy.cli", "crazyflies", "--count", str(count)]
    cmd += ["--port-base", str(base), "--out", str(out), *options]
    proc = subprocess.Popen(
        cmd, cwd=REPO, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        uris = [proc.stdout.readline().strip() for _ in range(count)]
        assert uris == [f"udp://127.0.0.1:{base + k}" for k in range(count)], uris
        yield Server(proc, uris, out)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.communicate(timeout=10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate(timeout=5.0)
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    out = tmp_path_factory.mktemp("crazyflies")
    with serving(out, COUNT, "--world", "two_rooms", "--seed", "3") as s:
        yield s


@contextmanager
def connected(uri: str) -> Iterator[SyncCrazyflie]:
    """Connect (the readiness check: bounded by cflib's own timeouts) and fetch parameters."""
    cflib.crtp.init_drivers()
    with SyncCrazyflie(uri, cf=Crazyflie(rw_cache=None)) as scf:
        scf.wait_for_params()
        yield scf


class Clock:
    """The Crazyflie's time from a 20 Hz log block (the truth's clock), and its latest values."""

    NAMES = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw")

    def __init__(self, cf: Crazyflie) -> None:
        self.t_s = -1.0
        self.data: dict[str, float] = {}
        conf = LogConfig(name="clock", period_in_ms=50)
        for n in self.NAMES:
            conf.add_variable(n, "float")
        for n in ("range.up", "range.zrange"):
            conf.add_variable(n, "uint16_t")
        cf.log.add_config(conf)
        conf.data_received_cb.add_callback(self._on)
        conf.start()
        self.wait(lambda: self.t_s >= 0)

    def _on(self, ts: int, data: dict[str, float], conf: Any) -> None:
        self.data = dict(data)
        self.t_s = ts / 1000.0

    def wait(self, pred: Callable[[], bool], timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not pred():
            assert time.monotonic() < deadline, "no log data"
            time.sleep(0.02)

    def now(self) -> float:
        """A sample taken after this call: its time."""
        t = self.t_s
        self.wait(lambda: self.t_s > t)
        return self.t_s


def at(rows: list[dict[str, Any]], t_s: float) -> dict[str, Any]:
    return min(rows, key=lambda r: abs(r["t"] - t_s))


def wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


# -- the tables ---------------------------------------------------------------------------------
LOG_EXPECTED = {
    "stabilizer": (("roll", "pitch", "yaw", "thrust"), "float"),
    "stateEstimate": (("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw"), "float"),
    "kalman": (("stateX", "stateY", "stateZ", "varPX", "varPY", "varPZ"), "float"),
    "range": (("front", "back", "left", "right", "up", "zrange"), "uint16_t"),
    "motion": (("deltaX", "deltaY"), "int16_t"),
    "pm": (("vbat",), "float"),
    "radio": (("rssi",), "uint8_t"),
}
PARAM_EXPECTED = {
    "pid_attitude": ("roll_kp", "pitch_kp", "yaw_kp", "yaw_kd"),
    "pid_rate": ("roll_kp", "yaw_kp", "yaw_ki"),
    "cpu": ("flash", "id0", "id1", "id2"),
    "led": ("bitmask",),
    "deck": ("bcFlow2", "bcMultiranger"),
    "commander": ("enHighLevel",),
    "kalman": ("resetEstimation",),
    "stabilizer": ("estimator", "controller"),
}


def test_that_cflib_finds_the_firmwares_log_and_parameter_tables(server: Server) -> None:
    with connected(server.uris[3]) as scf:
        cf = scf.cf
        for group, (names, ctype) in LOG_EXPECTED.items():
            for n in names:
                e = cf.log.toc.get_element_by_complete_name(f"{group}.{n}")
                assert e is not None and e.ctype == ctype, f"{group}.{n}"
        assert cf.log.toc.get_element_by_complete_name("pm.state").ctype == "int8_t"
        for group, names in PARAM_EXPECTED.items():
            for n in names:
                assert cf.param.toc.get_element_by_complete_name(f"{group}.{n}") is not None
        assert cf.param.get_value("deck.bcFlow2") == "1"
        assert cf.param.get_value("deck.bcMultiranger") == "1"
        assert cf.param.get_value("stabilizer.estimator") == "2"  # Kalman
        assert cf.param.get_value("cpu.flash") == "1024"
        assert cf.param.toc.get_element_by_complete_name("cpu.id0").get_readable_access() == "RO"
        assert cf.param.toc.get_element_by_complete_name("pid_rate.yaw_kp").is_persistent()
        assert not cf.param.toc.get_element_by_complete_name("led.bitmask").is_persistent()
        # the LED ring's parameters as with no ring attached; its effect is persistent
        assert cf.param.get_value("deck.bcLedRing") == "0"
        assert cf.param.get_value("ring.neffect") == "0"
        assert cf.param.get_value("ring.effect") == "6"
        assert cf.param.toc.get_element_by_complete_name("ring.effect").is_persistent()


def test_that_log_variables_report_the_simulated_state(server: Server) -> None:
    samples: list[dict[str, float]] = []
    with connected(server.uris[3]) as scf:
        conf = LogConfig(name="many", period_in_ms=100)
        for n in (
            "range.zrange",
            "range.up",
            "range.front",
            "pm.vbat",
            "radio.rssi",
            "stabilizer.thrust",
            "motion.deltaX",
        ):
            conf.add_variable(n)
        scf.cf.log.add_config(conf)
        conf.data_received_cb.add_callback(lambda ts, d, c: samples.append(d))
        conf.start()
        deadline = time.monotonic() + 5.0
        while len(samples) < 5 and time.monotonic() < deadline:
            time.sleep(0.05)
        conf.stop()
    assert len(samples) >= 5
    s = samples[-1]
    assert s["range.zrange"] < 20  # on the floor
    assert abs(s["range.up"] - 2500) < 100  # the ceiling, 2.5 m up
    assert 0 < s["range.front"] < 32767  # a wall within 4 m in two_rooms
    assert 3.9 < s["pm.vbat"] < 4.2
    assert s["stabilizer.thrust"] == 0.0  # motors off
    assert 0 < s["radio.rssi"] < 100


def test_that_parameters_are_written_read_back_and_stored(server: Server) -> None:
    with connected(server.uris[3]) as scf:
        cf = scf.cf
        cf.param.set_value("led.bitmask", "5")
        write = CRTPPacket()  # cflib refuses to write a read-only one; the firmware ignores it
        write.set_header(2, 2)
        write.data = struct.pack("<HH", cf.param.toc.get_element_id("cpu.flash"), 4)
        cf.send_packet(write)
        states: list[Any] = []
        cf.param.set_value("pid_rate.yaw_kp", "100")
        cf.param.persistent_store("pid_rate.yaw_kp", lambda n, ok: states.append(ok))
        Clock(cf).wait(lambda: bool(states))
        cf.param.persistent_get_state("pid_rate.yaw_kp", lambda n, st: states.append(st))
        Clock(cf).wait(lambda: len(states) == 2)
    with connected(server.uris[3]) as scf:
        assert scf.cf.param.get_value("led.bitmask") == "5"
        assert scf.cf.param.get_value("cpu.flash") == "1024"
    assert states[0] is True
    assert states[1].is_stored and states[1].stored_value == pytest.approx(100.0)
    assert states[1].default_value == pytest.approx(120.0)


def test_that_reset_estimation_moves_the_estimate_to_the_initial_position(server: Server) -> None:
    with connected(server.uris[3]) as scf:
        cf = scf.cf
        clock = Clock(cf)
        cf.param.set_value("kalman.initialX", "1.5")
        cf.param.set_value("kalman.resetEstimation", "1")
        clock.wait(lambda: abs(clock.data["stateEstimate.x"] - 1.5) < 0.01)
        cf.param.set_value("kalman.initialX", "0")
        cf.param.set_value("kalman.resetEstimation", "1")
        clock.wait(lambda: abs(clock.data["stateEstimate.x"]) < 0.01)


def test_that_the_memories_are_the_eeprom_the_decks_and_the_trajectory(server: Server) -> None:
    with connected(server.uris[3]) as scf:
        mem = scf.cf.mem
        eeprom = mem.get_mems(MemoryElement.TYPE_I2C)[0]
        got: list[Any] = []
        eeprom.update(lambda m: got.append(m))
        Clock(scf.cf).wait(lambda: bool(got))
        assert eeprom.valid
        assert eeprom.elements["radio_channel"] == 80
        assert eeprom.elements["radio_speed"] == 2
        assert eeprom.elements["radio_address"] == 0xE7E7E7E701 + 3
        boards = {m.elements.get("Board name") for m in mem.get_mems(MemoryElement.TYPE_1W)}
        assert boards == {"bcFlow2", "bcMultiranger"}
        traj = mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
        traj.trajectory = [Poly4D(1.5, Poly4D.Poly([0.25] + [0.0] * 7))]
        assert traj.write_data_sync()
        raw = mem.get_mems(MemoryElement.TYPE_DECK_MEMORY)
        assert len(raw) == 1 and raw[0].size == 257


def test_that_an_unknown_packet_is_reported_on_the_console_and_counted(server: Server) -> None:
    lines: list[str] = []
    with connected(server.uris[3]) as scf:
        cf = scf.cf
        cf.console.receivedChar.add_callback(lines.append)
        pk = CRTPPacket()
        pk.set_header(6, 0)  # localization: not simulated
        pk.data = bytes([1, 2, 3])
        cf.send_packet(pk)
        short = CRTPPacket()
        short.set_header(7, 0)  # a hover setpoint cut short
        short.data = bytes([10, 0, 0])
        cf.send_packet(short)
        cf.high_level_commander.spiral(1.0, 0.5, 0.5, 0.0, 2.0)
        Clock(cf).wait(lambda: "high-level command 11" in "".join(lines))
    text = "".join(lines)
    assert "SIM: port 6 channel 0: 3 bytes [010203] not handled" in text
    assert "SIM: port 7 channel 0: 3 bytes [0a0000] malformed" in text


# -- flight ---------------------------------------------------------------------------------------
def test_that_motion_commander_moves_as_it_asks(server: Server) -> None:
    start = WORLD.starts[0]
    with connected(server.uris[0]) as scf:
        clock = Clock(scf.cf)
        with MotionCommander(scf, default_height=0.3) as mc:
            mc.stop()
            time.sleep(1.5)  # the flight script's own pause: the height settles
            t0 = clock.now()
            mc.forward(0.5)
            mc.turn_left(90)
            mc.up(0.3)
            mc.stop()
            time.sleep(2.0)
            t1 = clock.now()
            ranges = (clock.data["range.zrange"], clock.data["range.up"])
        landed = clock.now()  # a sample after the landing's stop setpoint
    rows = server.truth_until(0, landed)
    # on the floor within 2 s of that sample: a loaded machine may step the world's fall a
    # few ticks after it
    while rows[-1]["z"] >= 0.05 and rows[-1]["t"] < landed + 2.0:
        rows = server.truth_until(0, rows[-1]["t"] + 0.1)
    a, b = at(rows, t0), at(rows, t1)
    heading = start[2]
    assert a["x"] == pytest.approx(start[0], abs=0.03) and a["y"] == pytest.approx(
        start[1], abs=0.03
    )
    assert a["z"] == pytest.approx(0.3, abs=0.05)
    dx, dy = b["x"] - a["x"], b["y"] - a["y"]
    forward = dx * math.cos(heading) + dy * math.sin(heading)
    sideways = -dx * math.sin(heading) + dy * math.cos(heading)
    assert forward == pytest.approx(0.5, abs=0.05)
    assert sideways == pytest.approx(0.0, abs=0.05)
    assert wrap_deg(b["yaw"] - a["yaw"]) == pytest.approx(90.0, abs=3.0)
    assert b["z"] - a["z"] == pytest.approx(0.3, abs=0.05)
    # the Flow deck's z-ranger and the Multi-ranger's up beam follow the height (2.5 m ceiling)
    assert ranges[0] == pytest.approx(1000 * b["z"], abs=30)
    assert ranges[1] == pytest.approx(1000 * (2.5 - b["z"]), abs=60)
    assert {r["setpoint"] for r in rows} >= {"hover", "stop"}
    assert rows[-1]["z"] < 0.05  # landed


def test_that_high_level_go_to_and_trajectory_reach_their_way_points(server: Server) -> None:
    sx, sy, syaw = WORLD.starts[1]

    def world_of(x: float, y: float) -> tuple[float, float]:
        return sx + math.cos(syaw) * x - math.sin(syaw) * y, sy + math.sin(syaw) * x + math.cos(
            syaw
        ) * y

    with connected(server.uris[1]) as scf:
        cf = scf.cf
        clock = Clock(cf)
        cf.param.set_value("kalman.resetEstimation", "1")
        hlc = cf.high_level_commander
        hlc.takeoff(0.5, 1.5)
        clock.wait(lambda: clock.data["stateEstimate.z"] > 0.45, 5.0)
        hlc.go_to(0.6, 0.4, 0.7, math.radians(30), 2.0)
        t_goal = clock.now() + 3.0
        clock.wait(lambda: clock.t_s >= t_goal, 6.0)
        traj = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
        # x(t) = 0.25 t for 2 s: a straight 0.5 m, relative to where it is
        traj.trajectory = [Poly4D(2.0, Poly4D.Poly([0.0, 0.25] + [0.0] * 6))]
        assert traj.write_data_sync()
        hlc.define_trajectory(3, 0, 1)
        hlc.start_trajectory(3, 1.0, relative_position=True)
        t_traj = clock.now() + 3.5
        clock.wait(lambda: clock.t_s >= t_traj, 6.0)
        # then a compressed one: a cubic Bézier 0.5 m to the left, again relative
        traj.trajectory = [
            CompressedStart(0.0, 0.0, 0.0, 0.0),
            CompressedSegment(2.0, [], [0.0, 0.5, 0.5], [], []),
        ]
        assert traj.write_data_sync(start_addr=256)
        hlc.define_trajectory(4, 256, 1, type=hlc.TRAJECTORY_TYPE_POLY4D_COMPRESSED)
        hlc.start_trajectory(4, 1.0, relative_position=True)
        t_comp = clock.now() + 3.0
        clock.wait(lambda: clock.t_s >= t_comp, 6.0)
        hlc.land(0.0, 2.0)
        t_land = clock.now() + 3.0
        clock.wait(lambda: clock.t_s >= t_land, 6.0)
    rows = server.truth_until(1, t_land)
    g = at(rows, t_goal)
    gx, gy = world_of(0.6, 0.4)
    assert math.hypot(g["x"] - gx, g["y"] - gy) < 0.10
    assert g["z"] == pytest.approx(0.7, abs=0.10)
    assert wrap_deg(g["yaw"] - math.degrees(syaw) - 30.0) == pytest.approx(0.0, abs=3.0)
    e = at(rows, t_traj)
    ex, ey = world_of(1.1, 0.4)
    assert math.hypot(e["x"] - ex, e["y"] - ey) < 0.10
    c = at(rows, t_comp)
    cx, cy = world_of(1.1, 0.9)
    assert math.hypot(c["x"] - cx, c["y"] - cy) < 0.10 and c["z"] == pytest.approx(0.7, abs=0.1)
    landed = at(rows, t_land)
    assert landed["z"] < 0.02 and landed["setpoint"] == "stop"  # motors off after landing
    assert "high_level" in {r["setpoint"] for r in rows}


def test_that_position_velocity_and_zdistance_setpoints_are_flown(server: Server) -> None:
    sx, sy, syaw = WORLD.starts[2]
    with connected(server.uris[2]) as scf:
        cf = scf.cf
        clock = Clock(cf)
        cf.param.set_value("kalman.resetEstimation", "1")
        cmd = cf.commander

        def hold(send: Callable[[], None], seconds: float) -> float:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                send()
                time.sleep(0.05)
            return clock.now()

        t_pos = hold(lambda: cmd.send_position_setpoint(0.3, -0.2, 0.5, 45.0), 3.5)
        t_vel = hold(lambda: cmd.send_velocity_world_setpoint(0.0, 0.0, 0.2, 0.0), 1.0)
        t_zd = hold(lambda: cmd.send_zdistance_setpoint(0.0, 0.0, 0.0, 0.4), 2.5)
        cmd.send_notify_setpoint_stop()
        t_quiet = clock.now()
        t_end = t_quiet + 2.8
        clock.wait(lambda: clock.t_s >= t_end, 6.0)
    rows = server.truth_until(2, t_end)
    p = at(rows, t_pos)
    px = sx + math.cos(syaw) * 0.3 + math.sin(syaw) * 0.2
    py = sy + math.sin(syaw) * 0.3 - math.cos(syaw) * 0.2
    assert math.hypot(p["x"] - px, p["y"] - py) < 0.05 and p["z"] == pytest.approx(0.5, abs=0.05)
    assert wrap_deg(p["yaw"] - math.degrees(syaw) - 45.0) == pytest.approx(0.0, abs=3.0)
    v = at(rows, t_vel)
    assert v["z"] - p["z"] == pytest.approx(0.2, abs=0.06)  # 1 s up at 0.2 m/s
    assert at(rows, t_zd)["z"] == pytest.approx(0.4, abs=0.05)
    kinds = [r["setpoint"] for r in rows]
    assert {"position", "velocity_world", "zdistance", "level"} <= set(kinds)
    # the watchdog: level after 0.5 s without setpoints, motors off after 2 s
    assert at(rows, t_quiet + 1.0)["setpoint"] == "level"
    assert at(rows, t_end)["setpoint"] == "stop" and at(rows, t_end)["z"] < 0.01


def test_that_the_summary_counts_setpoints_and_unhandled_packets(server: Server) -> None:
    server.proc.send_signal(signal.SIGINT)
    _, err = server.proc.communicate(timeout=60.0)
    assert server.proc.returncode == 0, err
    s = json.loads((server.out / "summary.json").read_text())
    assert s["crazyflies"] == COUNT and s["unhandled_packets"] >= 3
    by_uav = {u["uav"]: u for u in s["uavs"]}
    assert by_uav[3]["unhandled"]["port 6 channel 0"] == 1
    assert any("SIM:" in line for line in by_uav[3]["console"])
    assert by_uav[0]["setpoints"]["hover"] > 10
    assert by_uav[1]["setpoints"]["hl_go_to"] == 1
    assert by_uav[2]["setpoints"]["position"] > 10
    assert by_uav[0]["wall_contacts"] == 0
    stored = json.loads((server.out / "persistent.json").read_text())
    assert stored["3"] == {"pid_rate.yaw_kp": 100.0}

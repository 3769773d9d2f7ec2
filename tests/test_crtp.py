"""The CRTP endpoint and the bridge, against the real cflib (no mocks of it) on loopback."""

from __future__ import annotations

import errno
import itertools
import math
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cflib.crtp
import pytest
import zenoh
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig, LogVariable
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from deploy.bridge import BridgeOptions, run_bridge
from protocol import keys
from protocol.messages import SensorFrame, Setpoint, decode_as
from protocol.zconfig import endpoint, free_port, open_client, open_router
from tests.conftest import REPO, child_env
from world.crtp import PROTOCOL_VERSION, Command, CrtpEndpoint, SensorValues

RANGES = (812, 1234, 32767, 455, 2000, 401)
SENSORS = SensorValues(ranges_mm=RANGES, x_m=0.25, y_m=-0.5, z_m=0.4, yaw_deg=30.0)


class Vehicle:
    """A stand-in for the simulated UAV: records every command the endpoint hands it."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.commands: list[Command] = []
        self.resets = 0

    def on_command(self, cmd: Command) -> None:
        with self.lock:
            self.commands.append(cmd)

    def on_reset(self) -> None:
        with self.lock:
            self.resets += 1

    def snapshot(self) -> list[Command]:
        with self.lock:
            return list(self.commands)

    def wait_for(self, pred: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(pred(c) for c in self.snapshot()):
                return True
            time.sleep(0.01)
        return False


@pytest.fixture()
def vehicle() -> Iterator[tuple[CrtpEndpoint, Vehicle]]:
    v = Vehicle()
    with CrtpEndpoint(on_command=v.on_command, on_reset=v.on_reset) as ep:
        ep.set_sensors(SENSORS)
        yield ep, v


@contextmanager
def connected(uri: str, cache: Path | None = None) -> Iterator[Crazyflie]:
    cflib.crtp.init_drivers()
    cf = Crazyflie(rw_cache=str(cache) if cache else None)
    with SyncCrazyflie(uri, cf=cf) as scf:
        scf.wait_for_params()
        yield scf.cf


def test_that_cflib_connects_reads_the_tocs_and_caches_them(
    vehicle: tuple[CrtpEndpoint, Vehicle], tmp_path: Path
) -> None:
    ep, _ = vehicle
    with connected(ep.uri, tmp_path) as cf:
        assert cf.link.socket.getpeername() == ("127.0.0.1", ep.port)  # loopback only
        assert cf.platform.get_protocol_version() == PROTOCOL_VERSION
        assert cf.mem.nbr_of_mems == 0
        toc = cf.log.toc
        for n in ("front", "back", "left", "right", "up", "zrange"):
            assert toc.get_element_by_complete_name(f"range.{n}").ctype == "uint16_t"
        for n in ("x", "y", "yaw"):
            assert toc.get_element_by_complete_name(f"stateEstimate.{n}").ctype == "float"
        assert cf.param.get_value("kalman.resetEstimation") == "0"
        assert cf.param.get_value("deck.bcFlow2") == "1"
        assert cf.param.get_value("deck.bcMultiranger") == "1"
    fetched = ep.counters["log_toc_items"]
    assert fetched == 14
    assert len(list(tmp_path.glob("*.json"))) == 2  # log and param TOCs, named by their CRC
    with connected(ep.uri, tmp_path) as cf:
        assert cf.log.toc.get_element_by_complete_name("range.front") is not None
    assert ep.counters["log_toc_items"] == fetched  # the second time from the cache


def test_that_ranges_and_state_stream_at_10_hz_with_the_values_set(
    vehicle: tuple[CrtpEndpoint, Vehicle],
) -> None:
    ep, _ = vehicle
    samples: list[tuple[float, int, dict[str, float]]] = []
    with connected(ep.uri) as cf:
        conf = LogConfig(name="ranges", period_in_ms=100)
        for n in ("front", "back", "left", "right", "up", "zrange"):
            conf.add_variable(f"range.{n}", "uint16_t")
        conf.data_received_cb.add_callback(
            lambda ts, data, c: samples.append((time.monotonic(), ts, data))
        )
        state = LogConfig(name="state", period_in_ms=100)
        for n in ("x", "y", "yaw"):
            state.add_variable(f"stateEstimate.{n}", "float")
        got_state: list[dict[str, float]] = []
        state.data_received_cb.add_callback(lambda ts, data, c: got_state.append(data))
        cf.log.add_config(conf)
        cf.log.add_config(state)
        conf.start()
        state.start()
        time.sleep(1.55)
        ep.set_sensors(SensorValues(ranges_mm=(1, 2, 3, 4, 5, 6)))
        time.sleep(0.35)
        conf.stop()
        state.stop()
        time.sleep(0.15)
    first = [d for t, _, d in samples if t < samples[0][0] + 1.0]
    names = [f"range.{n}" for n in ("front", "back", "left", "right", "up", "zrange")]
    assert first[0] == dict(zip(names, RANGES, strict=True))
    assert samples[-1][2]["range.zrange"] == 6
    ts = [t for _, t, _ in samples]
    period_ms = (ts[-1] - ts[0]) / (len(ts) - 1)
    assert period_ms == pytest.approx(100.0, abs=3.0)  # firmware clock
    wall = [t for t, _, _ in samples]
    assert (wall[-1] - wall[0]) / (len(wall) - 1) == pytest.approx(0.1, abs=0.01)
    assert 17 <= len(samples) <= 20
    assert got_state[0]["stateEstimate.yaw"] == pytest.approx(30.0)
    assert got_state[0]["stateEstimate.y"] == pytest.approx(-0.5)


def test_that_hover_setpoints_reach_the_vehicle_and_the_watchdog_levels_it(
    vehicle: tuple[CrtpEndpoint, Vehicle],
) -> None:
    ep, v = vehicle
    with connected(ep.uri) as cf:
        cf.commander.send_hover_setpoint(0.2, -0.1, 45.0, 0.4)
        assert v.wait_for(lambda c: c.mode == "hover", 1.0)
        hover = next(c for c in v.snapshot() if c.mode == "hover")
        assert (hover.vx, hover.vy, hover.z_m) == pytest.approx((0.2, -0.1, 0.4), abs=1e-6)
        assert hover.yaw_rate_dps == pytest.approx(45.0)  # positive = CCW, as the firmware
        assert v.wait_for(lambda c: c.mode == "level", 1.0)  # 0.5 s without setpoints
        level = next(c for c in v.snapshot() if c.mode == "level")
        assert level.t_s - hover.t_s == pytest.approx(0.5, abs=0.05)
        assert (level.vx, level.vy, level.z_m) == pytest.approx((0.0, 0.0, 0.4), abs=1e-6)
        cf.commander.send_stop_setpoint()
        assert v.wait_for(lambda c: c.mode == "stop", 1.0)
        cf.param.set_value("kalman.resetEstimation", "1")
        deadline = time.monotonic() + 2.0
        while v.resets == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert v.resets == 1
        assert ep.param_value("kalman.resetEstimation") == 0.0


def test_that_an_oversize_log_block_is_refused_as_the_firmware_does(
    vehicle: tuple[CrtpEndpoint, Vehicle],
) -> None:
    ep, _ = vehicle
    with connected(ep.uri) as cf:
        too_big = LogConfig(name="too_big", period_in_ms=100)
        for n in ("x", "y", "z", "yaw", "varPX", "varPY", "varPZ"):
            too_big.add_variable(
                f"{'kalman' if n.startswith('var') else 'stateEstimate'}.{n}", "float"
            )
        with pytest.raises(AttributeError):  # cflib's own check: 28 > 26 bytes
            cf.log.add_config(too_big)
        conf = LogConfig(name="sneaky", period_in_ms=100)
        for n in ("x", "y", "z", "yaw", "varPX", "varPY"):
            conf.add_variable(
                f"{'kalman' if n.startswith('var') else 'stateEstimate'}.{n}", "float"
            )
        cf.log.add_config(conf)  # 24 bytes: accepted by cflib
        conf.variables.append(LogVariable("kalman.varPZ", "float"))  # now 28 on the wire
        errors: list[str] = []
        conf.error_cb.add_callback(lambda c, msg: errors.append(msg))
        conf.start()
        deadline = time.monotonic() + 2.0
        while not errors and time.monotonic() < deadline:
            time.sleep(0.01)
        assert errors == ["Block too large"]
        assert conf.err_no == errno.E2BIG
        assert ep.log_blocks_running == 0


def test_that_malformed_datagrams_are_counted_and_dropped(
    vehicle: tuple[CrtpEndpoint, Vehicle],
) -> None:
    ep, v = vehicle
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(1.0)
        s.connect(("127.0.0.1", ep.port))
        for bad in (b"", bytes(40), bytes([0x7C, 10, 1, 2]), bytes([0x5D, 3, 1])):
            s.send(bad)
        s.send(bytes([0xFC, 1, 2, 3]))  # echo still works afterwards
        assert s.recv(64) == bytes([0xFC, 1, 2, 3])
    assert ep.counters["malformed"] == 4
    assert v.snapshot() == []


def _bridge_options(eps: list[CrtpEndpoint], router: str, run: str, **kw: Any) -> BridgeOptions:
    base: dict[str, Any] = dict(
        uris=tuple(ep.uri for ep in eps),
        ids=tuple(range(len(eps))),
        connect=router,
        run=run,
        takeoff_s=0.3,
        land_s=0.4,
        wait_agents_s=5.0,
    )
    base.update(kw)
    return BridgeOptions(**base)


def _bridge_thread(
    session: zenoh.Session, opt: BridgeOptions, stop: threading.Event, report: Any
) -> tuple[threading.Thread, list[int]]:
    """``run_bridge`` started in a thread; its exit status lands in the list."""
    result: list[int] = []
    t = threading.Thread(
        target=lambda: result.append(run_bridge(session, opt, stop, report=report))
    )
    t.start()
    return t, result


def test_that_agents_fly_through_the_bridge_and_radio_goes_through_the_medium() -> None:
    router = endpoint(free_port())
    run = "crtp_bridge"
    vehicles = [Vehicle(), Vehicle()]
    frames: list[list[SensorFrame]] = [[], []]
    with (
        open_router(router),
        CrtpEndpoint(on_command=vehicles[0].on_command) as ep0,
        CrtpEndpoint(on_command=vehicles[1].on_command) as ep1,
        open_client(router) as agent_session,
        open_client(router) as bridge_session,
    ):
        ep0.set_sensors(SENSORS)
        ep1.set_sensors(SensorValues(ranges_mm=(100,) * 6, yaw_deg=-90.0))
        pubs = [agent_session.declare_publisher(keys.setpoint(run, i)) for i in range(2)]

        def on_frame(i: int, sample: zenoh.Sample) -> None:
            f = decode_as(sample.payload.to_bytes(), SensorFrame)
            frames[i].append(f)
            sp = Setpoint(
                tick=f.tick,
                uav=i,
                vx=0.3,
                vy=0.0,
                yaw_rate=0.5 * (1 - 2 * i),
                radio=(f"from {i} tick {f.tick}".encode(),),
            )
            pubs[i].put(sp.encode())

        subs = [
            agent_session.declare_subscriber(keys.sensor(run, i), lambda s, i=i: on_frame(i, s))
            for i in range(2)
        ]
        tokens = [
            agent_session.liveliness().declare_token(keys.alive(run, "agent", i)) for i in range(2)
        ]
        stop = threading.Event()
        opt = _bridge_options([ep0, ep1], router, run)
        t, result = _bridge_thread(bridge_session, opt, stop, lambda m: None)
        try:
            deadline = time.monotonic() + 15.0
            while time.monotonic() < deadline and min(len(f) for f in frames) < 20:
                time.sleep(0.02)
        finally:
            stop.set()
            t.join(10.0)
        for s in subs:
            s.undeclare()
        for tok in tokens:
            tok.undeclare()
    assert not t.is_alive()
    assert result == [130]
    for i in range(2):
        assert len(frames[i]) >= 20
        ticks = [f.tick for f in frames[i]]
        # numbered by the Crazyflie's clock (100 ms a tick): consecutive, none repeated
        assert ticks[:20] == list(range(ticks[0], ticks[0] + 20))
        gaps = [b.t_s - a.t_s for a, b in itertools.pairwise(frames[i])]
        assert gaps == pytest.approx([0.1] * len(gaps), abs=0.02)  # no log sample lost
    assert frames[0][0].ranges_mm == RANGES
    assert frames[0][0].est == pytest.approx((0.25, -0.5, math.radians(30.0)), abs=1e-6)
    assert frames[1][0].est[2] == pytest.approx(math.radians(-90.0))
    # radio: each agent hears the other, never itself
    heard0 = {p for f in frames[0] for p in f.radio}
    heard1 = {p for f in frames[1] for p in f.radio}
    assert heard0 and all(p.startswith(b"from 1") for p in heard0)
    assert heard1 and all(p.startswith(b"from 0") for p in heard1)
    for i, v in enumerate(vehicles):
        cmds = v.snapshot()
        moving = [c for c in cmds if c.mode == "hover" and c.vx > 0.1]
        assert moving, f"uav {i} never got the agent's velocity"
        assert moving[0].yaw_rate_dps == pytest.approx(math.degrees(0.5) * (1 - 2 * i), rel=1e-5)
        assert moving[0].z_m == pytest.approx(0.4 + 0.1 * i, abs=1e-6)
        last_moving = cmds.index(moving[-1])
        landing = [c.z_m for c in cmds[last_moving + 1 :] if c.mode == "hover"]
        assert landing[-1] == pytest.approx(0.0, abs=1e-6)
        assert all(b <= a + 1e-6 for a, b in itertools.pairwise(landing))
        assert cmds[-1].mode == "stop"


def test_that_a_crazyflie_gone_mid_flight_lands_the_others_and_the_bridge_exits() -> None:
    """One link dies while flying (its Crazyflie went away): the rest land, the bridge ends."""
    router = endpoint(free_port())
    run = "crtp_lost"
    vehicles = [Vehicle(), Vehicle()]
    lines: list[str] = []
    with (
        open_router(router),
        CrtpEndpoint(on_command=vehicles[0].on_command) as ep0,
        open_client(router) as agent_session,
        open_client(router) as bridge_session,
    ):
        ep1 = CrtpEndpoint(on_command=vehicles[1].on_command).start()
        ep0.set_sensors(SENSORS)
        ep1.set_sensors(SENSORS)
        tokens = [
            agent_session.liveliness().declare_token(keys.alive(run, "agent", i)) for i in range(2)
        ]
        stop = threading.Event()
        opt = _bridge_options([ep0, ep1], router, run)
        t, result = _bridge_thread(bridge_session, opt, stop, lines.append)
        try:
            assert vehicles[1].wait_for(lambda c: c.mode == "hover" and c.z_m > 0.39, 20.0)
            ep1.close()
            t.join(15.0)
        finally:
            stop.set()
            ep1.close()
            t.join(10.0)
        for tok in tokens:
            tok.undeclare()
    assert not t.is_alive()
    assert result == [1]
    assert any("uav 1: link lost" in m for m in lines), lines
    assert "landed" in lines
    cmds = vehicles[0].snapshot()
    assert cmds[-1].mode == "stop"
    landing = [c.z_m for c in cmds if c.mode == "hover"]
    assert landing[-1] == pytest.approx(0.0, abs=1e-6)


def test_that_ctrl_c_to_a_bridge_process_lands_the_uav() -> None:
    router_port = free_port()
    router = endpoint(router_port)
    v = Vehicle()
    with open_router(router), CrtpEndpoint(on_command=v.on_command) as ep:
        ep.set_sensors(SENSORS)
        cmd = [
            sys.executable,
            "-m",
            "deploy.bridge",
            "--uri",
            ep.uri,
            "--connect",
            router,
            "--run",
            "crtp_sigint",
            "--wait-agents",
            "0",
            "--takeoff-s",
            "0.3",
            "--land-s",
            "0.5",
            "--height",
            "0.5",
        ]
        proc = subprocess.Popen(
            cmd, cwd=REPO, env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        try:
            flying = v.wait_for(lambda c: c.mode == "hover" and c.z_m > 0.499, 20.0)
            time.sleep(0.3)
            n_before = len(v.snapshot())
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=15.0)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5.0)
    assert flying, err.decode(errors="replace")
    assert proc.returncode == 130, err.decode(errors="replace")
    after = v.snapshot()[n_before:]
    heights = [c.z_m for c in after if c.mode == "hover"]
    start = next(k for k, z in enumerate(heights) if z < 0.499)
    descent = heights[start:]
    assert len(descent) >= 8  # 0.5 s at 20 Hz
    assert all(b < a for a, b in itertools.pairwise(descent))
    assert descent[-1] == pytest.approx(0.0, abs=1e-6)
    assert after[-1].mode == "stop"
    assert b"landed" in err


def test_that_a_crtp_mission_flies_two_agents_through_cflib_end_to_end(tmp_path: Path) -> None:
    """``nanoswarm run --crtp``: agents ↔ bridge ↔ cflib ↔ udp:// ↔ simulated Crazyflies."""
    import json

    from tests.conftest import child_env, nanoswarm_cmd

    out = tmp_path / "crtp"
    proc = subprocess.run(
        [
            *nanoswarm_cmd(),
            "run",
            "--crtp",
            "--quiet",
            "--agents",
            "2",
            "--duration",
            "20",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=child_env(),
    )
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["link"] == "crtp"
    assert s["sim_seconds"] == pytest.approx(20.0)
    for a in s["per_agent"]:
        assert a["alive_at_end"]
        assert a["radio_packets_received"] > 0  # the bridge's medium carried their radio
        assert a["ate_rmse_m"] is not None
    assert s["safety"]["wall_contacts"] == 0
    log = (out / "logs" / "bridge.log").read_text()
    # it lands on the monitor's word, while the world still serves its Crazyflies
    assert "the mission is over" in log and "landed" in log
    assert "link lost" not in log and "Traceback" not in log


def test_that_the_bridge_reports_cflibs_ping_thread_joining_itself_in_one_line() -> None:
    """cflib's ping thread meeting a link error joins itself; the bridge says so in one line
    and passes every other thread's exception on."""
    import threading
    from functools import partial

    from deploy.bridge_link import cflib_self_join_tolerated

    said: list[str] = []
    passed: list[object] = []
    hook = partial(cflib_self_join_tolerated, passed.append, said.append)
    ping = threading.Thread(name="ping_thread")
    other = threading.Thread(name="reader")
    fault = RuntimeError("cannot join current thread")
    hook(threading.ExceptHookArgs([RuntimeError, fault, None, ping]))
    assert len(said) == 1 and "cflib" in said[0] and passed == []
    hook(threading.ExceptHookArgs([RuntimeError, fault, None, other]))
    hook(threading.ExceptHookArgs([ValueError, ValueError("x"), None, ping]))
    assert len(passed) == 2 and len(said) == 1

"""A simulated Crazyflie served over CRTP on UDP, for cflib's ``udp://127.0.0.1:<port>`` driver.

Wire format (cflib ``udpdriver``): one CRTP packet per datagram, ``[header, payload...]``
with a payload of at most 30 bytes and no other framing. The header is
``port << 4 | 0b1100 | channel`` (the two middle bits are set by cflib and ignored here).
The endpoint binds 127.0.0.1 only and answers the address of the datagram it answers;
log data goes to the last address that sent anything.

What it implements, as firmware 2025 does it (CRTP protocol version :data:`PROTOCOL_VERSION`):

* link control (port 15): echo (ch 0, cflib pings it every 0.1 s), source (ch 1, the
  ``"Bitcraze Crazyflie"`` magic), sink (ch 2), null packets (answered, for cflib's scan);
* platform (port 13, ch 1): protocol version, firmware version, device type name;
* memory (port 4, ch 0): an empty memory list;
* log (port 5): TOC v2 with a CRC (so cflib can cache it), create/append (v2), start
  (10 ms units, and v2 in ms), stop, delete, reset. Limits and error codes as the firmware:
  26 data bytes a block (``E2BIG``), 16 blocks (``ENOMEM``), 128 variables in all
  (``ENOMEM``), an existing block id (``EEXIST``), an unknown block or variable
  (``ENOENT``), the removed v1 create/append or an unknown command (``ENOEXEC``). Raw memory
  variables are refused with ``ENOENT`` (the simulation has no memory to read);
* param (port 2): TOC v2, read, write (read-only parameters are ignored, as the firmware
  does), set-by-name; ``kalman.resetEstimation`` resets the estimator (see ``on_reset``);
* generic commander (port 7): stop (type 0), hover (type 10, and the legacy type 5 whose yaw
  rate the firmware negates), the notify-setpoint-stop meta command; the legacy RPYT
  commander (port 3) only for the zero-thrust setpoint cflib sends when it closes a link.

Commands reach the vehicle as :class:`Command`. ``yaw_rate_dps`` is the firmware's
``setpoint.attitudeRate.yaw``: degrees per second, positive counter-clockwise seen from
above. cflib ≥ 0.1.28 sends ``send_hover_setpoint(yawrate=+r)`` so that it arrives as +r on
firmware of protocol ≥ 9 (type 10) and on older firmware (type 5, sent negated).
The commander's watchdog as the firmware's: no setpoint for 0.5 s → ``"level"`` (hold the
height, no velocity), for 2 s → ``"stop"`` (motors off).

Log variables (``range.*`` uint16 mm, 32767 = no return; ``stateEstimate.*`` float, yaw in
degrees CCW; ``kalman.varP*`` float m²; ``pm.vbat`` float V) come from the latest
:class:`SensorValues` handed to :meth:`CrtpEndpoint.set_sensors` (or from a
``sensor_source`` callable, asked at each log sample).
"""

from __future__ import annotations

import errno
import math
import socket
import struct
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

PROTOCOL_VERSION = 10
FIRMWARE_VERSION = "2025.02-nanoswarm-sim"
DEVICE_TYPE = "CF21"
MAX_PAYLOAD = 30
LOG_MAX_LEN = 26
LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128
#: the radio link counts as lost (and log blocks are reset) after this long without a packet
LINK_TIMEOUT_S = 1.0
WATCHDOG_LEVEL_S = 0.5
WATCHDOG_STOP_S = 2.0
LOOP_MAX_WAIT_S = 0.02
NO_RETURN_MM = 32767

# ports
PORT_CONSOLE = 0x0
PORT_PARAM = 0x2
PORT_COMMANDER = 0x3
PORT_MEM = 0x4
PORT_LOG = 0x5
PORT_COMMANDER_GENERIC = 0x7
PORT_PLATFORM = 0xD
PORT_LINK = 0xF

# log/param TOC commands (v2 only, as the firmware's log.c)
TOC_ITEM_V2 = 2
TOC_INFO_V2 = 3
LOG_CREATE_V1 = 0
LOG_APPEND_V1 = 1
LOG_DELETE = 2
LOG_START = 3
LOG_STOP = 4
LOG_RESET = 5
LOG_CREATE_V2 = 6
LOG_APPEND_V2 = 7
LOG_START_V2 = 8
LOG_MEMORY_VAR_ID = 0xFFFF

# type ids
LOG_TYPES: dict[int, tuple[str, int]] = {
    0x01: ("<B", 1),
    0x02: ("<H", 2),
    0x03: ("<I", 4),
    0x04: ("<b", 1),
    0x05: ("<h", 2),
    0x06: ("<i", 4),
    0x07: ("<f", 4),
    0x08: ("<e", 2),
}
LOG_UINT16 = 0x02
LOG_FLOAT = 0x07
PARAM_UINT8 = 0x08
PARAM_FLOAT = 0x06
PARAM_RONLY = 0x40
PARAM_FORMATS: dict[int, str] = {
    0x08: "<B",
    0x09: "<H",
    0x0A: "<I",
    0x0B: "<Q",
    0x00: "<b",
    0x01: "<h",
    0x02: "<i",
    0x03: "<q",
    0x05: "<e",
    0x06: "<f",
    0x07: "<d",
}

HOVER_TYPE = 10
LEGACY_HOVER_TYPE = 5
STOP_TYPE = 0

CommandMode = Literal["hover", "level", "stop"]


@dataclass(frozen=True)
class SensorValues:
    """What the UAV's decks and estimator report.

    ``ranges_mm``: front, back, left, right, up, down (``range.zrange``) [mm], 32767 for no
    return. ``x_m``, ``y_m``, ``z_m``: estimator position [m] in its frame (origin where it was
    last reset). ``yaw_deg``: estimator yaw [deg, CCW]. ``var_m2``: position variance [m²].
    """

    ranges_mm: tuple[int, int, int, int, int, int] = (NO_RETURN_MM,) * 6
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    yaw_deg: float = 0.0
    var_m2: float = 1e-4
    vbat_v: float = 4.0


@dataclass(frozen=True)
class Command:
    """A setpoint as the commander hands it to the controller.

    ``mode``: ``"hover"`` (a hover setpoint), ``"level"`` (watchdog, 0.5 s without
    setpoints: no velocity, height held), ``"stop"`` (stop setpoint, zero-thrust setpoint,
    or watchdog after 2 s: motors off). ``vx``, ``vy`` [m/s] body frame; ``yaw_rate_dps``
    [deg/s, CCW]; ``z_m`` height above the floor [m]; ``t_s`` endpoint time [s].
    """

    mode: CommandMode
    vx: float
    vy: float
    yaw_rate_dps: float
    z_m: float
    t_s: float


@dataclass
class _TocEntry:
    group: str
    name: str
    type_id: int

    @property
    def full(self) -> str:
        return f"{self.group}.{self.name}"


def _toc_crc(entries: list[_TocEntry]) -> int:
    """A CRC32 chained over each entry's type and name (the firmware hashes the same way)."""
    crc = 0
    for e in entries:
        crc = zlib.crc32(struct.pack("<IB", crc, e.type_id) + f"{e.group}\0{e.name}".encode())
    return crc & 0xFFFFFFFF


LOG_TOC: tuple[tuple[str, str, int], ...] = (
    ("range", "front", LOG_UINT16),
    ("range", "back", LOG_UINT16),
    ("range", "left", LOG_UINT16),
    ("range", "right", LOG_UINT16),
    ("range", "up", LOG_UINT16),
    ("range", "zrange", LOG_UINT16),
    ("stateEstimate", "x", LOG_FLOAT),
    ("stateEstimate", "y", LOG_FLOAT),
    ("stateEstimate", "z", LOG_FLOAT),
    ("stateEstimate", "yaw", LOG_FLOAT),
    ("kalman", "varPX", LOG_FLOAT),
    ("kalman", "varPY", LOG_FLOAT),
    ("kalman", "varPZ", LOG_FLOAT),
    ("pm", "vbat", LOG_FLOAT),
)

#: ``(group, name, type, initial value)``; read-only ones carry ``PARAM_RONLY``
PARAM_TOC: tuple[tuple[str, str, int, float], ...] = (
    ("kalman", "resetEstimation", PARAM_UINT8, 0),
    ("stabilizer", "estimator", PARAM_UINT8, 2),
    ("stabilizer", "controller", PARAM_UINT8, 1),
    ("commander", "enHighLevel", PARAM_UINT8, 0),
    ("deck", "bcFlow2", PARAM_UINT8 | PARAM_RONLY, 1),
    ("deck", "bcMultiranger", PARAM_UINT8 | PARAM_RONLY, 1),
    ("posCtlPid", "xyVelMax", PARAM_FLOAT, 1.0),
)


def _log_value(s: SensorValues, full: str) -> float:
    """The value of log variable ``full`` in ``s``."""
    r = s.ranges_mm
    table = {
        "range.front": r[0],
        "range.back": r[1],
        "range.left": r[2],
        "range.right": r[3],
        "range.up": r[4],
        "range.zrange": r[5],
        "stateEstimate.x": s.x_m,
        "stateEstimate.y": s.y_m,
        "stateEstimate.z": s.z_m,
        "stateEstimate.yaw": s.yaw_deg,
        "kalman.varPX": s.var_m2,
        "kalman.varPY": s.var_m2,
        "kalman.varPZ": s.var_m2,
        "pm.vbat": s.vbat_v,
    }
    return float(table[full])


def _pack(type_id: int, value: float) -> bytes:
    """``value`` as log type ``type_id`` (C conversion: truncate, wrap integers)."""
    fmt, size = LOG_TYPES[type_id]
    if fmt in ("<f", "<e"):
        v = value if math.isfinite(value) else 0.0
        if fmt == "<e":
            v = max(-65504.0, min(65504.0, v))
        return struct.pack(fmt, v)
    iv = int(value) if math.isfinite(value) else 0
    return (iv & ((1 << (8 * size)) - 1)).to_bytes(size, "little")


@dataclass
class _LogBlock:
    ops: list[tuple[int, int]] = field(default_factory=list)  # (variable index, fetch type)
    period_s: float = 0.0
    running: bool = False
    next_due: float = 0.0
    sent: int = 0

    def length(self) -> int:
        return sum(LOG_TYPES[t][1] for _, t in self.ops)


class CrtpEndpoint:
    """One simulated Crazyflie on ``udp://127.0.0.1:<port>``.

    Args:
        port: UDP port on 127.0.0.1 (0: any free one; see :attr:`port`, :attr:`uri`).
        on_command: called with every :class:`Command` (hover setpoints, watchdog and stop
            transitions), from the endpoint's thread; keep it short.
        on_reset: called when ``kalman.resetEstimation`` is written non-zero.
        sensor_source: if given, asked for the :class:`SensorValues` at each log sample;
            otherwise the values last given to :meth:`set_sensors` are used.

    Use it as a context manager, or call :meth:`start` and :meth:`close`.
    """

    def __init__(
        self,
        port: int = 0,
        *,
        on_command: Callable[[Command], None] | None = None,
        on_reset: Callable[[], None] | None = None,
        sensor_source: Callable[[], SensorValues] | None = None,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", port))
        self.port: int = self._sock.getsockname()[1]
        self.uri = f"udp://127.0.0.1:{self.port}"
        self._on_command = on_command
        self._on_reset = on_reset
        self._source = sensor_source
        self._sensors = SensorValues()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._clock = clock
        self._peer: tuple[str, int] | None = None
        self._last_rx = -math.inf
        self._last_setpoint = -math.inf
        self._mode: CommandMode = "stop"
        self._last_hover: Command | None = None
        self._blocks: dict[int, _LogBlock] = {}
        self._log_toc = [_TocEntry(g, n, t) for g, n, t in LOG_TOC]
        self._log_crc = _toc_crc(self._log_toc)
        self._param_toc = [_TocEntry(g, n, t) for g, n, t, _ in PARAM_TOC]
        self._param_crc = _toc_crc(self._param_toc)
        self._param_values: list[float] = [float(v) for *_, v in PARAM_TOC]
        self.counters: dict[str, int] = {
            "datagrams_in": 0,
            "datagrams_out": 0,
            "malformed": 0,
            "unsupported": 0,
            "log_packets": 0,
            "log_toc_items": 0,
            "param_toc_items": 0,
            "setpoints": 0,
            "estimator_resets": 0,
        }
        self.last_command: Command | None = None

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> CrtpEndpoint:
        """Start the server thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name=f"crtp-{self.port}")
            self._thread.daemon = True
            self._thread.start()
        return self

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the server thread (within ``timeout_s``) and close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        self._sock.close()

    def __enter__(self) -> CrtpEndpoint:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- vehicle side -----------------------------------------------------------------------
    def set_sensors(self, values: SensorValues) -> None:
        """Hand the latest sensor values to the endpoint (thread-safe: one reference swap)."""
        self._sensors = values

    def now_s(self) -> float:
        """Endpoint time [s]: ``clock()`` when given (a simulation's time), else seconds since
        it was created (the log timestamps' clock)."""
        if self._clock is not None:
            return float(self._clock())
        return time.monotonic() - self._t0

    @property
    def log_blocks_running(self) -> int:
        """How many log blocks are currently started."""
        return sum(1 for b in list(self._blocks.values()) if b.running)

    # -- server loop ------------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            due = [b.next_due for b in self._blocks.values() if b.running]
            wait = min([LOOP_MAX_WAIT_S, *(d - now for d in due)])
            self._sock.settimeout(max(wait, 0.0005))
            try:
                data, addr = self._sock.recvfrom(256)
            except TimeoutError:
                pass
            except OSError:
                if self._stop.is_set():
                    return
                continue
            else:
                self._receive(data, addr)
            self._run_log_blocks()
            self._watchdog()

    def _send(self, port: int, channel: int, payload: bytes, addr: tuple[str, int] | None) -> None:
        if addr is None or len(payload) > MAX_PAYLOAD:
            return
        header = ((port & 0xF) << 4) | 0x0C | (channel & 0x3)
        try:
            self._sock.sendto(bytes([header]) + payload, addr)
            self.counters["datagrams_out"] += 1
        except OSError:
            pass

    def _receive(self, data: bytes, addr: tuple[str, int]) -> None:
        self.counters["datagrams_in"] += 1
        if not 1 <= len(data) <= 1 + MAX_PAYLOAD:
            self.counters["malformed"] += 1
            return
        self._peer = addr
        self._last_rx = time.monotonic()
        header, payload = data[0], data[1:]
        port, channel = header >> 4, header & 0x3
        try:
            handled = self._dispatch(port, channel, payload, addr)
        except (struct.error, IndexError, UnicodeDecodeError, ValueError):
            self.counters["malformed"] += 1
            return
        if not handled:
            self.counters["unsupported"] += 1

    def _dispatch(self, port: int, channel: int, p: bytes, addr: tuple[str, int]) -> bool:
        if (port << 4 | channel) == 0xF3:  # null packet
            self._send(PORT_LINK, 3, b"", addr)
            return True
        if port == PORT_LINK:
            return self._link(channel, p, addr)
        if port == PORT_PLATFORM:
            return self._platform(channel, p, addr)
        if port == PORT_MEM:
            return self._mem(channel, p, addr)
        if port == PORT_LOG:
            return self._log(channel, p, addr)
        if port == PORT_PARAM:
            return self._param(channel, p, addr)
        if port == PORT_COMMANDER_GENERIC:
            return self._generic_commander(channel, p)
        if port == PORT_COMMANDER:
            thrust = struct.unpack("<fffH", p[:14])[3]
            if thrust == 0:
                self._command("stop", 0.0, 0.0, 0.0, 0.0)
                return True
            return False
        return False

    # -- services ---------------------------------------------------------------------------
    def _link(self, channel: int, p: bytes, addr: tuple[str, int]) -> bool:
        if channel == 0:  # echo
            self._send(PORT_LINK, 0, p, addr)
        elif channel == 1:  # source
            self._send(PORT_LINK, 1, b"Bitcraze Crazyflie".ljust(MAX_PAYLOAD, b"\0"), addr)
        return True  # sink (2): ignored

    def _platform(self, channel: int, p: bytes, addr: tuple[str, int]) -> bool:
        if channel != 1:
            return channel == 0  # platform commands (continuous wave, notification): ignored
        cmd = p[0]
        if cmd == 0:
            self._send(PORT_PLATFORM, 1, bytes([0, PROTOCOL_VERSION]), addr)
        elif cmd == 1:
            self._send(PORT_PLATFORM, 1, bytes([1]) + FIRMWARE_VERSION.encode()[:29], addr)
        elif cmd == 2:
            self._send(PORT_PLATFORM, 1, bytes([2]) + DEVICE_TYPE.encode(), addr)
        else:
            return False
        return True

    def _mem(self, channel: int, p: bytes, addr: tuple[str, int]) -> bool:
        if channel == 0 and p[0] == 1:  # number of memories: none
            self._send(PORT_MEM, 0, bytes([1, 0]), addr)
            return True
        return False

    def _toc(
        self,
        port: int,
        p: bytes,
        addr: tuple[str, int],
        entries: list[_TocEntry],
        crc: int,
        extra: bytes,
    ) -> bool:
        cmd = p[0]
        if cmd == TOC_INFO_V2:
            self._send(port, 0, struct.pack("<BHI", cmd, len(entries), crc) + extra, addr)
            return True
        if cmd == TOC_ITEM_V2:
            ident = struct.unpack("<H", p[1:3])[0]
            if ident >= len(entries):
                self._send(port, 0, bytes([cmd]), addr)
                return True
            e = entries[ident]
            body = struct.pack("<BHB", cmd, ident, e.type_id)
            self._send(port, 0, body + f"{e.group}\0{e.name}\0".encode(), addr)
            key = "log_toc_items" if port == PORT_LOG else "param_toc_items"
            self.counters[key] += 1
            return True
        return False  # v1 TOC: removed from the firmware's log; not served for params either

    def _log(self, channel: int, p: bytes, addr: tuple[str, int]) -> bool:
        if channel == 0:
            extra = bytes([LOG_MAX_BLOCKS, LOG_MAX_OPS])
            return self._toc(PORT_LOG, p, addr, self._log_toc, self._log_crc, extra)
        if channel != 1:
            return False
        cmd = p[0]
        block_id = p[1] if len(p) > 1 else 0
        if cmd == LOG_CREATE_V2:
            ret = self._log_create(block_id, p[2:])
        elif cmd == LOG_APPEND_V2:
            ret = self._log_append(block_id, p[2:])
        elif cmd == LOG_START:
            ret = self._log_start(block_id, p[2] * 10)
        elif cmd == LOG_START_V2:
            ret = self._log_start(block_id, struct.unpack("<H", p[2:4])[0])
        elif cmd == LOG_STOP:
            ret = self._log_stop(block_id)
        elif cmd == LOG_DELETE:
            ret = errno.ENOENT if self._blocks.pop(block_id, None) is None else 0
        elif cmd == LOG_RESET:
            self._blocks.clear()
            ret = 0
        else:
            ret = errno.ENOEXEC
        self._send(PORT_LOG, 1, bytes([cmd, block_id, ret]), addr)
        return True

    def _log_create(self, block_id: int, settings: bytes) -> int:
        if block_id in self._blocks:
            return errno.EEXIST
        if len(self._blocks) >= LOG_MAX_BLOCKS:
            return errno.ENOMEM
        self._blocks[block_id] = _LogBlock()
        return self._log_append(block_id, settings)

    def _log_append(self, block_id: int, settings: bytes) -> int:
        block = self._blocks.get(block_id)
        if block is None:
            return errno.ENOENT
        for k in range(len(settings) // 3):
            fetch_byte, var_id = struct.unpack("<BH", settings[3 * k : 3 * k + 3])
            fetch = fetch_byte & 0x0F
            if fetch not in LOG_TYPES:
                return errno.ENOENT
            if block.length() + LOG_TYPES[fetch][1] > LOG_MAX_LEN:
                return errno.E2BIG
            if sum(len(b.ops) for b in self._blocks.values()) >= LOG_MAX_OPS:
                return errno.ENOMEM
            if var_id == LOG_MEMORY_VAR_ID or var_id >= len(self._log_toc):
                return errno.ENOENT
            block.ops.append((var_id, fetch))
        return 0

    def _log_start(self, block_id: int, period_ms: int) -> int:
        block = self._blocks.get(block_id)
        if block is None:
            return errno.ENOENT
        now = time.monotonic()
        if period_ms > 0:
            block.period_s = period_ms / 1000.0
            block.running = True
            block.next_due = now + block.period_s
        else:  # single shot
            self._emit(block_id, block)
        return 0

    def _log_stop(self, block_id: int) -> int:
        block = self._blocks.get(block_id)
        if block is None:
            return errno.ENOENT
        block.running = False
        return 0

    def _run_log_blocks(self) -> None:
        now = time.monotonic()
        if self._blocks and now - self._last_rx > LINK_TIMEOUT_S:
            self._blocks.clear()  # the firmware resets logging when the link is gone
            return
        for block_id, block in list(self._blocks.items()):
            if block.running and now >= block.next_due:
                self._emit(block_id, block)
                block.next_due += block.period_s
                if block.next_due < now:  # fell behind by more than a period: skip ahead
                    block.next_due = now + block.period_s

    def _emit(self, block_id: int, block: _LogBlock) -> None:
        s = self._source() if self._source is not None else self._sensors
        ts = int(self.now_s() * 1000) & 0xFFFFFF
        body = bytearray([block_id, ts & 0xFF, (ts >> 8) & 0xFF, (ts >> 16) & 0xFF])
        for var_id, fetch in block.ops:
            body += _pack(fetch, _log_value(s, self._log_toc[var_id].full))
        self._send(PORT_LOG, 2, bytes(body), self._peer)
        block.sent += 1
        self.counters["log_packets"] += 1

    def _param(self, channel: int, p: bytes, addr: tuple[str, int]) -> bool:
        if channel == 0:
            return self._toc(PORT_PARAM, p, addr, self._param_toc, self._param_crc, b"")
        if channel == 1:  # read
            ident = struct.unpack("<H", p[:2])[0]
            if ident >= len(self._param_toc):
                self._send(PORT_PARAM, 1, p[:2] + bytes([errno.ENOENT]), addr)
                return True
            self._send(PORT_PARAM, 1, p[:2] + b"\0" + self._param_bytes(ident), addr)
            return True
        if channel == 2:  # write
            ident = struct.unpack("<H", p[:2])[0]
            if ident >= len(self._param_toc):
                self._send(PORT_PARAM, 2, p[:2] + bytes([errno.ENOENT]), addr)
                return True
            e = self._param_toc[ident]
            if e.type_id & PARAM_RONLY:
                return True  # the firmware ignores writes to read-only parameters
            fmt = PARAM_FORMATS[e.type_id & 0x0F]
            (value,) = struct.unpack(fmt, p[2 : 2 + struct.calcsize(fmt)])
            self._param_write(ident, float(value))
            self._send(PORT_PARAM, 2, p[: 2 + struct.calcsize(fmt)], addr)
            self._param_after_write(ident)
            return True
        if channel == 3 and p[0] == 0:  # set by name: [0, group\0name\0, type, value]
            group, name, rest = p[1:].split(b"\0", 2)
            names = p[1 : 3 + len(group) + len(name)]
            full = f"{group.decode()}.{name.decode()}"
            idx = next((i for i, e in enumerate(self._param_toc) if e.full == full), None)
            if idx is None:
                err = errno.ENOENT
            elif rest[0] != (self._param_toc[idx].type_id & ~PARAM_RONLY):
                err = errno.EINVAL
            elif self._param_toc[idx].type_id & PARAM_RONLY:
                err = errno.EACCES
            else:
                fmt = PARAM_FORMATS[rest[0] & 0x0F]
                (value,) = struct.unpack(fmt, rest[1 : 1 + struct.calcsize(fmt)])
                self._param_write(idx, float(value))
                self._param_after_write(idx)
                err = 0
            self._send(PORT_PARAM, 3, bytes([0]) + names + bytes([err]), addr)
            return True
        return False

    def _param_bytes(self, ident: int) -> bytes:
        fmt = PARAM_FORMATS[self._param_toc[ident].type_id & 0x0F]
        v = self._param_values[ident]
        return struct.pack(fmt, v if fmt in ("<e", "<f", "<d") else int(v))

    def _param_write(self, ident: int, value: float) -> None:
        self._param_values[ident] = value

    def _param_after_write(self, ident: int) -> None:
        e = self._param_toc[ident]
        if e.full == "kalman.resetEstimation" and self._param_values[ident] != 0:
            self.counters["estimator_resets"] += 1
            self._param_values[ident] = 0.0  # the estimator clears the flag once it has reset
            if self._on_reset is not None:
                self._on_reset()

    def param_value(self, full_name: str) -> float:
        """The current value of parameter ``group.name`` (KeyError if unknown)."""
        for i, e in enumerate(self._param_toc):
            if e.full == full_name:
                return self._param_values[i]
        raise KeyError(full_name)

    # -- commander --------------------------------------------------------------------------
    def _generic_commander(self, channel: int, p: bytes) -> bool:
        if channel == 1:  # meta commands: notify-setpoint-stop only relaxes priority
            return p[0] == 0
        if channel != 0:
            return False
        kind = p[0]
        if kind == STOP_TYPE:
            self._command("stop", 0.0, 0.0, 0.0, 0.0)
            return True
        if kind in (HOVER_TYPE, LEGACY_HOVER_TYPE):
            if len(p) != 17:
                raise ValueError("hover packet of the wrong size")
            vx, vy, yawrate, z = struct.unpack("<ffff", p[1:17])
            if not all(math.isfinite(v) for v in (vx, vy, yawrate, z)):
                raise ValueError("non-finite hover setpoint")
            if kind == LEGACY_HOVER_TYPE:
                yawrate = -yawrate  # the firmware's legacyHoverDecoder negates it
            self.counters["setpoints"] += 1
            self._command("hover", vx, vy, yawrate, z)
            return True
        return False

    def _command(self, mode: CommandMode, vx: float, vy: float, yaw: float, z: float) -> None:
        cmd = Command(mode, float(vx), float(vy), float(yaw), float(z), self.now_s())
        if mode == "hover":
            self._last_setpoint = time.monotonic()
            self._last_hover = cmd
        self._mode = mode
        self.last_command = cmd
        if self._on_command is not None:
            self._on_command(cmd)

    def _watchdog(self) -> None:
        if self._mode == "stop":
            return
        age = time.monotonic() - self._last_setpoint
        if age > WATCHDOG_STOP_S:
            self._command("stop", 0.0, 0.0, 0.0, 0.0)
        elif age > WATCHDOG_LEVEL_S and self._mode == "hover":
            z = self._last_hover.z_m if self._last_hover is not None else 0.0
            self._command("level", 0.0, 0.0, 0.0, z)

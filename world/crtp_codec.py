"""CRTP as the Crazyflie firmware speaks it, for the simulated Crazyflie (:mod:`world.crtp`).

The port numbers and commands, the log and parameter tables (TOCs) with their types and
CRCs, and the values the simulated Crazyflie exchanges with its vehicle: the decks' and the
estimator's :class:`SensorValues` and the commander's :class:`Command`.

Log variables (``range.*`` uint16 mm, 32767 = no return; ``stateEstimate.*`` float, yaw in
degrees CCW; ``kalman.varP*`` float m²; ``pm.vbat`` float V) are read from
:class:`SensorValues`. ``Command.yaw_rate_dps`` is the firmware's
``setpoint.attitudeRate.yaw``: degrees per second, positive counter-clockwise seen from above.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import Literal

PROTOCOL_VERSION = 10
FIRMWARE_VERSION = "2025.02-nanoswarm-sim"
DEVICE_TYPE = "CF21"
MAX_PAYLOAD = 30
LOG_MAX_LEN = 26
LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128
NO_RETURN_MM = 32767

# ports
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
class TocEntry:
    group: str
    name: str
    type_id: int

    @property
    def full(self) -> str:
        return f"{self.group}.{self.name}"


def toc_crc(entries: list[TocEntry]) -> int:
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


def log_value(s: SensorValues, full: str) -> float:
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


def pack(type_id: int, value: float) -> bytes:
    """``value`` as log type ``type_id`` (C conversion: truncate, wrap integers)."""
    fmt, size = LOG_TYPES[type_id]
    if fmt in ("<f", "<e"):
        v = value if math.isfinite(value) else 0.0
        if fmt == "<e":
            v = max(-65504.0, min(65504.0, v))
        return struct.pack(fmt, v)
    iv = int(value) if math.isfinite(value) else 0
    return (iv & ((1 << (8 * size)) - 1)).to_bytes(size, "little")

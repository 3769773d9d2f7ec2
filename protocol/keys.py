"""Key expressions of a run. Everything lives under ``nanoswarm/<run>/``.

| key | from → to | message |
|---|---|---|
| ``uav/<id>/sensor`` | world → agent ``id`` | :class:`~protocol.messages.SensorFrame` |
| ``uav/<id>/setpoint`` | agent ``id`` → world | :class:`~protocol.messages.Setpoint` |
| ``telemetry/<id>`` | agent ``id`` → monitor | :class:`~protocol.messages.Telemetry` |
| ``truth`` | world → monitor (observers only) | :class:`~protocol.messages.Truth` |
| ``alive/<role>/<id>`` | liveliness tokens | (none) |

An agent subscribes only to its own ``uav/<id>/sensor``: it cannot reach truth. A receiver
takes a message only if the id in it is the id in its key (:func:`uav_of`).
"""

from __future__ import annotations

ROOT = "nanoswarm"


def _check(part: str) -> str:
    if not part or any(ch in part for ch in "/*$?#"):
        raise ValueError(f"invalid key segment {part!r}")
    return part


def run_prefix(run: str) -> str:
    return f"{ROOT}/{_check(run)}"


def sensor(run: str, uav: int) -> str:
    return f"{run_prefix(run)}/uav/{int(uav)}/sensor"


def setpoint(run: str, uav: int) -> str:
    return f"{run_prefix(run)}/uav/{int(uav)}/setpoint"


def setpoints_all(run: str) -> str:
    return f"{run_prefix(run)}/uav/*/setpoint"


def telemetry(run: str, uav: int) -> str:
    return f"{run_prefix(run)}/telemetry/{int(uav)}"


def telemetry_all(run: str) -> str:
    return f"{run_prefix(run)}/telemetry/*"


def truth(run: str) -> str:
    return f"{run_prefix(run)}/truth"


def alive(run: str, role: str, ident: int | str = 0) -> str:
    return f"{run_prefix(run)}/alive/{_check(role)}/{_check(str(ident))}"


def alive_all(run: str) -> str:
    return f"{run_prefix(run)}/alive/**"


def parse_alive(key: str) -> tuple[str, str] | None:
    """``(role, id)`` of a liveliness key, or None if it is not one."""
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "alive":
        return None
    return parts[3], parts[4]


def uav_of(key: str) -> int | None:
    """The UAV id in a ``uav/<id>/...`` or ``telemetry/<id>`` key, or None if it has none."""
    parts = key.split("/")
    if len(parts) >= 4 and parts[0] == ROOT and parts[2] in ("uav", "telemetry"):
        ident = parts[3]
        if ident.isascii() and ident.isdigit() and len(ident) < 8:
            return int(ident)
    return None


def monitor_done(run: str) -> str:
    """The monitor's acknowledgement that it received the world's final tick."""
    return f"{run_prefix(run)}/monitor/done"


def progress(run: str) -> str:
    """The monitor's progress reports (sim time, coverage) for the launcher."""
    return f"{run_prefix(run)}/progress"

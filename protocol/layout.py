"""The start layout an operator gives the agents: where each UAV was put down.

Text form (a command-line argument): ``x,y,yaw;x,y,yaw;...`` — agent 0's start pose first,
x and y in metres and yaw in radians, all in one frame (the floor plan's). See
`agent.swarm.Swarm.layout_prior` for what the agents do with it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable


def parse_layout(text: str) -> tuple[tuple[float, float, float], ...]:
    """``'x,y,yaw;...'`` → start poses; `ValueError` names what is wrong."""
    out = []
    for k, item in enumerate(text.split(";")):
        parts = item.split(",")
        try:
            x, y, yaw = (float(v) for v in parts)
        except ValueError:
            raise ValueError(f"start {k} {item!r}: expected three numbers x,y,yaw") from None
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            raise ValueError(f"start {k} {item!r}: not finite")
        out.append((x, y, yaw))
    return tuple(out)


def format_layout(starts: Iterable[Iterable[float]]) -> str:
    """The `parse_layout` text of ``(K, 3)`` start poses (exact: Python's float repr)."""
    return ";".join(",".join(repr(float(v)) for v in pose) for pose in starts)

"""The paper's LRF collision avoidance (its section 3).

"The UAV is programmed to move away from any obstacle it detects when the distance to the
obstacle is lower than a preset threshold." For each horizontal beam closer than
``threshold_m`` the UAV gets a body-frame velocity away from it, growing linearly from 0 at
the threshold to ``gain`` [m/s] at contact.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: body-frame unit vectors of the beams: front, back, left, right
BEAM_DIRS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def lrf_repulsion(
    ranges_m: NDArray[np.float64], threshold_m: float, gain: float
) -> NDArray[np.float64]:
    """Body-frame velocity (vx, vy) [m/s] away from beams ``(4,)`` [m] shorter than the threshold.

    ``nan`` or ``inf`` ranges (no return) push nothing.
    """
    r = np.asarray(ranges_m, dtype=np.float64)[:4]
    r = np.where(np.isfinite(r), r, np.inf)
    push = gain * np.clip((threshold_m - r) / threshold_m, 0.0, 1.0)
    v: NDArray[np.float64] = -(push[:, None] * BEAM_DIRS).sum(axis=0)
    return v

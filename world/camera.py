"""The camera footprint of the paper (its figure 2).

The camera looks ahead: its field of view is a rectangle centred at
x_c = x + r_c [cos θ, sin θ], of extent ``w`` along the heading v1 = [cos θ, sin θ] and ``l``
across it along v2 = [−sin θ, cos θ]. Defaults: r_c = 0.5 m, w = 0.6 m, l = 0.8 m (a
downward-tilted camera at about 0.5 m height with a ~80° field of view).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

R_C_M = 0.5
W_M = 0.6
L_M = 0.8


def in_footprint(
    points: NDArray[np.float64],
    pose: NDArray[np.float64],
    r_c: float = R_C_M,
    w: float = W_M,
    l: float = L_M,  # noqa: E741
) -> NDArray[np.bool_]:
    """Whether each point ``(K, 2)`` [m] is in the view of a UAV at ``pose`` (x, y, θ)."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = np.cos(th), np.sin(th)
    d = np.asarray(points, dtype=np.float64).reshape(-1, 2) - (x + r_c * c, y + r_c * s)
    along = d[:, 0] * c + d[:, 1] * s
    across = -d[:, 0] * s + d[:, 1] * c
    result: NDArray[np.bool_] = (np.abs(along) <= w / 2) & (np.abs(across) <= l / 2)
    return result


def footprint_corners(
    pose: NDArray[np.float64],
    r_c: float = R_C_M,
    w: float = W_M,
    l: float = L_M,  # noqa: E741
) -> NDArray[np.float64]:
    """The rectangle's four corners ``(4, 2)`` [m], counter-clockwise."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    v1 = np.array([np.cos(th), np.sin(th)])
    v2 = np.array([-np.sin(th), np.cos(th)])
    c = np.array([x, y]) + r_c * v1
    return np.array(
        [c + sa * w / 2 * v1 + sb * l / 2 * v2 for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    )

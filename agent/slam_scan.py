"""The four-beam scan window: the last ``k`` ticks of the Multi-ranger's four horizontal
beams, moved by the odometry into the latest body frame so that together they form a scan.

Body frame: x forward, y left, yaw counter-clockwise [rad]; ranges and points in metres.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

import agent._slam as _kernels

FloatArray = NDArray[np.float64]

#: Body-frame beam directions of the Multi-ranger's horizontal sensors [rad]:
#: front, back, left, right.
BEAM_ANGLES = np.array([0.0, math.pi, math.pi / 2.0, -math.pi / 2.0])


class ScanAccumulator:
    """The last ``k`` ticks of four-beam ranges, turned into one scan in the latest body frame.

    Stores per tick the four ranges [m] (nan = no return) and the estimator's pose
    (odometry frame) as float32: ``k * 28`` bytes. :meth:`scan` moves every stored beam's
    sensor origin and hit point into the body frame of the latest tick with the odometry
    motion ``inv(odom_latest) * odom_j``: over a window of a couple of seconds the flow deck's
    error is millimetres, so the accumulated scan is nearly as rigid as a real one.
    """

    def __init__(self, k: int, beam_angles: FloatArray = BEAM_ANGLES) -> None:
        self.k = k
        self.beam_angles = np.ascontiguousarray(beam_angles, dtype=np.float64)
        nb = len(self.beam_angles)
        self.ranges = np.full((k, nb), np.nan, dtype=np.float32)
        self.poses = np.zeros((k, 3), dtype=np.float32)
        self.count = 0
        #: ``(B, 2)`` unit vectors of the beams in the body frame
        self.dirs = np.stack([np.cos(self.beam_angles), np.sin(self.beam_angles)], axis=1)

    def push(self, ranges_m: FloatArray, odom_pose: tuple[float, float, float]) -> None:
        """Add one tick: ranges [m] (nan = no return) and the odometry pose (x, y, yaw)."""
        i = self.count % self.k
        self.ranges[i] = ranges_m
        self.poses[i] = odom_pose
        self.count += 1

    def __len__(self) -> int:
        return min(self.count, self.k)

    def scan(self) -> tuple[FloatArray, FloatArray]:
        """The accumulated scan in the latest body frame [m]: ``(origins, hits)``, the
        ``(N, 2)`` sensor positions and hit points of the beams with a return, newest tick
        first (the C kernel ``ns_scan``, ``agent/csrc/slam.c``)."""
        cap = self.k * len(self.beam_angles)
        origins, hits = np.empty((cap, 2)), np.empty((cap, 2))
        n = _kernels.scan(
            self.ranges, self.poses, self.beam_angles, self.k, len(self.beam_angles), self.count,
            origins, hits,
        )  # fmt: skip
        return origins[:n], hits[:n]

    def nbytes(self) -> int:
        """Bytes of state held."""
        return int(self.ranges.nbytes + self.poses.nbytes)

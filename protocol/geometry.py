"""Shared planar geometry: SE(2) poses and transforms, angle wrapping, and map frames.

Every package uses these (agent, world, deploy); nothing re-derives them inline.

A pose or transform is a ``(3,)`` float array ``(x, y, theta)`` [m, m, rad], ``theta``
wrapped to (−π, π]. ``T_a<-b`` maps coordinates in frame ``b`` into frame ``a``:
``p_a = R(theta) p_b + (x, y)``. Composition follows the arrows:
``compose(T_a<-b, T_b<-c) == T_a<-c`` and ``invert(T_a<-b) == T_b<-a``.

A map frame (:class:`MapFrame`) is a square grid of ``size`` × ``size`` cells of ``cell_m``
metres whose centre is the frame's origin: the cell of point ``(x, y)`` is
``(row, col) = (floor(y / cell_m + size / 2), floor(x / cell_m + size / 2))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def wrap_angle(theta: ArrayLike) -> FloatArray:
    """Angles [rad] wrapped to (−π, π] (element-wise; returns an array, 0-d for a scalar)."""
    a = np.asarray(theta, dtype=np.float64)
    w: FloatArray = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return w


def se2(x: float, y: float, theta: float) -> FloatArray:
    """The transform ``(x, y, theta)`` [m, m, rad] as a ``(3,)`` array, theta wrapped."""
    return np.array([x, y, float(wrap_angle(theta))], dtype=np.float64)


def identity() -> FloatArray:
    """The identity transform."""
    return np.zeros(3, dtype=np.float64)


def as_tuple(T: ArrayLike) -> tuple[float, float, float]:
    """``(x, y, theta)`` as plain floats."""
    t = np.asarray(T, dtype=np.float64).reshape(3)
    return float(t[0]), float(t[1]), float(t[2])


def rotation(theta: float) -> FloatArray:
    """The 2×2 rotation matrix R(theta)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]], dtype=np.float64)


def compose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """``a ∘ b``: apply ``b`` first, then ``a`` (``T_x<-y ∘ T_y<-z = T_x<-z``)."""
    ta = np.asarray(a, dtype=np.float64).reshape(3)
    tb = np.asarray(b, dtype=np.float64).reshape(3)
    xy = rotation(ta[2]) @ tb[:2] + ta[:2]
    return np.array([xy[0], xy[1], float(wrap_angle(ta[2] + tb[2]))], dtype=np.float64)


def invert(a: ArrayLike) -> FloatArray:
    """The inverse transform (``T_a<-b`` → ``T_b<-a``)."""
    t = np.asarray(a, dtype=np.float64).reshape(3)
    xy = -(rotation(-t[2]) @ t[:2])
    return np.array([xy[0], xy[1], float(wrap_angle(-t[2]))], dtype=np.float64)


def between(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """``invert(a) ∘ b``: with ``a``, ``b`` poses in one frame, ``b`` expressed in ``a``'s frame."""
    return compose(invert(a), b)


def apply_points(T: ArrayLike, points: ArrayLike) -> FloatArray:
    """Points ``(N, 2)`` [m] mapped through ``T`` (``p' = R p + t``), vectorised."""
    t = np.asarray(T, dtype=np.float64).reshape(3)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out: FloatArray = p @ rotation(t[2]).T + t[:2]
    return out


def apply_poses(T: ArrayLike, poses: ArrayLike) -> FloatArray:
    """Poses ``(N, 3)`` or ``(3,)`` (x, y, heading) re-expressed through ``T``; same shape back."""
    t = np.asarray(T, dtype=np.float64).reshape(3)
    q = np.asarray(poses, dtype=np.float64)
    flat = q.reshape(-1, 3)
    out = np.empty_like(flat)
    out[:, :2] = apply_points(t, flat[:, :2])
    out[:, 2] = wrap_angle(flat[:, 2] + t[2])
    res: FloatArray = out.reshape(q.shape)
    return res


def apply_poses_each(T: ArrayLike, poses: ArrayLike) -> FloatArray:
    """Pose ``k`` of ``(K, 3)`` re-expressed through transform ``k`` of ``(K, 3)``, all at once
    (the same numbers as `apply_poses` one pair at a time)."""
    t = np.asarray(T, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    c, s = np.cos(t[:, 2]), np.sin(t[:, 2])
    R = np.empty((len(t), 2, 2))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1] = c, -s, s, c
    out = np.empty_like(q)
    out[:, :2] = (q[:, None, :2] @ R.transpose(0, 2, 1))[:, 0, :] + t[:, :2]
    out[:, 2] = wrap_angle(q[:, 2] + t[:, 2])
    return out


def transform_error_m_rad(estimate: ArrayLike, truth: ArrayLike) -> tuple[float, float]:
    """Translation error [m] and absolute rotation error [rad] of ``estimate`` against ``truth``.

    Both errors are those of ``invert(truth) ∘ estimate`` in the target frame's units: the
    translation part is ``|t_est − t_true|`` and the rotation part the wrapped angle difference.
    """
    e = np.asarray(estimate, dtype=np.float64).reshape(3)
    t = np.asarray(truth, dtype=np.float64).reshape(3)
    return float(np.hypot(*(e[:2] - t[:2]))), float(abs(wrap_angle(e[2] - t[2])))


def wrap_angle_f(a: float) -> float:
    """`wrap_angle` of one float, without numpy (Python's ``%`` takes the divisor's sign, as
    ``np.mod`` does, so the two agree bit for bit)."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


def wrap_angle_atan2(a: float) -> float:
    """Angle [rad] wrapped to (−π, π] as ``atan2(sin a, cos a)``: the form tinySLAM's pose
    arithmetic uses (it differs from `wrap_angle` in the last bits)."""
    return float(math.atan2(math.sin(a), math.cos(a)))


@dataclass(frozen=True)
class MapFrame:
    """A square grid of ``size`` × ``size`` cells of ``cell_m`` [m], centred on its origin.

    Rows run along y and columns along x: cell ``(row, col)`` covers
    ``x ∈ [(col − size/2)·cell_m, (col − size/2 + 1)·cell_m)`` and likewise in y.
    """

    size: int
    cell_m: float

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """The (row, col) of the cell holding point ``(x, y)`` [m] (may lie off the grid)."""
        half = self.size / 2
        return math.floor(y / self.cell_m + half), math.floor(x / self.cell_m + half)

    def cells_of(self, xy: ArrayLike) -> tuple[IntArray, IntArray]:
        """Rows and columns of the cells holding points ``(N, 2)`` [m] (may lie off the grid)."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        half = self.size / 2
        rows = np.floor(p[:, 1] / self.cell_m + half).astype(np.int64)
        cols = np.floor(p[:, 0] / self.cell_m + half).astype(np.int64)
        return rows, cols

    def centre_of(self, row: float, col: float) -> tuple[float, float]:
        """The centre ``(x, y)`` [m] of cell ``(row, col)``."""
        half = self.size / 2
        return (col - half + 0.5) * self.cell_m, (row - half + 0.5) * self.cell_m

    def centres(self) -> FloatArray:
        """The centres [m] of the columns (x), equal to those of the rows (y): ``(size,)``."""
        c: FloatArray = (np.arange(self.size, dtype=np.float64) - self.size / 2 + 0.5) * self.cell_m
        return c

    def contains(self, row: int, col: int) -> bool:
        """Whether cell ``(row, col)`` lies on the grid."""
        return 0 <= row < self.size and 0 <= col < self.size


def compose_atan2(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> tuple[float, float, float]:
    """`compose` of two ``(x, y, theta)`` tuples in scalar math, ``theta`` wrapped by
    `wrap_angle_atan2`: tinySLAM's pose arithmetic (it differs from `compose` in the last bits)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap_angle_atan2(a[2] + b[2]))


def invert_atan2(a: tuple[float, float, float]) -> tuple[float, float, float]:
    """`invert` of an ``(x, y, theta)`` tuple in the arithmetic of `compose_atan2`:
    ``compose_atan2(invert_atan2(a), a) == (0, 0, 0)`` up to rounding."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], wrap_angle_atan2(-a[2]))


def apply_points_f(pose: tuple[float, float, float], points: FloatArray) -> FloatArray:
    """`apply_points` with the rotation's cosine and sine in scalar math, each coordinate
    summed as ``x + c px − s py`` (tinySLAM's order; it differs from `apply_points` in the last
    bits): ``(N, 2)`` points [m] from the frame of ``pose`` into its parent frame."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = np.empty_like(points, dtype=np.float64)
    out[:, 0] = pose[0] + c * points[:, 0] - s * points[:, 1]
    out[:, 1] = pose[1] + s * points[:, 0] + c * points[:, 1]
    return out


def axis_index(frame: MapFrame, v: ArrayLike) -> FloatArray:
    """``floor(v / cell_m + size / 2)`` element-wise, as floats: the row of each y or the
    column of each x [m] in ``frame``, for arrays of any shape (non-finite values stay so)."""
    out: FloatArray = np.floor(np.asarray(v, dtype=np.float64) / frame.cell_m + frame.size / 2)
    return out


def axis_centre(frame: MapFrame, index: ArrayLike) -> FloatArray:
    """``(index − size/2 + ½)·cell_m`` element-wise: the centre [m] of each row (its y) or
    column (its x) of ``frame``, for index arrays of any shape."""
    out: FloatArray = (np.asarray(index, dtype=np.float64) - frame.size / 2 + 0.5) * frame.cell_m
    return out


def in_frame(pose: ArrayLike, points: ArrayLike) -> FloatArray:
    """Points ``(..., 2)`` [m] expressed in the frame of ``pose``: ``R(−theta) (p − (x, y))``.

    It subtracts first, then rotates (``apply_points(invert(pose), p)`` rotates first: the
    same points but for the last bits).
    """
    t = np.asarray(pose, dtype=np.float64).reshape(3)
    c, s = math.cos(t[2]), math.sin(t[2])
    d = np.asarray(points, dtype=np.float64) - t[:2]
    out: FloatArray = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)
    return out


def centres_of(frame: MapFrame, rows: ArrayLike, cols: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """`MapFrame.centre_of` element-wise: the centres x and y [m] of cells ``(rows, cols)``
    (arrays of one shape, any)."""
    half = frame.size / 2
    x: FloatArray = (np.asarray(cols, dtype=np.float64) - half + 0.5) * frame.cell_m
    y: FloatArray = (np.asarray(rows, dtype=np.float64) - half + 0.5) * frame.cell_m
    return x, y


def wrap_angles_atan2(a: ArrayLike) -> FloatArray:
    """Angles [rad] wrapped to (−π, π] as ``arctan2(sin a, cos a)``, element-wise: the form
    the world's motion, its flow-deck model and the monitor's frames use (`wrap_angle_atan2`
    of each element)."""
    x = np.asarray(a, dtype=np.float64)
    out: FloatArray = np.arctan2(np.sin(x), np.cos(x))
    return out

"""What four beams pin down: the grid's phase at the start, and the directions a scan
constrains.

A bilinear read of the map (:class:`agent.slam_match.Scorer`) has its minimum on a cell
centre, so a map should start with the walls the UAV starts against on cell centres
(:func:`grid_phase`); and a scan whose hits all lie on parallel walls says nothing about
translation along them (:func:`constrained_direction`). Points and shifts are map-frame [m].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

import agent._slam as _kernels
from agent.slam_map import MapArray
from agent.slam_scan import BEAM_ANGLES
from protocol.geometry import wrap_angle_atan2

FloatArray = NDArray[np.float64]


def grid_phase(
    ranges_m: FloatArray,
    poses: FloatArray | tuple[float, float, float],
    cell_m: float,
    beam_angles: FloatArray = BEAM_ANGLES,
    max_angle_rad: float = math.radians(30.0),
) -> tuple[float, float]:
    """The shift ``(ox, oy)`` [m] of the map frame from the poses' frame (each within half a
    cell) that puts the walls these first readings meet head-on at cell centres.

    A wall whose face lies on a cell boundary reads, bilinearly, as a trough with a flat
    floor a cell wide, and one near a boundary pulls the pose towards the nearer centre.
    Each axis takes the beams within ``max_angle_rad`` of it (a wall met head-on lies across
    that axis) and the circular mean of their hits' phases, weighted by 1 / range² (the range
    error grows with range); an axis no such beam returns on keeps a shift of 0.

    ``ranges_m``: ``(T, B)`` [m], nan = no return; ``poses``: ``(T, 3)`` the readings' poses
    (x, y [m], yaw [rad]); ``beam_angles``: ``(B,)`` body-frame beam directions [rad].
    """
    r = np.atleast_2d(np.asarray(ranges_m, dtype=np.float64))
    p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    ang = p[:, 2:3] + np.asarray(beam_angles, dtype=np.float64)[None, :]
    ok = np.isfinite(r)
    rr = np.where(ok, r, 0.0)
    hx = p[:, 0:1] + np.cos(ang) * rr
    hy = p[:, 1:2] + np.sin(ang) * rr
    w_all = 1.0 / np.maximum(rr, 0.1) ** 2  # a near wall's range is the sharper
    shift = []
    for coord, along in ((hx, np.abs(np.cos(ang))), (hy, np.abs(np.sin(ang)))):
        use = ok & (along >= math.cos(max_angle_rad))
        if not use.any():
            shift.append(0.0)
            continue
        phase = 2.0 * math.pi * coord[use] / cell_m
        w = w_all[use]
        mean = math.atan2(float((w * np.sin(phase)).sum()), float((w * np.cos(phase)).sum()))
        # a hit at phase pi (mod 2 pi) sits on a cell centre
        shift.append(wrap_angle_atan2(math.pi - mean) / (2.0 * math.pi) * cell_m)
    return shift[0], shift[1]


def constrained_direction(
    grid: MapArray, cell_m: float, points: FloatArray, ratio: float
) -> FloatArray | None:
    """The one direction a scan pins down, if it pins down only one.

    ``points`` ``(N, 2)`` are a scan's hits in the map frame [m]. Around each hit the map's
    gradients point across the wall it lies on; the scan constrains translation along
    ``J = Σ n nᵀ`` of those unit normals. When J's smaller eigenvalue is below ``ratio`` times
    the larger (all hits on parallel walls: a corridor, one wall), translation along the
    walls is free and a match can only slide there: returns the unit vector across them
    (J's main eigenvector). ``None`` when both directions are constrained or nothing is
    known.

    A hit lies in its wall's trough, whose floor is flat across and uneven along the wall:
    the gradient at the hit's own cell points anywhere. Each hit's ``n nᵀ`` is therefore the
    structure tensor of the 3 × 3 cells around it (the sum of their gradients' outer
    products, normalised to trace 1), which sees both flanks of the trough: rank one on a
    straight wall, round at a corner.
    """
    J = _structure(grid, cell_m, points)
    if J is None:
        return None
    w, v = _eigh(J)  # ascending
    if w[1] <= 0.0 or w[0] >= ratio * w[1]:
        return None
    out: FloatArray = v[:, 1]
    return out


def _eigh(J: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``numpy.linalg.eigh`` of the symmetric 2 × 2 ``J``, bit for bit: the C kernel
    ``ns_eigh2`` follows LAPACK's ``dsyevd`` (numpy's for this size), except where LAPACK
    would first rescale a matrix of huge or tiny entries."""
    out = _kernels.eigh2(float(J[0, 0]), float(J[1, 0]), float(J[1, 1]))
    if out is None:
        w, v = np.linalg.eigh(J)
        return w, v
    (w0, w1), (v00, v01, v10, v11) = out
    return np.array([w0, w1]), np.array([[v00, v01], [v10, v11]])


def _structure(grid: MapArray, cell_m: float, points: FloatArray) -> FloatArray | None:
    """``J`` of :func:`constrained_direction` (``None`` when fewer than 3 hits lie on walls):
    the C kernel ``ns_structure`` (``agent/csrc/slam.c``)."""
    if grid.dtype != np.uint8 or grid.ndim != 2 or grid.shape[0] != grid.shape[1]:
        raise ValueError("the map must be a square uint8 array")
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    work = np.empty(3 * len(pts))
    n_on_walls, (jxx, jxy, jyy) = _kernels.structure(
        np.ascontiguousarray(grid), grid.shape[0], cell_m, pts, len(pts), work
    )
    if n_on_walls < 3:
        return None
    return np.array([[jxx, jxy], [jxy, jyy]])

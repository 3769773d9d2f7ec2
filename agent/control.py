"""The coupled position/heading exploration law and the rotation SLAM asks of it.

Frames and units: poses (x [m], y [m], θ [rad, CCW]) and points in the agent's SLAM map
frame; world-frame velocities [m/s] in that frame; yaw rates [rad/s], CCW positive. The
gains are those of `agent.params.ExplorationParams`; `agent.avoidance` turns the law's
command into the body-frame hover setpoint.

The paper's laws ("Position control design", "Heading control design"):

    e_c = x_c,d − x − r_c v1,   θ_d = atan2(e_c),   e_θ = θ_d − θ ∈ (−π, π]
    u   = k_c sech²(k_s e_θ) tanh(k_t‖e_c‖) e_c/‖e_c‖
    u_θ = k_θ sin e_θ / √(1 + cos e_θ)

For |e_θ| < π, sin e / √(1 + cos e) = √2 sin(e/2) exactly (half-angle identities, cos(e/2) > 0),
which is what is evaluated: it is finite at e_θ = π (cos = −1), where it gives the law's peak
√2 k_θ, and odd. The defaults put both gains above their saturations (k_c = 0.4 m/s
against S_x = 0.3 m/s, √2 k_θ = 1.27 rad/s against S_θ = 1 rad/s): the UAV then flies at S_x
while its heading is within about 21° of the target's bearing instead of slowing with every
degree, and turns at S_θ beyond about 104°. A saturation scales a command and keeps its
direction, so the paper's argument still holds with the saturated gains: |e_θ| decreases
monotonically to 0, and then ‖e_c‖ does.

`heading_law`, `position_law` and `exploration_command` accept arrays with leading batch
dimensions, so tests integrate many initial conditions at once; `exploration_command_one`
is the same law for the one pose a tick flies.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agent.params import ExplorationParams
from protocol.geometry import wrap_angle, wrap_angle_f

FloatArray = NDArray[np.float64]
XY = Sequence[float] | FloatArray

SQRT2 = math.sqrt(2.0)


def heading_law(e_theta: ArrayLike, k_theta: float) -> FloatArray:
    """u_θ = k_θ sin e_θ / √(1 + cos e_θ) [rad/s], evaluated as √2 k_θ sin(e_θ/2).

    ``e_theta`` [rad] is wrapped into (−π, π] first; at e_θ = π the law gives +√2 k_θ (the
    paper's discontinuity: −π is the same angle and wraps to +π).
    """
    u: FloatArray = SQRT2 * k_theta * np.sin(0.5 * wrap_angle(e_theta))
    return u


def position_law(
    e_c: ArrayLike, e_theta: ArrayLike, k_c: float, k_s: float, k_t: float
) -> FloatArray:
    """u = k_c sech²(k_s e_θ) tanh(k_t‖e_c‖) e_c/‖e_c‖ [m/s], world frame.

    Args:
        e_c: ``(..., 2)`` camera position error [m]; u = 0 where ‖e_c‖ = 0.
        e_theta: ``(...)`` heading error [rad].
    """
    e = np.asarray(e_c, dtype=np.float64)
    n = np.linalg.norm(e, axis=-1)
    sech2 = 1.0 / np.cosh(k_s * np.asarray(e_theta, dtype=np.float64)) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(n[..., None] > 0.0, e / n[..., None], 0.0)
    u: FloatArray = (k_c * sech2 * np.tanh(k_t * n))[..., None] * unit
    return u


def saturate_norm(v: ArrayLike, limit: float) -> FloatArray:
    """Scale ``(..., 2)`` vectors so that their norm is at most ``limit``."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(n > limit, limit / n, 1.0)
    out: FloatArray = v * s
    return out


def exploration_command(
    pose: ArrayLike, target_xy: ArrayLike, p: ExplorationParams
) -> tuple[FloatArray, FloatArray]:
    """The saturated exploration law: world velocity u ``(..., 2)`` [m/s] and u_θ [rad/s].

    Args:
        pose: ``(..., 3)`` (x, y, θ) [m, m, rad].
        target_xy: ``(..., 2)`` desired camera point x_c,d [m].
        p: the camera offset ``r_c``, the gains, the saturations ``s_x``, ``s_theta`` and
            ``near_guard``: when the target lies closer to the *body* than r_c, no heading
            puts the camera on it without translating, e_θ stays beyond ±π/2 and sech²
            throttles the approach to a crawl. Then the UAV instead faces the target (θ_d =
            bearing from the body) and backs off radially, u = k_c tanh(k_t (r_c − d))
            (x − x_c,d)/d, until d = r_c, where the paper's law takes over (it is ≈ 0
            there). Off: the paper's law everywhere.
    """
    r_c, k_c, k_t = p.r_c, p.k_c, p.k_t
    pp = np.asarray(pose, dtype=np.float64)
    t = np.asarray(target_xy, dtype=np.float64)
    th = pp[..., 2]
    v1 = np.stack([np.cos(th), np.sin(th)], axis=-1)
    e_c = t - pp[..., :2] - r_c * v1
    theta_d = np.arctan2(e_c[..., 1], e_c[..., 0])
    e_th = wrap_angle(theta_d - th)
    u = position_law(e_c, e_th, k_c, p.k_s, k_t)
    ut = heading_law(e_th, p.k_theta)
    ut = np.where(np.linalg.norm(e_c, axis=-1) > 0.0, ut, 0.0)
    if p.near_guard:
        rel = t - pp[..., :2]
        d = np.linalg.norm(rel, axis=-1)
        near = d < r_c
        with np.errstate(invalid="ignore", divide="ignore"):
            away = np.where(d[..., None] > 1e-9, -rel / d[..., None], -v1)
        u_near = (k_c * np.tanh(k_t * (r_c - d)))[..., None] * away
        e_face = wrap_angle(np.arctan2(rel[..., 1], rel[..., 0]) - th)
        ut_near = np.where(d > 1e-9, heading_law(e_face, p.k_theta), 0.0)
        u = np.where(near[..., None], u_near, u)
        ut = np.where(near, ut_near, ut)
    return saturate_norm(u, p.s_x), np.minimum(np.maximum(ut, -p.s_theta), p.s_theta)


def exploration_command_one(
    pose: XY, target_xy: XY, p: ExplorationParams
) -> tuple[FloatArray, float]:
    """`exploration_command` for one pose, in float math (the same formulas, term by term).

    Numpy's per-call overhead dominates on 2-vectors: this is ~10x cheaper per tick.
    """
    r_c, k_c, k_t, k_theta, s_x = p.r_c, p.k_c, p.k_t, p.k_theta, p.s_x
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    tx, ty = float(target_xy[0]), float(target_xy[1])
    c, s = math.cos(th), math.sin(th)
    ex, ey = tx - x - r_c * c, ty - y - r_c * s
    e_th = wrap_angle_f(math.atan2(ey, ex) - th)
    n = math.sqrt(ex * ex + ey * ey)
    if n > 0.0:
        mag = k_c * (1.0 / math.cosh(p.k_s * e_th) ** 2) * math.tanh(k_t * n)
        ux, uy = mag * (ex / n), mag * (ey / n)
        ut = SQRT2 * k_theta * math.sin(0.5 * wrap_angle_f(e_th))
    else:
        ux = uy = ut = 0.0
    if p.near_guard:
        rx, ry = tx - x, ty - y
        d = math.sqrt(rx * rx + ry * ry)
        if d < r_c:
            ax, ay = (-rx / d, -ry / d) if d > 1e-9 else (-c, -s)
            push = k_c * math.tanh(k_t * (r_c - d))
            ux, uy = push * ax, push * ay
            e_face = wrap_angle_f(math.atan2(ry, rx) - th)
            ut = SQRT2 * k_theta * math.sin(0.5 * wrap_angle_f(e_face)) if d > 1e-9 else 0.0
    nu = math.sqrt(ux * ux + uy * uy)
    if nu > s_x:
        ux, uy = ux * (s_x / nu), uy * (s_x / nu)
    return np.array([ux, uy]), min(max(ut, -p.s_theta), p.s_theta)


def scan_turn_due(
    t_s: float, last_scan_start_s: float | None, new_target: bool, interval_s: float
) -> bool:
    """Whether to start a scan turn now: at a new target, at most once per ``interval_s`` [s].

    ``last_scan_start_s`` is the mission time [s] the previous scan turn began (``None``:
    never), so the first target always gets one.
    """
    if not new_target:
        return False
    return last_scan_start_s is None or t_s - last_scan_start_s >= interval_s


def apply_yaw_mode(
    u_world: FloatArray, u_theta: float, t_since_scan_s: float, p: ExplorationParams
) -> tuple[FloatArray, float]:
    """Give SLAM the rotation it needs to beat odometry (four beams see little per tick).

    By ``p.yaw_mode``:

    - ``"off"``: the paper's law unchanged.
    - ``"sweep"``: a steady yaw bias ``p.sweep_rate_rad_s`` is added to u_θ; the heading law
      then settles at a constant lag e_θ* with √2 k_θ sin(e_θ*/2) = −bias, and sech²(k_s e_θ*)
      slows translation accordingly (about ×0.55 for the defaults).
    - ``"scan_turn"``: for ``p.scan_turn_rad / p.scan_turn_rate_rad_s`` seconds after a scan
      turn began (``t_since_scan_s`` ≥ 0; the caller starts one with `scan_turn_due`) the UAV
      hovers and turns in place at ``p.scan_turn_rate_rad_s``; each of the four beams (90°
      apart) sweeps ``p.scan_turn_rad``, so π/2 already draws every bearing once; then the
      law resumes.
    """
    if p.yaw_mode == "sweep":
        return u_world, u_theta + p.sweep_rate_rad_s
    rate = p.scan_turn_rate_rad_s
    if p.yaw_mode == "scan_turn" and 0.0 <= t_since_scan_s * rate < p.scan_turn_rad:
        return np.zeros(2), rate
    return u_world, u_theta

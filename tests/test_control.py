"""The coupled exploration law: error dynamics, heading law, kinematic loop, avoidance."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from numpy.typing import ArrayLike

from agent.avoidance import (
    Obstacles,
    Surroundings,
    agent_repulsion,
    combine_commands,
    exploration_setpoint,
    lrf_avoidance,
    map_obstacle,
    world_to_body,
)
from agent.control import (
    apply_yaw_mode,
    exploration_command,
    heading_law,
    position_law,
    scan_turn_due,
)
from agent.params import ExplorationParams
from protocol.geometry import wrap_angle
from protocol.messages import TICK_S

P = ExplorationParams()  # the values that fly
CELL = 0.1


def _with(**changes: Any) -> ExplorationParams:
    """The flown parameters with ``changes``."""
    return dataclasses.replace(P, **changes)


def error_dynamics(
    e_c: ArrayLike, e_theta: ArrayLike, theta_d: ArrayLike, p: ExplorationParams
) -> tuple[np.ndarray, np.ndarray]:
    """Right-hand side of the paper's error dynamics (eqs. "errors" and "etheta") with the
    flown laws: ė_c = −u − u_θ r_c [−sin(θ_d − e_θ), cos(θ_d − e_θ)],   ė_θ = −u_θ,
    for a constant desired camera point and desired heading θ_d (as in the theorem).
    Shapes: ``e_c (..., 2)``, ``e_theta (...)``, ``theta_d (...)``."""
    et = np.asarray(e_theta, dtype=np.float64)
    th = np.asarray(theta_d, dtype=np.float64) - et
    u = position_law(e_c, et, p.k_c, p.k_s, p.k_t)
    ut = heading_law(et, p.k_theta)
    v2 = np.stack([-np.sin(th), np.cos(th)], axis=-1)
    return -u - (ut * p.r_c)[..., None] * v2, -ut


def _rk4(f, y, dt):  # type: ignore[no-untyped-def]
    k1 = f(y)
    k2 = f(y + 0.5 * dt * k1)
    k3 = f(y + 0.5 * dt * k2)
    k4 = f(y + dt * k3)
    return y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_that_error_dynamics_converge_from_random_initial_conditions_including_near_pi() -> None:
    rng = np.random.default_rng(1)
    n = 400
    e_c = rng.uniform(-3.0, 3.0, size=(n, 2))
    e_th = rng.uniform(-math.pi, math.pi, size=n)
    e_th[:100] = math.pi - rng.uniform(1e-6, 1e-2, size=100) * rng.choice([-1, 1], size=100)
    e_th[:100] = wrap_angle(e_th[:100])
    theta_d = rng.uniform(-math.pi, math.pi, size=n)

    def f(y: np.ndarray) -> np.ndarray:
        de_c, de_t = error_dynamics(y[:, :2], y[:, 2], theta_d, P)
        return np.column_stack([de_c, de_t])

    y = np.column_stack([e_c, e_th])
    for _ in range(1200):  # 120 s at 0.1 s
        y = _rk4(f, y, 0.1)
    assert np.abs(wrap_angle(y[:, 2])).max() < 1e-3
    assert np.linalg.norm(y[:, :2], axis=1).max() < 1e-2


def test_that_heading_error_exactly_pi_is_the_only_non_converging_point() -> None:
    _, de_t = error_dynamics(np.zeros(2), math.pi, 0.0, P)
    # at e_θ = π the law rotates at its peak rate: π is repelling, not an equilibrium
    assert float(de_t) == pytest.approx(-math.sqrt(2) * P.k_theta)


def test_that_heading_law_matches_the_paper_formula_and_is_odd_and_zero_at_zero() -> None:
    e = np.linspace(-math.pi + 1e-3, math.pi - 1e-3, 2001)
    paper = P.k_theta * np.sin(e) / np.sqrt(1.0 + np.cos(e))
    np.testing.assert_allclose(heading_law(e, P.k_theta), paper, atol=1e-9)
    np.testing.assert_allclose(heading_law(-e, P.k_theta), -heading_law(e, P.k_theta), atol=1e-12)
    assert float(heading_law(0.0, P.k_theta)) == 0.0


def test_that_heading_law_peaks_near_pi_and_is_finite_at_pi() -> None:
    e = np.linspace(0.0, math.pi, 1001)
    u = heading_law(e, P.k_theta)
    assert np.all(np.diff(u) >= 0.0)  # monotone on [0, π]: highest gain at large error
    assert float(heading_law(math.pi, P.k_theta)) == pytest.approx(math.sqrt(2) * P.k_theta)
    assert float(heading_law(-math.pi, P.k_theta)) == pytest.approx(math.sqrt(2) * P.k_theta)


def test_that_commands_are_saturated() -> None:
    rng = np.random.default_rng(2)
    poses = np.column_stack([rng.uniform(-3, 3, (500, 2)), rng.uniform(-4, 4, 500)])
    targets = rng.uniform(-5, 5, (500, 2))
    u, ut = exploration_command(poses, targets, _with(s_x=0.1, s_theta=0.2, near_guard=False))
    assert np.linalg.norm(u, axis=1).max() <= 0.1 + 1e-12
    assert np.abs(ut).max() <= 0.2 + 1e-12
    vx, vy, wz = combine_commands([5.0, 5.0], 9.0, 0.3, Obstacles([np.inf] * 4), P)
    assert math.hypot(vx, vy) == pytest.approx(P.s_x)
    assert wz == pytest.approx(P.s_theta)


def test_that_position_law_is_zero_at_zero_error_and_faded_by_heading_error() -> None:
    assert np.all(position_law(np.zeros(2), 0.0, 1.0, 1.0, 1.0) == 0.0)
    straight = np.linalg.norm(position_law([1.0, 0.0], 0.0, **_pl()))
    turned = np.linalg.norm(position_law([1.0, 0.0], 2.0, **_pl()))
    assert turned / straight == pytest.approx(1.0 / math.cosh(P.k_s * 2.0) ** 2)


def _pl() -> dict[str, float]:
    return {"k_c": P.k_c, "k_s": P.k_s, "k_t": P.k_t}


@pytest.mark.parametrize("near_guard", [True, False])
def test_that_kinematic_uav_loop_brings_camera_centre_onto_fixed_target(near_guard: bool) -> None:
    rng = np.random.default_rng(3)
    n = 300
    poses = np.column_stack([np.zeros((n, 2)), rng.uniform(-math.pi, math.pi, n)])
    # targets beyond r_c from the body (the paper's setting); the guard also handles nearer ones
    lo = 0.05 if near_guard else 0.6
    rad = rng.uniform(lo, 3.0, n)
    ang = rng.uniform(-math.pi, math.pi, n)
    targets = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
    dt = 0.05
    for _ in range(int(90.0 / dt)):
        u, ut = exploration_command(poses, targets, _with(near_guard=near_guard))
        poses[:, :2] += u * dt
        poses[:, 2] = wrap_angle(poses[:, 2] + ut * dt)
    cam = poses[:, :2] + P.r_c * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    assert np.linalg.norm(cam - targets, axis=1).max() < 0.05


def test_that_lrf_avoidance_pushes_away_from_close_returns_only() -> None:
    push = lrf_avoidance([0.1, np.inf, 2.0, 0.2], threshold_m=0.3, gain=2.0)
    np.testing.assert_allclose(push, [-2.0 * 0.2, 2.0 * 0.1])  # back off, and move left
    np.testing.assert_allclose(lrf_avoidance([1.0, 1.0, np.nan, np.inf], 0.3, 2.0), [0.0, 0.0])


def test_that_combined_command_never_moves_toward_a_close_wall() -> None:
    # heading +x, wall 0.1 m ahead, the law wants to go straight ahead at full speed
    vx, vy, _ = combine_commands([0.3, 0.0], 0.0, 0.0, Obstacles([0.1, 3.0, 3.0, 3.0]), P)
    # it backs off at the push's speed (saturated)
    assert vx == pytest.approx(-min(P.lrf_gain * (P.lrf_threshold_m - 0.1), P.s_x))
    assert vy == pytest.approx(0.0)


def test_that_agent_repulsion_pushes_away_within_radius() -> None:
    assert (P.agent_radius_m, P.agent_gain, P.agent_swirl) == (0.8, 1.0, 0.3)
    v = agent_repulsion([0.0, 0.0], [[0.3, 0.0], [5.0, 5.0]], _with(agent_swirl=0.0))
    np.testing.assert_allclose(v, [-0.5, 0.0])
    v2 = agent_repulsion([0.0, 0.0], [[0.3, 0.0]], P)
    assert v2[0] == pytest.approx(-0.5) and v2[1] == pytest.approx(-0.15)
    np.testing.assert_allclose(agent_repulsion([0, 0], np.zeros((0, 2)), P), [0.0, 0.0])


def test_that_two_agents_flying_head_on_never_come_closer_than_0_3_m() -> None:
    a = np.array([-2.0, 0.0, 0.0])
    b = np.array([2.0, 0.0, math.pi])
    ta, tb = np.array([2.5, 0.0]), np.array([-2.5, 0.0])
    dmin = math.inf
    dt = TICK_S
    for _ in range(600):
        cmds = []
        for me, other, tgt in ((a, b, ta), (b, a, tb)):
            around = Surroundings([np.inf] * 4, other[None, :2], CELL)
            cmds.append(exploration_setpoint(me, tgt, math.inf, around, P))
        for pose, (vx, vy, wz) in zip((a, b), cmds, strict=True):
            c, s = math.cos(pose[2]), math.sin(pose[2])
            pose[:2] += dt * np.array([c * vx - s * vy, s * vx + c * vy])
            pose[2] = float(wrap_angle(pose[2] + dt * wz))
        dmin = min(dmin, float(np.linalg.norm(a[:2] - b[:2])))
    assert dmin > 0.3
    assert a[0] > 1.0 and b[0] < -1.0  # they passed each other


def test_that_body_frame_conversion_rotates_by_minus_heading() -> None:
    np.testing.assert_allclose(world_to_body([0.0, 1.0], math.pi / 2), [1.0, 0.0], atol=1e-12)


def test_that_scan_turn_hovers_and_turns_then_releases() -> None:
    u = np.array([0.2, 0.1])
    assert P.yaw_mode == "scan_turn"
    turn_s = P.scan_turn_rad / P.scan_turn_rate_rad_s  # ~2 s
    u1, w1 = apply_yaw_mode(u, 0.0, 0.5 * turn_s, P)
    assert np.all(u1 == 0.0) and w1 == P.scan_turn_rate_rad_s
    u2, w2 = apply_yaw_mode(u, 0.1, 1.01 * turn_s, P)
    assert np.all(u2 == u) and w2 == 0.1
    _, w3 = apply_yaw_mode(u, 0.1, 0.0, _with(yaw_mode="sweep"))
    assert w3 == pytest.approx(0.1 + P.sweep_rate_rad_s)
    assert scan_turn_due(0.0, None, True, 20.0)
    assert not scan_turn_due(10.0, 0.0, True, 20.0)
    assert not scan_turn_due(30.0, 0.0, False, 20.0)


def test_that_a_wall_corner_seen_only_in_the_map_stops_motion_toward_it() -> None:
    grid = np.full((100, 100), 255, dtype=np.uint8)
    grid[52, 52] = 0  # a wall end at (0.25, 0.25) m, diagonal from the UAV: no beam sees it
    obst = map_obstacle(grid, CELL, (0.1, 0.1), P.lrf_threshold_m, P.occupied_threshold)
    assert obst is not None
    np.testing.assert_allclose(obst[0], [math.sqrt(0.5)] * 2, atol=1e-9)
    assert obst[1] == pytest.approx(0.15 * math.sqrt(2.0))
    vx, vy, _ = combine_commands([0.2, 0.2], 0.0, 0.0, Obstacles([np.inf] * 4, None, obst), P)
    assert vx * obst[0][0] + vy * obst[0][1] < 0.0


def test_that_the_one_uav_setpoint_path_matches_the_batched_law() -> None:
    # exploration_setpoint evaluates one pose in float math; it must equal the numpy law.
    rng = np.random.default_rng(7)
    for i in range(300):
        pose = rng.uniform(-3.0, 3.0, 3)
        target = pose[:2] + rng.normal(0.0, 0.3 if i % 2 else 2.0, 2)
        ranges = rng.uniform(0.1, 2.0, 4)
        others = rng.uniform(-3.0, 3.0, (i % 3, 2))
        got = exploration_setpoint(pose, target, np.inf, Surroundings(ranges, others, CELL), P)
        u, ut = exploration_command(pose, target, P)
        obstacles = Obstacles(ranges, agent_repulsion(pose[:2], others, P))
        want = combine_commands(u, float(ut), float(pose[2]), obstacles, P)
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)


def test_that_a_remembered_wall_end_stops_motion_toward_it_only_within_the_guard() -> None:
    # A thin jamb's last cell, erased from the map by beams grazing its line: the map is all
    # free, the remembered-walls grid still holds it 0.1 m ahead of the UAV, between beams.
    free = np.full((100, 100), 255, dtype=np.uint8)
    remembered = free.copy()
    remembered[51, 51] = 0  # centre (0.15, 0.15) m
    pose = np.array([0.08, 0.08, math.pi / 4])  # facing the jamb end, 0.1 m away
    target = np.array([2.0, 2.0])
    beams = [np.inf] * 4
    none = np.zeros((0, 2))
    assert P.wall_guard_m == 0.15
    map_only = Surroundings(beams, none, CELL, free)
    guarded = Surroundings(beams, none, CELL, free, remembered)
    blind = exploration_setpoint(pose, target, np.inf, map_only, P)
    assert blind[0] > 0.25  # the map alone lets it fly on into the jamb
    assert exploration_setpoint(pose, target, np.inf, guarded, P)[0] < 0.0  # now a retreat
    off = exploration_setpoint(pose, target, np.inf, guarded, _with(wall_guard_m=0.0))
    assert off == blind
    far = np.array([-0.2, -0.2, math.pi / 4])  # 0.5 m away: the guard leaves it alone
    got = exploration_setpoint(far, target, np.inf, guarded, P)
    assert got == exploration_setpoint(far, target, np.inf, map_only, P)

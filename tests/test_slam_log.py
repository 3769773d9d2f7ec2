"""slam-log on the real CoreSLAM/BreezySLAM logs: contract files, loop closure, sharp walls."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from agent.slam_map import Rays, new_map, update_map
from agent.slam_match import Scorer
from deploy.slam_log import (
    CELL_M,
    LASER_OFFSET_M,
    MAP_SIZE,
    MAP_UPDATE,
    MATCH,
    main,
    read_log,
    run_slam_log,
    scan_points,
)
from deploy.slam_log import slam_log as slam_log_run
from protocol.geometry import compose_atan2

DATA = Path(__file__).resolve().parent / "data"


def _log(name: str) -> Path:
    p = DATA / f"{name}.dat"
    assert p.is_file(), f"{p} is part of the repository"
    return p


@pytest.fixture(scope="module", params=["exp1", "exp2"])
def run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    path = _log(request.param)
    out = tmp_path_factory.mktemp(request.param)
    stats = run_slam_log(path, out)
    return path, out, stats


def _trajectory(out: Path) -> np.ndarray:
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "t_s,x_m,y_m,theta_deg"
    return np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])


def _pgm(out: Path) -> np.ndarray:
    raw = (out / "map.pgm").read_bytes()
    magic, size, maxval, data = raw.split(b"\n", 3)
    w, h = (int(v) for v in size.split())
    assert magic == b"P5" and maxval == b"255" and len(data) == w * h
    return np.frombuffer(data, dtype=np.uint8).reshape(h, w)[::-1]  # row 0 = lowest y


def _odometry_poses(odo: np.ndarray) -> np.ndarray:
    p = (0.0, 0.0, 0.0)
    out = []
    for f, r in odo:
        p = compose_atan2(p, (f * math.cos(r / 2), f * math.sin(r / 2), r))
        out.append(p)
    return np.array(out)


def _consistency(grid: np.ndarray, poses: np.ndarray, ranges: np.ndarray) -> float:
    """Mean map value under every 10th scan at its pose: low when the map explains the scans."""
    idx = range(0, len(poses), 10)
    return float(
        np.mean(
            [Scorer(grid, CELL_M, scan_points(ranges[i]), MATCH.interp)(poses[i])[0] for i in idx]
        )
    )


def test_that_slam_log_writes_the_contract_files(run: tuple) -> None:
    path, out, stats = run
    t, _odo, _r = read_log(path)
    traj = _trajectory(out)
    assert traj.shape == (len(t), 4)
    np.testing.assert_allclose(traj[0], 0.0)
    assert _pgm(out).shape == (MAP_SIZE, MAP_SIZE)
    saved = json.loads((out / "stats.json").read_text())
    assert saved["scans"] == len(t) and saved["seconds"] > 0
    assert saved["scans_per_s"] == pytest.approx(saved["scans"] / saved["seconds"])
    assert stats == saved


def test_that_the_loop_closes(run: tuple) -> None:
    # Both logs end close to (about a metre beside) where the robot drove in their first half:
    # the SLAM end pose lands there, the wheel odometry's misses it by metres.
    path, out, _ = run
    traj = _trajectory(out)
    _t, odo, _r = read_log(path)
    odom = _odometry_poses(odo)
    early = slice(0, len(traj) // 2)
    slam_gap = np.hypot(*(traj[early, 1:3] - traj[-1, 1:3]).T).min()
    odom_gap = np.hypot(*(odom[early, :2] - odom[-1, :2]).T).min()
    assert slam_gap < 1.5
    assert odom_gap > 2.5
    assert slam_gap < 0.5 * odom_gap


def test_that_the_map_walls_are_sharp(run: tuple) -> None:
    # Integrated at the SLAM poses the map explains the scans far better than at the odometry's.
    path, out, _ = run
    _t, odo, ranges = read_log(path)
    traj = _trajectory(out)
    poses = np.column_stack([traj[:, 1:3], np.radians(traj[:, 3])])
    slam_score = _consistency(_pgm(out), poses, ranges)
    odom = _odometry_poses(odo)
    g = new_map(MAP_SIZE)
    for i in range(len(odom)):
        pts = scan_points(ranges[i])
        org = np.repeat([[LASER_OFFSET_M, 0.0]], len(pts), axis=0)
        update_map(g, CELL_M, tuple(odom[i]), Rays(org, pts), MAP_UPDATE)
    odom_score = _consistency(g, odom, ranges)
    assert slam_score < 75.0
    assert slam_score < 0.8 * odom_score


def test_that_main_exits_2_naming_a_missing_or_malformed_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope.dat"
    assert main([str(missing), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "nope.dat" in err and len(err.strip().splitlines()) == 1
    bad = tmp_path / "bad.dat"
    bad.write_text("1 2 3\n")
    assert main([str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.dat" in err and len(err.strip().splitlines()) == 1


def _lines(name: str, n: int) -> list[list[str]]:
    return [line.split() for line in _log(name).read_text().splitlines()[:n]]


def _write_log(path: Path, rows: list[list[str]]) -> Path:
    path.write_text("\n".join(" ".join(r) for r in rows) + "\n")
    return path


@pytest.mark.parametrize(
    ("token", "value", "needle"),
    [
        (2, "nan", "not finite"),
        (3, "1e308", "beyond 32 bits"),
        (2, "1e30", "beyond 32 bits"),
        (2, "4000000", "the odometry moves"),
        (100, "nan", "not finite"),
        (100, "inf", "not finite"),
        (100, "-5", "negative range"),
        (0, "nan", "not finite"),
        (0, "0", "timestamp goes back"),
    ],
)
def test_that_a_log_value_out_of_range_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], token: int, value: str, needle: str
) -> None:
    rows = _lines("exp2", 12)
    rows[7][token] = value
    log = _write_log(tmp_path / "bad.dat", rows)
    assert main([str(log), "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "bad.dat" in lines[0] and needle in lines[0], lines
    assert "scan 8" in lines[0]


def test_that_a_directory_or_an_unusable_out_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _write_log(tmp_path / "ok.dat", _lines("exp2", 3))
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for argv, needle in (
        ([str(tmp_path), "--out", str(tmp_path / "o")], "a directory, not a log"),
        ([str(log), "--out", str(a_file)], "not a directory"),
        ([str(log), "--out", str(a_file / "sub")], "cannot create"),
    ):
        assert main(argv) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], lines


def test_that_returns_within_half_the_hole_width_are_dropped() -> None:
    ranges = np.full(682, 2000, dtype=np.int64)
    ranges[:100] = 150  # something next to the laser
    ranges[100:110] = 5  # no return
    pts = scan_points(ranges)
    assert len(pts) == 682 - 110
    r = np.hypot(pts[:, 0] - LASER_OFFSET_M, pts[:, 1])
    assert np.allclose(r, 2.0)


def test_that_a_person_beside_the_laser_does_not_turn_the_heading(tmp_path: Path) -> None:
    t, odo, ranges = read_log(_log("exp2"))
    n = 150
    clean, _, _ = slam_log_run(t[:n], odo[:n], ranges[:n])
    crowded = ranges[:n].copy()
    crowded[60:90, 200:400] = 120  # a person 12 cm from the laser for 30 scans
    poses, _, _ = slam_log_run(t[:n], odo[:n], crowded)
    jump = np.degrees(np.abs(np.angle(np.exp(1j * np.diff(poses[:, 2])))))
    odo_turn = np.degrees(np.abs(odo[1:n, 1]))
    assert (jump <= odo_turn + 15.0 + 1e-9).all()
    heading_gap = np.degrees(np.abs(np.angle(np.exp(1j * (poses[-1, 2] - clean[-1, 2])))))
    assert heading_gap < 5.0

"""slam-log on the real CoreSLAM/BreezySLAM logs: contract files, loop closure, sharp walls."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from agent.slam import compose, new_map, padded, score_poses, update_map
from deploy.slam_log import (
    CELL_M,
    HOLE_WIDTH_M,
    LASER_OFFSET_M,
    MAP_SIZE,
    QUALITY,
    main,
    read_log,
    run_slam_log,
    scan_points,
)

DATA = Path(__file__).resolve().parent / "data"


def _log(name: str) -> Path:
    p = DATA / f"{name}.dat"
    if not p.is_file():
        pytest.skip(f"{p} not available")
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
    p: tuple[float, ...] = (0.0, 0.0, 0.0)
    out = []
    for f, r in odo:
        p = compose(p, (f * math.cos(r / 2), f * math.sin(r / 2), r))  # type: ignore[arg-type]
        out.append(p)
    return np.array(out)


def _consistency(grid: np.ndarray, poses: np.ndarray, ranges: np.ndarray) -> float:
    """Mean map value under every 10th scan at its pose: low when the map explains the scans."""
    gp = padded(grid)
    idx = range(0, len(poses), 10)
    return float(
        np.mean([score_poses(gp, CELL_M, scan_points(ranges[i]), poses[i : i + 1])[0] for i in idx])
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
        update_map(g, CELL_M, tuple(odom[i]), org, pts, QUALITY, HOLE_WIDTH_M)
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

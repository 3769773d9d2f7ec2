"""``nanoswarm slam-log``: the agents' tinySLAM core on a recorded CoreSLAM/BreezySLAM laser log.

The log is a CoreSLAM/BreezySLAM ``.dat`` log: one scan per line, 707 tokens; token 0 the
timestamp [us], tokens 2 and 3 the left and right wheel encoder counts, tokens 24..705 682
ranges [mm] over 240 degrees (0 and 1..20 = no return). The robot's odometry from the count
changes ``dl, dr`` between two scans: forward ``77 pi (dl + dr) / 2000`` mm, rotation
``77 pi (dr - dl) / (165 * 2000)`` rad. The laser sits 145 mm ahead of the axle.

The SLAM is exactly the agents' (:func:`agent.slam_map.update_map`, eq. (1) with the hole
function; :func:`agent.slam_match.match_scan`, the batched Monte Carlo random walk), run with
tinySLAM's classic settings for a dense 240 degree scan: 5 cm cells over 40 m, hole width
600 mm, quality (alpha) 50, 1000 random-walk steps with sigma 100 mm / 20 degrees,
nearest-cell score; each scan is matched from the odometry prediction, then integrated at the
matched pose. As in tinySLAM, returns closer than half the hole width are dropped (something
next to the laser, not the room), and a match that turns the heading more than
``MAX_TURN_CORRECTION_DEG`` from the odometry's prediction is not taken (the odometry's pose
is kept for that scan). The tracked pose is the axle centre's; the map frame's origin is the
first pose. Every value of the log is checked: finite, counts within 32 bits, timestamps that
do not go back, at most ``MAX_STEP_M`` and ``MAX_TURN_DEG`` of odometry between two scans.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agent.slam_map import MapUpdate, Rays, new_map, update_map
from agent.slam_match import MatchConfig, match_scan
from deploy.checks import input_file_problem
from protocol.geometry import compose_atan2, wrap_angle_atan2
from protocol.lifecycle import OneLineParser

N_BEAMS = 682
N_TOKENS = 707
LASER_OFFSET_M = 0.145
WHEEL_RADIUS_MM = 77.0
HALF_AXLE_MM = 165.0
MAX_ERROR_CODE = 20
#: the most a scan's odometry may move and turn the robot since the previous scan
MAX_STEP_M, MAX_TURN_DEG = 1.0, 90.0
#: the most a match may turn the heading away from the odometry's prediction [deg]
MAX_TURN_CORRECTION_DEG = 15.0
MAX_COUNT = 2**31  # encoder counts and ranges are 32-bit integers on the robot

#: Classic tinySLAM settings for this log.
CELL_M = 0.05
MAP_SIZE = 800
MAP_UPDATE = MapUpdate(alpha=50, hole_width_m=0.6, free_floor=0, contra=None)
MATCH = MatchConfig(
    sigma_xy_m=0.1,
    sigma_theta_rad=math.radians(20.0),
    n_steps=1000,
    batch=50,
    patience=2,
    interp="nearest",
)


class LogFormatError(ValueError):
    """The file is not a CoreSLAM/BreezySLAM ``.dat`` log."""


def read_log(path: Path) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Read a ``.dat`` log.

    Returns:
        ``(timestamps_s (n,), odometry (n, 2), ranges_mm (n, 682))``: the timestamps [s] from
        the log's clock; per scan the odometry increment since the previous scan as
        (forward travel [m], rotation [rad]) -- zero for the first scan; the raw ranges [mm].

    Raises:
        LogFormatError: a line without 707 numeric tokens, or no scans at all.
    """
    rows: list[list[float]] = []
    with open(path, encoding="ascii", errors="strict") as f:
        for lineno, line in enumerate(f, 1):
            tok = line.split()
            if not tok:
                continue
            if len(tok) != N_TOKENS:
                raise LogFormatError(f"line {lineno}: {len(tok)} tokens, expected {N_TOKENS}")
            try:
                rows.append([float(t) for t in tok])
            except ValueError as exc:
                raise LogFormatError(f"line {lineno}: not a number ({exc})") from exc
    if not rows:
        raise LogFormatError("no scans")
    a = np.array(rows)
    _check_values(a)
    t = a[:, 0] * 1e-6
    counts = a[:, 2:4]
    d = np.diff(counts, axis=0, prepend=counts[:1])
    dl, dr = d[:, 0], d[:, 1]
    fwd = WHEEL_RADIUS_MM * math.pi * (dl + dr) / 2000.0 / 1000.0
    rot = WHEEL_RADIUS_MM * math.pi * (dr - dl) / (HALF_AXLE_MM * 2000.0)
    _check_steps(fwd, rot)
    ranges = a[:, 24 : 24 + N_BEAMS].astype(np.int64)
    return t, np.stack([fwd, rot], axis=1), ranges


def _first_line(bad: NDArray[np.bool_]) -> int:
    """The 1-based scan number of the first True row (blank lines are not counted)."""
    return int(np.argmax(bad.reshape(len(bad), -1).any(axis=1))) + 1


def _check_values(a: NDArray[np.float64]) -> None:
    """Every number finite; timestamps, counts and ranges within their ranges."""
    if not np.isfinite(a).all():
        raise LogFormatError(f"scan {_first_line(~np.isfinite(a))}: a value is not finite")
    if (np.abs(a[:, 1:]) >= MAX_COUNT).any():
        raise LogFormatError(
            f"scan {_first_line(np.abs(a[:, 1:]) >= MAX_COUNT)}: a value beyond 32 bits"
        )
    if (a[:, 24 : 24 + N_BEAMS] < 0).any():
        raise LogFormatError(f"scan {_first_line(a[:, 24 : 24 + N_BEAMS] < 0)}: a negative range")
    back = np.diff(a[:, 0], prepend=a[:1, 0]) < 0
    if back.any():
        raise LogFormatError(f"scan {_first_line(back)}: the timestamp goes back")


def _check_steps(fwd: NDArray[np.float64], rot: NDArray[np.float64]) -> None:
    """At most ``MAX_STEP_M`` and ``MAX_TURN_DEG`` of odometry from one scan to the next."""
    far = (np.abs(fwd) > MAX_STEP_M) | (np.abs(rot) > math.radians(MAX_TURN_DEG))
    if far.any():
        i = _first_line(far) - 1
        raise LogFormatError(
            f"scan {i + 1}: the odometry moves {fwd[i]:.3g} m and turns"
            f" {math.degrees(rot[i]):.3g} deg since the previous scan (at most {MAX_STEP_M:g} m"
            f" and {MAX_TURN_DEG:g} deg)"
        )


def scan_points(ranges_mm: NDArray[np.int64]) -> NDArray[np.float64]:
    """The hit points of one scan in the robot (axle) frame [m]; no-return beams and returns
    closer than half the hole width dropped."""
    ang = np.radians(-120.0 + np.arange(N_BEAMS) * 240.0 / (N_BEAMS - 1))
    ok = (ranges_mm > MAX_ERROR_CODE) & (ranges_mm >= MAP_UPDATE.hole_width_m * 500.0)
    r = ranges_mm[ok] / 1000.0
    return np.stack([LASER_OFFSET_M + r * np.cos(ang[ok]), r * np.sin(ang[ok])], axis=1)


def write_pgm(path: Path, grid: NDArray[np.uint8]) -> None:
    """Binary PGM (P5) of the map, north (+y) up."""
    img = np.ascontiguousarray(grid[::-1])
    with open(path, "wb") as f:
        f.write(f"P5\n{img.shape[1]} {img.shape[0]}\n255\n".encode("ascii"))
        f.write(img.tobytes())


def slam_log(
    timestamps_s: NDArray[np.float64],
    odometry: NDArray[np.float64],
    ranges_mm: NDArray[np.int64],
    seed: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.uint8], float]:
    """Run the classic tinySLAM over a whole log (no I/O).

    Returns:
        ``(poses (n, 3), grid, seconds)``: per scan the axle pose (x [m], y [m], yaw [rad]) in
        the map frame whose origin is the first pose; the map; the SLAM time [s].
    """
    rng = np.random.default_rng(seed)
    grid = new_map(MAP_SIZE)
    pose = (0.0, 0.0, 0.0)
    poses = np.zeros((len(timestamps_s), 3))
    origin = np.array([[LASER_OFFSET_M, 0.0]])
    max_turn = math.radians(MAX_TURN_CORRECTION_DEG)
    t0 = time.perf_counter()
    for i in range(len(timestamps_s)):
        pts = scan_points(ranges_mm[i])
        fwd, rot = float(odometry[i, 0]), float(odometry[i, 1])
        pose = compose_atan2(pose, (fwd * math.cos(rot / 2), fwd * math.sin(rot / 2), rot))
        if i > 0 and len(pts):
            matched, _ = match_scan(grid, CELL_M, pts, pose, rng, MATCH)
            if abs(wrap_angle_atan2(matched[2] - pose[2])) <= max_turn:
                pose = matched
        if len(pts):
            origins = np.repeat(origin, len(pts), axis=0)
            update_map(grid, CELL_M, pose, Rays(origins, pts), MAP_UPDATE)
        poses[i] = pose
    return poses, grid, time.perf_counter() - t0


def run_slam_log(path: Path, out_dir: Path) -> dict[str, float | int]:
    """Run tinySLAM over ``path`` and write ``trajectory.csv``, ``map.pgm``, ``stats.json``.

    Returns the stats written to ``stats.json``.
    """
    t, odo, ranges = read_log(path)
    poses, grid, seconds = slam_log(t, odo, ranges)
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / "trajectory.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "x_m", "y_m", "theta_deg"])
        for ti, p in zip(t - t[0], poses, strict=True):
            w.writerow([f"{ti:.6f}", f"{p[0]:.4f}", f"{p[1]:.4f}", f"{math.degrees(p[2]):.3f}"])
    write_pgm(out_dir / "map.pgm", grid)
    stats: dict[str, float | int] = {
        "scans": len(t),
        "seconds": seconds,
        "scans_per_s": len(t) / seconds if seconds > 0 else float("inf"),
        "cell_m": CELL_M,
        "map_size": MAP_SIZE,
        "hole_width_m": MAP_UPDATE.hole_width_m,
        "quality": MAP_UPDATE.alpha,
        "random_walk_steps": MATCH.n_steps,
    }
    (out_dir / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    return stats


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="nanoswarm slam-log", description="tinySLAM on a recorded laser log")
    p.add_argument("file", type=Path, metavar="FILE.dat")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    return p


def main(argv: list[str] | None = None) -> int:
    """``nanoswarm slam-log FILE.dat --out DIR``; 0 on success, 2 on bad input."""
    args = _parser().parse_args(argv)
    path: Path = args.file
    out: Path = args.out
    problem = None
    bad = input_file_problem(path)
    if bad is not None:
        problem = f"{path}: {bad}" + (", not a log" if bad == "a directory" else "")
    elif out.exists() and not out.is_dir():
        problem = f"--out {out}: not a directory"
    if problem is None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            problem = f"--out {out}: cannot create ({exc.strerror or type(exc).__name__})"
    if problem is not None:
        print(f"nanoswarm slam-log: {problem}", file=sys.stderr)
        return 2
    try:
        stats = run_slam_log(path, out)
    except (LogFormatError, UnicodeDecodeError) as exc:
        print(f"nanoswarm slam-log: {path}: malformed log: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"nanoswarm slam-log: {out}: cannot write ({exc.strerror})", file=sys.stderr)
        return 2
    print(json.dumps(stats))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

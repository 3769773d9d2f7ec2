"""A made-up mission written with the project's own `deploy.recording.Recorder`: content
known in advance for pictures of the viewer, without flying.

Each UAV flies one circle (`RADIUS_M`) through its start over the recording in a built-in world;
its SLAM map holds the true walls (0) in its map frame on an unknown background (128) with
the cells it has seen free (255); its coverage map stamps the cells within `SEEN_M` of its
path so far with the time they were first seen; the swarm's coverage rises linearly to 50 %
and each UAV's to 10-30 %; the radio counts rise linearly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import in_frame

SEEN_M = 0.8  # radius of the cells a UAV sees about itself [m]
RADIUS_M = 0.9  # of each UAV's circle [m]
TICK_S = 0.1  # one step of the made-up mission [s]


@dataclass(frozen=True)
class SyntheticMission:
    """What to make up: a built-in world, its first ``agents`` starts, ``ticks`` steps."""

    world: str = "two_rooms"
    agents: int = 3
    ticks: int = 100
    maps_every: int = 10  # ticks between two map reports
    cell_m: float = 0.1


def _poses(starts: NDArray[np.float64], t: float, turn_s: float) -> NDArray[np.float64]:
    """(N, 3) world poses at ``t`` [s]: each UAV on a circle through its start, its centre
    `RADIUS_M` ahead of the start."""
    a = 2.0 * np.pi * t / turn_s
    yaw = starts[:, 2]
    x = starts[:, 0] + RADIUS_M * (np.cos(yaw) - np.cos(yaw + a))
    y = starts[:, 1] + RADIUS_M * (np.sin(yaw) - np.sin(yaw + a))
    return np.stack([x, y, yaw + a + np.pi / 2], axis=1)


def _cells(xy: NDArray[np.float64], size: int, cell_m: float) -> tuple[NDArray[np.intp], ...]:
    """(rows, cols) of map-frame points inside a ``size`` square map of ``cell_m`` cells."""
    c = np.floor(xy[:, 0] / cell_m + size / 2).astype(np.intp)
    r = np.floor(xy[:, 1] / cell_m + size / 2).astype(np.intp)
    keep = (c >= 0) & (c < size) & (r >= 0) & (r < size)
    return r[keep], c[keep]


def _wall_cells(
    walls_map: NDArray[np.float64], size: int, cell_m: float
) -> tuple[NDArray[np.intp], ...]:
    """Cells crossed by wall segments (M, 4) in a map frame (sampled every half cell)."""
    pts = []
    for x0, y0, x1, y1 in walls_map:
        n = max(2, int(np.hypot(x1 - x0, y1 - y0) / (cell_m / 2)) + 1)
        s = np.linspace(0.0, 1.0, n)[:, None]
        pts.append(np.array([x0, y0]) + s * np.array([x1 - x0, y1 - y0]))
    return _cells(np.concatenate(pts) if pts else np.zeros((0, 2)), size, cell_m)


def write(path: Path, mission: SyntheticMission = SyntheticMission()) -> Path:
    """Write the made-up mission's recording to ``path`` and return it."""
    from deploy.recording import Recorder, RecorderConfig
    from deploy.recording_scene import Scene
    from world.worldfile import load_world

    world = load_world(mission.world)
    n = mission.agents
    starts = world.starts[np.arange(n) % len(world.starts)]
    size = world.map_cells_needed(n, mission.cell_m)
    duration = mission.ticks * TICK_S
    scene = Scene(mission.world, world.walls, starts, n, duration_s=duration)
    config = RecorderConfig(map_size=size, cell_m=mission.cell_m)
    slam = np.full((n, size, size), 128, dtype=np.uint8)
    coverage = np.zeros((n, size, size), dtype=np.uint8)
    yy, xx = np.mgrid[0:size, 0:size]
    centres = np.stack([xx - size / 2 + 0.5, yy - size / 2 + 0.5], -1) * mission.cell_m
    for i in range(n):
        walls_map = in_frame(starts[i], world.walls.reshape(-1, 2, 2)).reshape(-1, 4)
        slam[i][_wall_cells(walls_map, size, mission.cell_m)] = 0
    with Recorder(path, scene, config) as rec:
        for k in range(mission.ticks):
            t = k * TICK_S
            poses = _poses(starts, t, duration)
            rec.log_truth(k, t, poses, np.ones(n, dtype=bool))
            own = [in_frame(starts[i], poses[i, :2]) for i in range(n)]
            for i in range(n):
                pose = np.array([*own[i], poses[i, 2] - starts[i, 2]])
                rec.log_agent_pose(k, t, i, pose, {})
                seen = np.hypot(*(centres - own[i]).transpose(2, 0, 1)) < SEEN_M
                fresh = seen & (coverage[i] == 0)
                coverage[i][fresh] = 1 + int(254 * k / max(mission.ticks - 1, 1))
                slam[i][fresh & (slam[i] != 0)] = 255
            if k % mission.maps_every == 0 or k == mission.ticks - 1:
                for i in range(n):
                    rec.log_agent_maps(k, t, i, (slam[i], coverage[i]))
                share = k / max(mission.ticks - 1, 1)
                values: dict[str, float | None] = {
                    "coverage/truth": 50.0 * share,
                    "radio/sent": 10.0 * k,
                    "radio/delivered": 10.0 * k * (n - 1),
                    "radio/dropped": 0.5 * k,
                    "safety/wall_contacts": 0.0,
                    "safety/uav_contacts": 0.0,
                }
                own_share = {i: (10.0 + 20.0 * i / max(n - 1, 1)) * share for i in range(n)}
                values.update({f"coverage/agent{i}": v for i, v in own_share.items()})
                rec.log_scalars(k, t, values)
    return path

"""The monitor's Rerun recording over time: truth, every agent's belief, coverage and radio
counters (its layout and static scene: `deploy.recording_scene`).

Only the monitor imports this module (Rerun is slow to import). `Recorder` writes
``recording.rrd`` and, given ``viewer_url``, streams the same data to a live viewer over gRPC.

`log_truth`, `log_agent_pose` and `log_agent_maps` only append to Python buffers; every
``flush_every`` true poses (or, with a live viewer to keep fresh, ``flush_s`` of wall time,
whichever comes first) each trail/path gets a row, the whole of it so far (decimated to
every ``trail_every``-th tick, and thinned past `TRAIL_MAX_POINTS`), and the buffers go out
as one `rr.send_columns` call per entity (maps as image columns): a flush costs about a
millisecond per UAV. To a file alone the columns go at every ``columns_every``-th flush and
the time series (a few numbers a flush) at every ``series_every``-th, as every send is a
chunk and the file's sink holds an entry of every chunk for the file's footer until it
closes (about 4 kB each: 35 MB for the paper mission's hour at one send a flush). Each row
carries its own ticks: what the viewer shows does not depend on when it was sent.
"""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from deploy.recording_scene import (
    Scene,
    build_blueprint,
    camera_footprints,
    log_map_offset,
    log_map_size,
    log_static,
    rgba,
)
from deploy.report import AGENT_COLOURS
from protocol.map_window import COVERAGE_FILL, SLAM_FILL
from world.camera import L_M, R_C_M, W_M

FloatArray = NDArray[np.float64]

_DEAD_RGBA = (90, 90, 90, 255)
_ARROW_M = 0.25
_KEY_RE = re.compile(r"[^A-Za-z0-9_/]")
#: how a buffered map is sent: a greyscale Image, or a SegmentationImage of class ids
_ImageKind = Literal["L", "classes"]
#: maps buffered beyond this many bytes are sent before the next flush (64 UAVs with
#: 400-cell maps report 50 MB of images a second)
IMAGE_BUFFER_BYTES = 16 * 2**20
#: a trail or path re-logged at each flush keeps at most this many points: past it, every
#: other one goes (older parts get sparser), so that a long run's flushes stay the same size
TRAIL_MAX_POINTS = 2000


def _append_thinned(points: list[FloatArray], p: FloatArray) -> list[FloatArray]:
    points.append(p)
    return points[::2] if len(points) > TRAIL_MAX_POINTS else points


@dataclass(frozen=True)
class RecorderConfig:
    map_size: int = 100  # map grid side [cells]
    cell_m: float = 0.1  # map cell side [m]
    #: the camera footprint (r_c, w, l) [m]: centre ahead of the UAV, extent along, across
    camera: tuple[float, float, float] = (R_C_M, W_M, L_M)
    application_id: str = "nanoswarm"
    flush_every: int = 50  # true poses logged between two flushes
    #: wall-time bound on buffering [s] with a live viewer (a file only: ``flush_every``)
    flush_s: float = 0.5
    trail_every: int = 5  # trajectories keep every this-many-th pose
    close_timeout_s: float = 10.0  # how long `close` waits for the sinks [s]
    #: flushes between two sends of the poses' and maps' columns, and of the time series,
    #: to a file alone (a live viewer gets everything at every flush)
    columns_every: int = 2
    series_every: int = 10


def _headings(poses: FloatArray) -> FloatArray:
    return _ARROW_M * np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)


def _times(ticks: list[int], t_s: list[float]) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("tick", sequence=np.asarray(ticks, dtype=np.int64)),
        rr.TimeColumn("sim_time", duration=np.asarray(t_s, dtype=np.float64)),
    ]


#: every agent's colour (`rgba`), by id modulo the palette's length
_RGBA = np.array([rgba(i) for i in range(len(AGENT_COLOURS))], dtype=np.uint8)


@dataclass(frozen=True)
class _Part:
    """A buffered map: ``cells`` (h, w) at (``r0``, ``c0``) of a map of ``shape`` whose other
    cells are ``fill`` (a whole map: ``cells`` of that shape at (0, 0))."""

    cells: NDArray[np.uint8]
    shape: tuple[int, int]
    r0: int
    c0: int
    fill: int

    @classmethod
    def of(cls, image: NDArray[np.uint8], at: tuple[int, int, int] | None, fill: int) -> _Part:
        """``image`` kept until the flush (a copy, unless no one can change it: a message's
        bytes): a whole map, or with ``at`` (side, row, column) a part of a square map."""
        cells = np.array(image, dtype=np.uint8, copy=bool(image.flags.writeable) or None)
        h, w = cells.shape
        if at is None:
            return cls(cells, (h, w), 0, 0, fill)
        side, r0, c0 = at
        if r0 < 0 or c0 < 0 or r0 + h > side or c0 + w > side:
            raise ValueError(f"a {h} x {w} part at {r0, c0} does not fit a map of {side} cells")
        return cls(cells, (side, side), r0, c0, fill)

    def into(self, image: NDArray[np.uint8]) -> None:
        """Write the whole map into ``image`` (of ``shape``)."""
        h, w = self.cells.shape
        if (h, w) == self.shape:
            image[...] = self.cells
            return
        image.fill(self.fill)
        image[self.r0 : self.r0 + h, self.c0 : self.c0 + w] = self.cells


class _PoseBuffer:
    """Columns of one agent's pose reports awaiting `send_columns`."""

    def __init__(self) -> None:
        self.ticks: list[int] = []
        self.t_s: list[float] = []
        self.poses: list[FloatArray] = []
        self.others: list[FloatArray] = []  # each report's (K, 4) rows: id, x, y, yaw
        self.path: list[FloatArray] = []  # decimated estimated trajectory
        self.last: FloatArray | None = None
        self.n = 0  # reports so far
        self.path_at = 0  # the reports when the path was last logged


class Recorder:
    """Logs a mission to ``path`` (always) and to a live viewer at ``viewer_url`` (gRPC proxy
    URL, ``rerun+http://127.0.0.1:P/proxy``) when given.

    Use as a context manager or call `close` once. Not thread-safe: one caller.
    """

    def __init__(
        self,
        path: Path,
        scene: Scene,
        config: RecorderConfig | None = None,
        viewer_url: str | None = None,
    ) -> None:
        """Open the recording (its folder is created) and log the static scene and the
        blueprint."""
        cfg = config or RecorderConfig()
        self.config = cfg
        self.path = Path(path)
        self.scene = scene
        self.n_agents = scene.n_agents
        self.flush_every = max(1, cfg.flush_every)
        self.flush_s = cfg.flush_s if viewer_url is not None else float("inf")
        self.trail_every = max(1, cfg.trail_every)
        self.columns_every = max(1, cfg.columns_every) if viewer_url is None else 1
        self.series_every = max(1, cfg.series_every) if viewer_url is None else 1
        self._flushes = 0
        self._flushed_at = 0  # the true poses logged by the last flush
        self._closed = False

        self._truth_ticks: list[int] = []
        self._truth_t: list[float] = []
        self._truth_poses: list[FloatArray] = []
        self._truth_alive: list[NDArray[np.bool_]] = []
        self._trails: list[list[FloatArray]] = [[] for _ in range(self.n_agents)]
        self._n_truth = 0
        self._trail_at = 0  # the true poses logged when the trails were last
        self._agents: dict[int, _PoseBuffer] = {}
        self._scalars: dict[str, tuple[list[int], list[float], list[float]]] = {}
        #: maps awaiting a flush, by entity: ticks, times, each map's part (`_Part`), its kind
        self._images: dict[str, tuple[list[int], list[float], list[_Part], _ImageKind]] = {}
        self._image_bytes = 0
        self._map_sides: dict[int, int] = {}  # agents whose maps are not cfg.map_size a side
        #: trails and paths, by entity: ticks, times, one strip a row, its UAV, a trail's
        self._strips: dict[str, tuple[list[int], list[float], list[FloatArray], int, bool]] = {}
        self._last_flush = time.monotonic()

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(cfg.application_id)
        self.rec.set_log_tick_enabled(False)  # only the timelines `tick` and `sim_time`
        self.rec.set_log_time_enabled(False)
        self.rec.send_recording_name(scene.world_name)
        sinks: list[Any] = [rr.FileSink(str(self.path))]
        if viewer_url is not None:
            sinks.append(rr.GrpcSink(viewer_url))
        half = cfg.map_size * cfg.cell_m / 2.0
        blueprint = build_blueprint(scene, half)
        self.rec.set_sinks(*sinks, default_blueprint=blueprint)
        log_static(self.rec, scene, cfg.map_size, cfg.cell_m)

    # -- per-tick logging ---------------------------------------------------------------------

    def log_map_offset(self, i: int, offset: tuple[float, ...]) -> None:
        """Agent ``i``'s map frame is its start frame shifted by ``offset`` (x, y) [m]."""
        log_map_offset(self.rec, self.scene, i, offset)

    def log_truth(self, tick: int, t_s: float, poses: FloatArray, alive: NDArray[np.bool_]) -> None:
        """Buffer the true poses ``(N, 3)`` (world frame, yaw [rad]) and liveness at ``tick``."""
        self._truth_ticks.append(int(tick))
        self._truth_t.append(float(t_s))
        p = np.array(poses, dtype=np.float64).reshape(-1, 3)
        self._truth_poses.append(p)
        self._truth_alive.append(np.array(alive, dtype=np.bool_).reshape(-1))
        if self._n_truth % self.trail_every == 0:
            for i in range(min(len(p), self.n_agents)):
                self._trails[i] = _append_thinned(self._trails[i], p[i, :2])
        self._n_truth += 1
        self._maybe_flush()

    def log_agent_pose(
        self,
        tick: int,
        t_s: float,
        agent_id: int,
        pose_map: FloatArray,
        believed_others: Mapping[int, Any] | FloatArray,
    ) -> None:
        """Buffer agent ``agent_id``'s pose estimate (x, y [m], yaw [rad]) in its map frame and
        its belief about the others, also in its own map frame: ``{j: (x, y, yaw)}``, or the
        ``(K, 4)`` rows ``(j, x, y, yaw)`` as telemetry carries them."""
        b = self._agents.get(agent_id)
        if b is None:
            b = self._agents[agent_id] = _PoseBuffer()
        p = np.array(pose_map, dtype=np.float64).reshape(3)
        if b.n % self.trail_every == 0:
            b.path = _append_thinned(b.path, p[:2])
        b.n += 1
        b.ticks.append(int(tick))
        b.t_s.append(float(t_s))
        b.poses.append(p)
        if isinstance(believed_others, Mapping):
            rows = [(float(j), *map(float, q)) for j, q in believed_others.items()]
            believed_others = np.array(rows, dtype=np.float64)
        b.others.append(np.asarray(believed_others, dtype=np.float64).reshape(-1, 4))
        b.last = p

    def log_agent_maps(
        self,
        tick: int,
        t_s: float,
        agent_id: int,
        maps: tuple[NDArray[np.uint8] | None, NDArray[np.uint8] | None],
        at: tuple[int, int, int] | None = None,
    ) -> None:
        """Buffer agent ``agent_id``'s SLAM map and coverage map ``maps`` (uint8 grids,
        either may be None); they go out with the next flush, as image columns. With ``at``
        (map side, first row, first column) they are the parts of maps of that side that
        start there, every other cell unknown (SLAM) or never seen (coverage)
        (`protocol.map_window`): they are buffered as parts and sent whole. The coverage map
        goes as it is, its values class ids that the static annotation context colours. Maps
        of another side than the configuration's have their images placed for their own."""
        slam_map, coverage_map = maps
        side = at[0] if at is not None else next((m.shape[0] for m in maps if m is not None), None)
        if side is not None and side != self._map_sides.get(agent_id, self.config.map_size):
            self._map_sides[agent_id] = side
            log_map_size(self.rec, agent_id, side, self.config.cell_m)
        if slam_map is not None:
            part = _Part.of(slam_map, at, SLAM_FILL)
            self._buffer_image(f"agent/{agent_id}/map", tick, t_s, part, "L")
        if coverage_map is not None:
            part = _Part.of(coverage_map, at, COVERAGE_FILL)
            self._buffer_image(f"agent/{agent_id}/coverage", tick, t_s, part, "classes")

    def _buffer_image(
        self, entity: str, tick: int, t_s: float, part: _Part, kind: _ImageKind
    ) -> None:
        buf = self._images.setdefault(entity, ([], [], [], kind))
        if buf[2] and buf[2][0].shape != part.shape:
            self._flush_images(entity)  # one column holds one image size
            buf = self._images.setdefault(entity, ([], [], [], kind))
        buf[0].append(int(tick))
        buf[1].append(float(t_s))
        buf[2].append(part)
        self._image_bytes += part.cells.nbytes
        if self._image_bytes > IMAGE_BUFFER_BYTES:
            for e in list(self._images):
                self._flush_images(e)

    def log_scalars(self, tick: int, t_s: float, values: Mapping[str, float | None]) -> None:
        """Buffer time-series values; key ``k`` goes to entity ``series/k`` (None skipped).

        Keys may contain ``/`` (e.g. ``radio/packets_sent``); other characters outside
        ``[A-Za-z0-9_]`` become ``_``. Put coverage figures under ``coverage`` or
        ``coverage/...`` to have them in the coverage plot.
        """
        for key, v in values.items():
            if v is None:
                continue
            col = self._scalars.get(key)
            if col is None:
                col = self._scalars[key] = ([], [], [])
            col[0].append(int(tick))
            col[1].append(float(t_s))
            col[2].append(float(v))

    # -- batching -----------------------------------------------------------------------------

    def _maybe_flush(self) -> None:
        if self._n_truth - self._flushed_at >= self.flush_every or (
            time.monotonic() - self._last_flush >= self.flush_s
        ):
            self._flushes += 1
            k = self._flushes
            self._send(k % self.columns_every == 0, k % self.series_every == 0)

    def flush(self) -> None:
        """Send every buffered column now."""
        self._send(columns=True, series=True)

    def _send(self, columns: bool, series: bool) -> None:
        """A row of each trail and path; send the poses', maps', trails' and paths' columns if
        ``columns``, the time series' if ``series``."""
        self._snap_trails()
        if columns:
            self._flush_strips()
            self._flush_truth()
            for i, b in self._agents.items():
                self._flush_agent(i, b)
            for entity in list(self._images):
                self._flush_images(entity)
        if series:
            self._flush_scalars()
        self._last_flush = time.monotonic()
        self._flushed_at = self._n_truth

    def _snap_trails(self) -> None:
        """A row of each trail and path that has a pose since its last: up to that pose."""
        if self._truth_ticks and self._n_truth != self._trail_at:
            self._trail_at = self._n_truth
            last = self._truth_poses[-1]
            tick, t_s = self._truth_ticks[-1], self._truth_t[-1]
            for i in range(min(len(last), self.n_agents)):
                trail = np.vstack([*self._trails[i], last[i : i + 1, :2]])
                self._strip(f"world/uav/{i}/trail", (tick, t_s), trail, (i, True))
        for i, b in self._agents.items():
            if not b.ticks or b.last is None or b.n == b.path_at:
                continue
            b.path_at = b.n
            path = np.vstack([*b.path, b.last[None, :2]])
            self._strip(f"agent/{i}/path", (b.ticks[-1], b.t_s[-1]), path, (i, False))

    def _strip(
        self, entity: str, at: tuple[int, float], strip: FloatArray, of: tuple[int, bool]
    ) -> None:
        """Buffer a row of ``entity``: ``strip`` at (tick, time [s]) ``at``, of (UAV, whether
        it is a trail) ``of``."""
        buf = self._strips.setdefault(entity, ([], [], [], *of))
        buf[0].append(int(at[0]))
        buf[1].append(float(at[1]))
        buf[2].append(strip)

    def _flush_strips(self) -> None:
        for entity, (ticks, t_s, strips, i, trail) in self._strips.items():
            k = len(strips)
            cols = rr.LineStrips2D.columns(
                strips=strips,
                colors=[rgba(i)] * k,
                radii=[0.02] * k,
                draw_order=[20.0] * k if trail else None,  # the trails over the footprints
            )
            self.rec.send_columns(
                entity, indexes=_times(ticks, t_s), columns=cols.partition([1] * k)
            )
        self._strips = {}

    def _flush_images(self, entity: str) -> None:
        ticks, t_s, parts, kind = self._images.pop(entity)
        self._image_bytes -= sum(m.cells.nbytes for m in parts)
        if not parts:
            return
        h, w = parts[0].shape
        whole = np.empty((len(parts), h, w), dtype=np.uint8)
        for image, part in zip(whole, parts, strict=True):
            part.into(image)
        buffer = whole.reshape(len(parts), -1)
        if kind == "classes":
            fmt = rr.components.ImageFormat(width=w, height=h, channel_datatype="U8")
            columns = rr.SegmentationImage.columns(
                buffer=buffer, format=[fmt] * len(parts), opacity=[1.0] * len(parts)
            )
        else:
            fmt = rr.components.ImageFormat(
                width=w, height=h, color_model=kind, channel_datatype="U8"
            )
            columns = rr.Image.columns(buffer=buffer, format=[fmt] * len(parts))
        self.rec.send_columns(entity, indexes=_times(ticks, t_s), columns=columns)

    def _flush_truth(self) -> None:
        if not self._truth_ticks:
            return
        rec = self.rec
        poses = np.stack(self._truth_poses)  # (K, N, 3)
        alive = np.stack(self._truth_alive)  # (K, N)
        idx = _times(self._truth_ticks, self._truth_t)
        r_c, w, l_across = self.config.camera
        for i in range(min(poses.shape[1], self.n_agents)):
            p = poses[:, i, :]
            colours = np.where(alive[:, i : i + 1], np.array(rgba(i)), np.array(_DEAD_RGBA))
            rec.send_columns(
                f"world/uav/{i}",
                indexes=idx,
                columns=rr.Points2D.columns(positions=p[:, :2], colors=colours.astype(np.uint8)),
            )
            # A (K, 5, 2) array is K one-strip rows (rerun's numpy path, not a list of arrays).
            fp: Any = camera_footprints(p, r_c, w, l_across)
            rec.send_columns(
                f"world/uav/{i}/footprint",
                indexes=idx,
                columns=rr.LineStrips2D.columns(strips=fp, colors=colours.astype(np.uint8)),
            )
        self._truth_ticks, self._truth_t = [], []
        self._truth_poses, self._truth_alive = [], []

    def _flush_agent(self, i: int, b: _PoseBuffer) -> None:
        if not b.ticks:
            return
        rec = self.rec
        idx = _times(b.ticks, b.t_s)
        poses = np.stack(b.poses)
        rec.send_columns(
            f"agent/{i}/pose",
            indexes=idx,
            columns=rr.Arrows2D.columns(
                origins=poses[:, :2], vectors=_headings(poses), colors=[rgba(i)] * len(poses)
            ),
        )
        lengths = [len(o) for o in b.others]
        if sum(lengths):
            rows = np.concatenate(b.others)
            ids = rows[:, 0].astype(np.int64)
            op = rows[:, 1:]
            cols = rr.Arrows2D.columns(
                origins=op[:, :2],
                vectors=_headings(op),
                colors=_RGBA[ids % len(_RGBA)],
                labels=[str(j) for j in ids.tolist()],
            )
            rec.send_columns(f"agent/{i}/others", indexes=idx, columns=cols.partition(lengths))
        b.ticks, b.t_s, b.poses, b.others = [], [], [], []

    def _flush_scalars(self) -> None:
        for key, (ticks, t_s, v) in self._scalars.items():
            if not ticks:
                continue
            self.rec.send_columns(
                f"series/{_KEY_RE.sub('_', key)}",
                indexes=_times(ticks, t_s),
                columns=rr.Scalars.columns(scalars=np.asarray(v, dtype=np.float64)),
            )
            ticks.clear()
            t_s.clear()
            v.clear()

    # -- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Flush everything, finish the file and disconnect from the viewer (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
            # a live viewer that went away fails the flush; the file sink is unaffected
            with contextlib.suppress(RuntimeError):
                self.rec.flush(timeout_sec=self.config.close_timeout_s)
        finally:
            self.rec.disconnect()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

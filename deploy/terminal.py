"""Terminal output of a run: a one-line progress bar and the end-of-run summary table.

`Progress` redraws a single line (carriage return, no newline) with simulated time, coverage
and the real-time factor, at most every ``min_interval_s`` of wall time, and only when the
stream is a TTY (unless ``force``), so logs and pipes stay clean. `summary_table` formats the
monitor's ``summary.json`` (what was run, coverage, ICP, radio, safety, and a row per agent),
contacts highlighted; missing keys and nulls print as "–" (the fields: docs/summary.md).
`timing_warnings` says when a real-time run was not its seed's alone. `QuietWhenGone` is a
stream that goes quiet once its reader has gone (``nanoswarm run 2>&1 | head -1``).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TextIO

DASH = "–"
#: ANSI bold red, and back to normal: a contact in the results table at a terminal
ALERT, NORMAL = "\033[1;31m", "\033[0m"


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class QuietWhenGone:
    """A text stream that writes to ``inner`` until its reader goes away, then nowhere: the
    first write or flush that meets a closed pipe points ``inner``'s file descriptor at
    /dev/null (so that the interpreter's last flush does not fail either), and the caller goes
    on. A run whose terminal pipe was closed still flies to its end and writes its files."""

    def __init__(self, inner: TextIO) -> None:
        self.inner = inner
        self.gone = False

    def write(self, text: str) -> int:
        if not self.gone:
            try:
                return self.inner.write(text)
            except BrokenPipeError:
                self._go_quiet()
        return len(text)

    def flush(self) -> None:
        if not self.gone:
            try:
                self.inner.flush()
            except BrokenPipeError:
                self._go_quiet()

    def isatty(self) -> bool:
        return not self.gone and _isatty(self.inner)

    def _go_quiet(self) -> None:
        self.gone = True
        try:
            fd = self.inner.fileno()
        except (AttributeError, ValueError, OSError):
            return
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, fd)
        finally:
            os.close(devnull)
        with contextlib.suppress(OSError, ValueError):
            self.inner.flush()  # what was buffered goes to /dev/null


class Progress:
    """A throttled one-line progress bar: ``[#####.....]  42.0/180.0 s  cov 63.2 %  31.5× rt``."""

    def __init__(
        self,
        total_s: float,
        *,
        stream: TextIO | None = None,
        force: bool = False,
        min_interval_s: float = 0.2,
        width: int = 28,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """Args:
        total_s: the mission's simulated duration [s].
        stream: where to write (default ``sys.stderr``).
        force: draw even when ``stream`` is not a TTY.
        min_interval_s: least wall time between two redraws [s].
        width: bar width in characters.
        clock: wall clock [s] (injectable for tests).
        """
        self.total_s = max(float(total_s), 1e-9)
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = force or _isatty(self.stream)
        self.min_interval_s = float(min_interval_s)
        self.width = int(width)
        self._clock = clock
        self._t0 = clock()
        self._last_draw = -math.inf
        self._last_len = 0
        self.draws = 0

    def line(self, sim_s: float, coverage: float | None, realtime_factor: float | None) -> str:
        """The text of the bar for these values (coverage as a fraction 0…1)."""
        frac = min(max(sim_s / self.total_s, 0.0), 1.0)
        filled = round(frac * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        cov = DASH if coverage is None else f"{100.0 * coverage:5.1f} %"
        rtf = DASH if realtime_factor is None else f"{realtime_factor:5.1f}×"
        return f"[{bar}] {sim_s:6.1f}/{self.total_s:.1f} s  cov {cov}  {rtf} rt"

    def update(
        self, sim_s: float, coverage: float | None = None, realtime_factor: float | None = None
    ) -> None:
        """Redraw if enabled and at least ``min_interval_s`` passed since the last redraw.

        ``realtime_factor`` defaults to simulated time over wall time since construction.
        """
        if not self.enabled:
            return
        now = self._clock()
        if now - self._last_draw < self.min_interval_s:
            return
        self._draw(sim_s, coverage, realtime_factor, now)

    def _draw(
        self, sim_s: float, coverage: float | None, realtime_factor: float | None, now: float
    ) -> None:
        if realtime_factor is None:
            wall = now - self._t0
            realtime_factor = sim_s / wall if wall > 0 else None
        text = self.line(sim_s, coverage, realtime_factor)
        pad = " " * max(0, self._last_len - len(text))
        self.stream.write("\r" + text + pad)
        self.stream.flush()
        self._last_len = len(text)
        self._last_draw = now
        self.draws += 1

    def close(self, sim_s: float | None = None, coverage: float | None = None) -> None:
        """Draw the final state (if given) and end the line."""
        if not self.enabled:
            return
        if sim_s is not None:
            self._draw(sim_s, coverage, None, self._clock())
        if self.draws:
            self.stream.write("\n")
            self.stream.flush()


def _f(v: object, fmt: str = "{:.3g}", unit: str = "") -> str:
    if v is None:
        return DASH
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        if isinstance(v, float) and not math.isfinite(v):
            return str(v)
        return fmt.format(v) + unit
    return str(v)


def _pct(v: object) -> str:
    return _f(v if v is None else 100.0 * float(v), "{:.1f}", " %")  # type: ignore[arg-type]


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(header)]
    out = ["  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True))]
    out.append("  ".join("-" * w for w in widths))
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return out


def _options_line(summary: Mapping[str, Any]) -> str:
    o: Mapping[str, Any] = summary.get("options") or {}
    speed = o.get("speed")
    pace = DASH if speed is None else ("lockstep" if speed == 0 else f"{speed:g}× real time")
    faults = o.get("faults_file")
    digest = o.get("faults_sha256")
    version = _f(summary.get("software_version"))
    commit = summary.get("software_commit")
    return (
        f"run {pace} · {_f(o.get('duration_s'), '{:g}', ' s')} asked · loss"
        f" {_f(o.get('loss'), '{:g}')} · flow drift ×{_f(o.get('flow_drift'), '{:g}')}"
        f" · map {_f(o.get('map_size'), '{}')} cells · known starts {_f(o.get('known_starts'))}"
        f" · faults {f'{faults} ({digest[:12]})' if faults and digest else 'none'}"
        f" · nanoswarm {version}{f' ({commit[:10]})' if commit else ''}"
    )


def _safety_line(safety: Mapping[str, Any], color: bool) -> str:
    wall, uav = safety.get("wall_contacts"), safety.get("uav_contacts")
    text = (
        f"safety wall contacts {_f(wall, '{}')} · UAV contacts {_f(uav, '{}')} · min UAV"
        f" distance {_f(safety.get('uav_min_distance_m'), '{:.2f}', ' m')}"
    )
    if not (wall or uav):
        return text
    return f"{ALERT}{text}{NORMAL}" if color else f"{text}  <- CONTACT"


def summary_table(summary: Mapping[str, Any], color: bool = False) -> str:
    """A short human-readable table of a run's ``summary.json`` (nulls shown as "–");
    ``color``: highlight contacts with ANSI colours (else with a marker)."""
    g = summary.get
    cov: Mapping[str, Any] = g("coverage") or {}
    icp: Mapping[str, Any] = g("icp") or {}
    radio: Mapping[str, Any] = g("radio") or {}
    safety: Mapping[str, Any] = g("safety") or {}
    lines = [
        f"world {_f(g('world'))} · {_f(g('agents'))} agents · seed {_f(g('seed'))}"
        + (" · INTERRUPTED" if g("interrupted") else ""),
        _options_line(summary),
        f"sim {_f(g('sim_seconds'), '{:.1f}', ' s')} in {_f(g('wall_seconds'), '{:.1f}', ' s')}"
        f" wall ({_f(g('realtime_factor'), '{:.1f}', '×')} real time; flying"
        f" {_f((g('wall_phases') or {}).get('mission_s'), '{:.1f}', ' s')})",
        f"coverage final {_pct(cov.get('final'))} · t50 {_f(cov.get('t50_s'), '{:.1f}', ' s')}"
        f" · t90 {_f(cov.get('t90_s'), '{:.1f}', ' s')}"
        f" · unseen {_f(cov.get('unseen_regions'), '{}')} regions"
        f" ({_f(cov.get('unseen_m2'), '{:.1f}', ' m²')})",
        f"ICP pairs {len(icp.get('pairs') or [])} · median error"
        f" {_f(icp.get('trans_err_m_median'), '{:.3f}', ' m')}"
        f" / {_f(icp.get('rot_err_deg_median'), '{:.2f}', '°')}",
        f"radio sent {_f(radio.get('packets_sent'), '{}')} · delivered"
        f" {_f(radio.get('packets_delivered'), '{}')}"
        f" ({_f(radio.get('deliveries_per_packet'), '{:.1f}')} receivers a packet)"
        f" · dropped {_f(radio.get('packets_dropped'), '{}')}"
        f" · oversize {_f(radio.get('oversize_dropped'), '{}')}"
        f" · peak {_f(radio.get('max_bytes_per_s_per_agent'), '{:.0f}', ' B/s')}/agent",
        _safety_line(safety, color),
    ]
    per_agent: Sequence[Mapping[str, Any]] = g("per_agent") or []
    if per_agent:
        header = ["id", "alive", "dist m", "ATE m", "odo ATE m", "precision", "wall cov",
                  "pkts sent", "bytes sent", "pkts recv", "state B", "missed"]  # fmt: skip
        rows = [
            [
                _f(a.get("id"), "{}"),
                _f(a.get("alive_at_end")),
                _f(a.get("distance_m"), "{:.1f}"),
                _f(a.get("ate_rmse_m"), "{:.3f}"),
                _f(a.get("odometry_ate_rmse_m"), "{:.3f}"),
                _pct(a.get("map_precision")),
                _pct(a.get("map_wall_coverage")),
                _f(a.get("radio_packets_sent"), "{}"),
                _f(a.get("radio_bytes_sent"), "{}"),
                _f(a.get("radio_packets_received"), "{}"),
                _f(a.get("state_bytes"), "{}"),
                _f(a.get("missed_setpoints"), "{}"),
            ]
            for a in per_agent
        ]
        lines += ["", *_table(header, rows)]
    return "\n".join(lines)


def timing_warnings(summary: Mapping[str, Any]) -> list[str]:
    """What the terminal says of a run's timing: a real-time run whose agents missed
    setpoints is not its seed's alone, and an interrupted run covers less than asked."""
    o: Mapping[str, Any] = summary.get("options") or {}
    out = []
    missed = [int(a.get("missed_setpoints") or 0) for a in summary.get("per_agent") or []]
    speed = o.get("speed")
    if speed and sum(missed):
        viewer = " (a live viewer shared the CPU)" if o.get("viewer") else ""
        out.append(
            f"warning: {sum(missed)} setpoints missed at --speed {speed:g} (per agent"
            f" {', '.join(map(str, missed))}){viewer}: the agents answered late, so this run"
            " is not its seed's alone; only lockstep runs (--speed 0) reproduce exactly"
        )
    if summary.get("interrupted"):
        out.append(
            f"the mission was interrupted at {_f(summary.get('sim_seconds'), '{:.1f}', ' s')}"
            f" of {_f(o.get('duration_s'), '{:g}', ' s')}: the figures cover the ticks flown"
        )
    return out

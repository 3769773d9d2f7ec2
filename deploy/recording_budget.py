"""The recording's size budget, and the disk a run's files need.

`RecordingBudget` watches ``recording.rrd`` grow as the monitor feeds it. When its growth
of the last `RATE_WINDOW_S` would fill more than half the budget left before the mission's
end, it thins what goes in from then on by a power of two: the maps, the agents' poses and
the true poses are logged at one in 2, 4, … of the ticks they were logged at before; when
the growth would fill less than a quarter of it, the thinning is halved. The
summary's ``recording`` section says the budget, from when the recording was thinned and
how much.

`estimate_bytes` is what a run's output folder will take, for the launcher to refuse a
``--duration`` that does not fit the free disk before it starts anything.
"""

from __future__ import annotations

import math
import os
import shutil
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from deploy.summary import RecordingSummary

#: the default budget of a run's recording [MB, 2**20 bytes]
DEFAULT_BUDGET_MB = 100.0
#: what an undecimated recording takes per UAV and simulated second [bytes]: the paper
#: mission's (3 UAVs, 180 s) is 2.9 MB, about 5.4 kB; with a margin
RECORDING_BYTES_PER_UAV_S = 8 * 1024
#: the report (png and svg), the summary and the logs, about; with a margin [bytes]
OTHER_FILES_BYTES = 4 * 2**20
#: the logs' share per UAV and simulated second [bytes] (a few lines a minute)
LOG_BYTES_PER_UAV_S = 64


@dataclass(frozen=True)
class BudgetConfig:
    budget_mb: float = DEFAULT_BUDGET_MB  # the recording's size budget [MB]
    check_every_ticks: int = 50  # how often the file's size is looked at [ticks]


#: the recording's growth is measured over this much simulated time [s]: several of the
#: recorder's flushes (`deploy.recording.RecorderConfig.flush_every`, 10 s)
RATE_WINDOW_S = 40.0
#: the growth before this simulated time [s] is the static scene's and the first flush's
#: (`deploy.recording.RecorderConfig.flush_every`): not the mission's pace
WARMUP_S = 10.0
#: thinned data is thinned half as much again when its growth would fill less than one
#: this-many-th of the room left (the hysteresis keeps the stride from flapping)
RELAX_BELOW = 4.0
#: the most the data is thinned: one in this many
MAX_STRIDE = 4096


class RecordingBudget:
    """Whether a tick's data still goes into the recording at ``path`` (`keeps`), and the
    thinning so far (`summary`). ``duration_s``: the mission's, if known (else the
    recording is kept as if the mission went on as long again as it has flown)."""

    def __init__(
        self, path: Path, config: BudgetConfig | None = None, duration_s: float | None = None
    ) -> None:
        self.config = config or BudgetConfig()
        self.path = path
        self.duration_s = duration_s
        self.budget_bytes = int(self.config.budget_mb * 2**20)
        #: data is logged at every ``stride``-th of the ticks it would be logged at
        self.stride = 1
        self.decimated_from_s: float | None = None
        self._last_check = -(10**9)
        self._sizes: deque[tuple[float, int]] = deque()  # (sim time [s], file size) looked at

    def check(self, tick: int, t_s: float) -> None:
        """Look at the file's size (every ``check_every_ticks``): if the growth of the last
        `RATE_WINDOW_S` would fill half the budget left before the mission's end, thin the
        data logged from here on by the power of two that keeps it within; if it would fill
        less than a `RELAX_BELOW`-th, thin it half as much, but for the mission's last
        `RATE_WINDOW_S`."""
        if tick - self._last_check < self.config.check_every_ticks or t_s < WARMUP_S:
            return
        self._last_check = tick
        try:
            size = os.stat(self.path).st_size
        except OSError:
            return
        self._sizes.append((t_s, size))
        while self._sizes[0][0] < t_s - RATE_WINDOW_S:
            self._sizes.popleft()
        t0, size0 = self._sizes[0]
        if t_s - t0 < RATE_WINDOW_S / 2:
            return  # too short a window to know the rate
        rate = (size - size0) / (t_s - t0)
        left = self.duration_s - t_s if self.duration_s is not None else t_s
        room = (self.budget_bytes - size) / 2.0  # half: the sinks' lag, the last flush
        need = rate * max(left, 0.0)
        if need > room:
            factor = MAX_STRIDE if room <= 0 else 2 ** math.ceil(math.log2(need / room))
            self.stride = min(self.stride * factor, MAX_STRIDE)
            if self.decimated_from_s is None:
                self.decimated_from_s = round(t_s, 3)
        elif need * RELAX_BELOW <= room and self.stride > 1 and left >= RATE_WINDOW_S:
            # thinned more than it needs (an early pace overestimated); not in the last
            # RATE_WINDOW_S, where little is left to record and the halvings would let the
            # last flush and the file's footer through at the full pace
            self.stride //= 2
        else:
            return
        self._sizes.clear()  # the rate changes with the stride
        self._sizes.append((t_s, size))

    def keeps(self, count: int) -> bool:
        """Whether the ``count``-th occurrence of a kind of data (each kind counts its own)
        still goes in."""
        return count % self.stride == 0

    def summary(self) -> RecordingSummary:
        from deploy.summary import RecordingSummary

        return RecordingSummary(
            budget_mb=self.config.budget_mb,
            decimated_from_s=self.decimated_from_s,
            kept_every=self.stride,
        )


def estimate_bytes(n_agents: int, duration_s: float, budget_mb: float) -> int:
    """What a run's output folder takes at most, about [bytes]."""
    recording = min(RECORDING_BYTES_PER_UAV_S * n_agents * duration_s, budget_mb * 2**20)
    logs = LOG_BYTES_PER_UAV_S * n_agents * duration_s
    return int(recording + logs + OTHER_FILES_BYTES)


def free_bytes(out: Path) -> int:
    """The free space of the file system ``out`` is (or will be) on [bytes]."""
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return int(shutil.disk_usage(probe).free)

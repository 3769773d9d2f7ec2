"""The recording's size budget: a file growing at any pace stays within it, the thinning is
reported, and a run whose files would not fit the free disk is refused with the estimate."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from deploy import recording_budget
from deploy.recording_budget import BudgetConfig, RecordingBudget, estimate_bytes
from protocol.messages import TICK_S
from tests.conftest import run_cli


def _fly(
    tmp_path: Path, duration_s: float, rate: object, budget_mb: float = 4.0
) -> tuple[int, RecordingBudget]:
    """Grow a file as a recorder would: ``rate(t_s)`` bytes a second of what it is fed,
    thinned by the budget's stride; the file's size at the end."""
    path = tmp_path / "recording.rrd"
    path.write_bytes(b"")
    budget = RecordingBudget(path, BudgetConfig(budget_mb), duration_s)
    size = 300_000.0  # the static scene
    for tick in range(int(duration_s / TICK_S) + 1):
        t_s = tick * TICK_S
        budget.check(tick, t_s)
        size += rate(t_s) * TICK_S / budget.stride  # type: ignore[operator]
        if tick % 100 == 0:  # the recorder flushes every 10 s
            os.truncate(path, int(size))
    return int(size), budget


@pytest.mark.parametrize(
    "rate",
    [lambda t: 16_000.0, lambda t: 4_000.0 + 20.0 * t, lambda t: 80_000.0 if t > 900 else 2_000.0],
    ids=["steady", "growing", "a burst late"],
)
def test_that_a_long_recording_stays_within_its_budget(tmp_path: Path, rate: object) -> None:
    size, budget = _fly(tmp_path, 3600.0, rate)
    assert budget.budget_bytes / 4 < size <= budget.budget_bytes  # within, and not starved
    assert budget.decimated_from_s is not None
    s = budget.summary()
    assert (s.budget_mb, s.kept_every) == (4.0, budget.stride)


def test_that_a_recording_within_its_budget_is_not_thinned(tmp_path: Path) -> None:
    size, budget = _fly(tmp_path, 180.0, lambda t: 16_000.0, budget_mb=100.0)
    assert size == pytest.approx(300_000 + 16_000 * 180, rel=1e-3)  # all of it
    assert budget.stride == 1 and budget.decimated_from_s is None
    assert budget.keeps(1) and budget.keeps(3)


def test_that_a_run_that_does_not_fit_the_disk_is_refused_with_the_estimate(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from deploy.cli import main

    class Usage:
        free = 20 * 2**20

    monkeypatch.setattr(recording_budget.shutil, "disk_usage", lambda p: Usage())
    need = estimate_bytes(3, 3600.0, 100.0)
    assert need > Usage.free
    code = main(["run", "--duration", "3600", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert f"need about {need / 2**20:.0f} MB" in err[0] and "20 MB free" in err[0]
    assert err[0].startswith("nanoswarm: --duration 3600")
    # a smaller budget fits
    assert estimate_bytes(3, 3600.0, 8.0) < Usage.free


def test_that_a_run_keeps_its_recording_within_the_budget_and_says_so(tmp_path: Path) -> None:
    """120 s of the paper mission record about 1.5 MB: with a budget of 1 MB it is thinned,
    and the file, its last flush and footer included, stays within it."""
    out = tmp_path / "o"
    proc = run_cli(["--duration", "120", "--recording-budget", "1", "--out", str(out)])
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["recording"]["budget_mb"] == 1.0
    kept = s["recording"]["kept_every"]
    assert kept >= 1 and kept & (kept - 1) == 0  # a power of two
    assert 0.0 < s["recording"]["decimated_from_s"] < 120.0
    assert (out / "recording.rrd").stat().st_size <= 2**20

"""A run's results are never lost or mixed: the output folder's lock, ``--overwrite``, the
summary written atomically (a full disk keeps what was there), the files reported only if
they exist, the run's certificates gone even after a SIGKILL, start-up failures within
seconds, and an interrupted run's real mission time."""

from __future__ import annotations

import dataclasses
import errno
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deploy import certs, launcher
from deploy.checks import OptionError
from deploy.outdir import LOCK_FILE, OutLock
from deploy.specs import RunOptions, WorldSpec
from deploy.summary import write_json
from tests.conftest import child_env, nanoswarm_cmd, run_cli


def test_that_a_second_run_on_a_locked_folder_is_refused(tmp_path: Path) -> None:
    first = OutLock(tmp_path / "o")
    try:
        with pytest.raises(OptionError, match=f"another run \\(pid {os.getpid()}\\)"):
            OutLock(tmp_path / "o", overwrite=True)
    finally:
        first.release()
    OutLock(tmp_path / "o").release()  # free again


def test_that_a_lock_left_by_a_killed_run_does_not_block(tmp_path: Path) -> None:
    out = tmp_path / "o"
    code = (
        "import os, pathlib\nfrom deploy.outdir import OutLock\n"
        f"OutLock(pathlib.Path({str(out)!r}))\nos.kill(os.getpid(), 9)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], env=child_env(), timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert (out / LOCK_FILE).exists()
    OutLock(out).release()


def test_that_earlier_results_stay_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "o"
    (out / "logs").mkdir(parents=True)
    (out / "summary.json").write_text("{}")
    (out / "logs" / "world.log").write_text("old")
    with pytest.raises(OptionError, match=r"earlier run's summary\.json; --overwrite"):
        OutLock(out)
    assert (out / "summary.json").read_text() == "{}"
    OutLock(out, overwrite=True).release()
    assert not (out / "summary.json").exists() and not (out / "logs").exists()


def test_that_the_cli_refuses_a_second_run_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from deploy.cli import main

    (tmp_path / "summary.json").write_text("{}")
    assert main(["run", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--overwrite" in err[0]


def test_that_a_full_disk_keeps_the_summary_there_and_leaves_no_temporary_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "summary.json"
    write_json(path, {"coverage": 1})

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left"):
        write_json(path, {"coverage": 2})
    assert json.loads(path.read_text()) == {"coverage": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_that_the_monitor_names_the_file_it_cannot_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from deploy import monitor

    def full(path: Path, summary: object) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(monitor, "write_summary", full)
    assert not monitor._write_summary(tmp_path, None)  # type: ignore[arg-type]
    err = capsys.readouterr().err
    assert err == f"monitor: {tmp_path / 'summary.json'}: cannot write (No space left on device)\n"


def test_that_a_full_disk_under_a_file_size_limit_is_one_line_and_keeps_what_was_written(
    tmp_path: Path,
) -> None:
    """A real write that the kernel refuses (``RLIMIT_FSIZE``: EFBIG as a full disk gives
    ENOSPC): the summary there before stays whole."""
    path = tmp_path / "summary.json"
    write_json(path, {"kept": True})
    code = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (1000, 1000))\n"
        "from deploy.summary import write_json\n"
        f"try:\n    write_json(__import__('pathlib').Path({str(path)!r}), {{'x': 'y' * 5000}})\n"
        "except OSError as e:\n    print(e.strerror); sys.exit(2)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], env=child_env(), capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout.strip() == "File too large"
    assert json.loads(path.read_text()) == {"kept": True}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_that_only_files_that_exist_are_reported_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from deploy.cli import _results

    (tmp_path / "recording.rrd").write_bytes(b"x")
    _results(tmp_path, table=False)
    assert capsys.readouterr().err == f"nanoswarm: wrote {tmp_path}/recording.rrd\n"
    _results(tmp_path / "none", table=False)
    assert capsys.readouterr().err == ""


def test_that_a_killed_launchers_certificates_are_removed_by_the_next_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(certs.tempfile, "tempdir", str(tmp_path))
    code = (
        "import os, sys\nfrom deploy.certs import run_certs\n"
        "with run_certs(1) as f:\n    print(f, flush=True); os.kill(os.getpid(), 9)\n"
    )
    env = dict(child_env(), TMPDIR=str(tmp_path))
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60
    )
    left = Path(proc.stdout.strip())
    assert proc.returncode == -signal.SIGKILL and (left / "ca.pem").is_file()
    assert left.parent == certs.runs_folder()
    with certs.run_certs(1) as mine:
        assert not left.exists()  # the next run cleaned it
        assert certs.remove_stale(certs.runs_folder()) == []  # its own stays while it runs
        assert Path(mine, "ca.pem").is_file()
    assert list(certs.runs_folder().iterdir()) == []


def test_that_a_world_dying_at_start_up_ends_the_run_in_seconds_with_its_words(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    @dataclasses.dataclass(frozen=True)
    class DyingWorld(WorldSpec):
        module = "tests.dying"

    monkeypatch.setattr(launcher, "WorldSpec", DyingWorld)
    opts = dataclasses.replace(RunOptions(), duration=5.0, quiet=True, out=tmp_path / "o")
    out = io.StringIO()
    t0 = time.monotonic()
    status = launcher.run_mission(opts, out)
    took = time.monotonic() - t0
    assert status == 1
    assert "world exited with status 3 at start-up: world: the floor plan is gone" in out.getvalue()
    assert took < 30.0, took


def test_that_an_agent_dying_at_start_up_ends_the_run_in_seconds_with_its_error(
    tmp_path: Path,
) -> None:
    onboard = tmp_path / "picky.py"
    onboard.write_text(
        "class Picky:\n    def __init__(self, uav, seed, config):\n"
        "        if uav == 1:\n            raise RuntimeError('no second UAV')\n"
        "    def tick(self, frame):\n        return None\n"
    )
    t0 = time.monotonic()
    proc = run_cli(
        ["--duration", "5", "--out", str(tmp_path / "o"), "--onboard", f"{onboard}:Picky"]
    )
    took = time.monotonic() - t0
    assert proc.returncode == 1, proc.stderr
    assert "agent1 exited with status 2 at start-up" in proc.stderr
    assert "no second UAV" in proc.stderr
    assert took < 40.0, took


def test_that_an_interrupted_run_reports_its_real_mission_time(tmp_path: Path) -> None:
    out = tmp_path / "o"
    cmd = [
        *nanoswarm_cmd(),
        "run",
        "--quiet",
        "--duration",
        "600",
        "--speed",
        "1",
        "--out",
        str(out),
    ]
    with subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=child_env()) as proc:
        assert proc.stderr is not None
        try:
            line = proc.stderr.readline()  # "mission started": the first tick has been flown
            assert "mission started" in line, line
            time.sleep(4.0)  # the mission to be interrupted flies this long
            proc.send_signal(signal.SIGINT)
            proc.wait(90)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    assert proc.returncode == 130
    phases = json.loads((out / "summary.json").read_text())["wall_phases"]
    assert 3.5 <= phases["mission_s"] <= 15.0, phases


def _interpreter_start_s() -> float:
    """How long this machine takes now to start Python to the CLI's first line: the time
    before which a Ctrl-C meets only the interpreter's own start."""
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-c", "pass"], env=child_env(), timeout=60, check=True)
    return time.monotonic() - t0


def _ctrl_c_after(out: Path, after_s: float) -> tuple[int, str]:
    """``nanoswarm run`` interrupted ``after_s`` past the interpreter's start: its exit
    status and what it wrote to stderr."""
    cmd = [*nanoswarm_cmd(), "run", "--quiet", "--duration", "5", "--out", str(out)]
    start_s = _interpreter_start_s()
    with subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=child_env()) as proc:
        time.sleep(start_s + after_s)
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=90)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    return proc.returncode, err


@pytest.mark.parametrize("after_s", [0.05, 0.25, 0.45])
def test_that_ctrl_c_at_the_start_prints_no_traceback(tmp_path: Path, after_s: float) -> None:
    for attempt in range(4):
        code, err = _ctrl_c_after(tmp_path / f"o{attempt}", after_s)
        # a loaded machine may still be starting the interpreter itself (runpy, no line of
        # this project's yet): then Python's own traceback, and a later try; or it has not
        # yet installed its SIGINT handler: killed by the signal, having printed nothing
        early = code == -signal.SIGINT and not err.strip()
        if early or (
            "Traceback" in err and not re.search(r'File "[^"]*/(deploy|agent|world|protocol)/', err)
        ):
            after_s *= 2.0
            continue
        break
    assert "Traceback" not in err, err
    assert code in (0, 130), err

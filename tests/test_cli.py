"""Bad input: exit status 2 and a one-line message naming the input; `worlds` lists worlds."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from deploy.cli import main
from tests.conftest import child_env, nanoswarm_cmd

BOX = [[0, 0, 4, 0], [4, 0, 4, 4], [4, 4, 0, 4], [0, 4, 0, 0]]


def _write(tmp_path: Path, name: str, content: object) -> str:
    p = tmp_path / name
    p.write_text(content if isinstance(content, str) else json.dumps(content))
    return str(p)


def _bad(argv: list[str], capsys: pytest.CaptureFixture[str], needle: str) -> None:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0]


def test_that_a_missing_world_file_is_bad_input(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    path = str(tmp_path / "nowhere.json")
    _bad(["run", "--world", path, "--out", str(tmp_path / "o")], capsys, path)


def test_that_an_unknown_world_name_is_bad_input(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    _bad(["run", "--world", "atlantis", "--out", str(tmp_path / "o")], capsys, "atlantis")


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        ("{not json", "not valid JSON"),
        ({"name": "x", "walls": [], "starts": [[1, 1, 0]]}, "no walls"),
        ({"name": "x", "walls": [[0, 0, 1]], "starts": [[1, 1, 0]]}, "walls[0]"),
        ({"name": "x", "walls": BOX, "starts": [[1, 1, 0], [9, 9, 0], [2, 2, 0]]}, "starts[1]"),
        (
            {"name": "x", "walls": BOX, "starts": [[1, 1, 0], [2, 0.01, 0], [2, 2, 0]]},
            "inside a wall",
        ),
        ({"name": "x", "walls": BOX, "starts": [[1, 1, 0], [2, 2, 0]]}, "fewer than --agents 3"),
        ({"name": "x", "walls": BOX[:3], "starts": [[1, 1, 0]] * 3}, "not enclosed"),
        ([1, 2, 3], "JSON object"),
    ],
)
def test_that_a_malformed_world_file_is_bad_input(
    content: object, problem: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    path = _write(tmp_path, "w.json", content)
    code = main(["run", "--world", path, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and path in err[0] and problem in err[0], err


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--agents", "0"),
        ("--agents", "-2"),
        ("--agents", "three"),
        ("--duration", "0"),
        ("--duration", "-5"),
        ("--loss", "1"),
        ("--loss", "-0.1"),
        ("--flow-drift", "-1"),
        ("--flow-drift", "11"),
        ("--flow-drift", "lots"),
        ("--speed", "-1"),
        ("--seed", "x"),
    ],
)
def test_that_bad_options_are_bad_input(
    option: str, value: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    _bad(["run", option, value, "--out", str(tmp_path / "o")], capsys, option)


def test_that_the_installed_cli_exits_2_with_one_line(tmp_path: Path) -> None:
    proc = subprocess.run(
        [*nanoswarm_cmd(), "run", "--world", "atlantis", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
        env=child_env(),
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "atlantis" in proc.stderr


def test_that_worlds_lists_every_builtin_world_with_its_free_area(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["worlds"]) == 0
    out = capsys.readouterr().out
    for name in ("two_rooms", "corridor", "office", "open_hall"):
        assert name in out
    two = next(line for line in out.splitlines() if line.startswith("two_rooms"))
    assert "7.2 x 4.0" in two


def test_that_a_small_swarm_links_as_peers_and_a_large_one_through_the_router() -> None:
    from deploy.specs import PEER_AGENTS_MAX, RunLink

    link = RunLink("tcp/127.0.0.1:7447", "r1")
    common = ["--connect", "tcp/127.0.0.1:7447", "--run", "r1", "--peer-listen", "tcp/127.0.0.1:0"]
    assert link.args() == common
    assert link.for_agents(3).args() == common
    assert link.for_agents(PEER_AGENTS_MAX).args() == common
    large = link.for_agents(PEER_AGENTS_MAX + 1).args()
    assert large == ["--connect", "tcp/127.0.0.1:7447", "--run", "r1"]


@pytest.mark.parametrize("role", ["router", "world", "agent", "monitor", "bridge", "slam-log"])
def test_that_every_role_rejects_an_unknown_option_in_one_line(
    role: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Bad options of every command: status 2 and one line (argparse prints the whole usage)."""
    from deploy import slam_log

    # slam-log's own parser (``python -m deploy.slam_log``), not the CLI's subcommand
    run = slam_log.main if role == "slam-log" else lambda argv: main([role, *argv])
    try:
        code = run(["--no-such-option"])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith(f"nanoswarm {role}: error: "), err


@pytest.mark.parametrize(
    ("argv", "hint"),
    [
        (["run", "--agnets", "4"], "did you mean --agents?"),
        (["run", "--flow-drfit=2"], "did you mean --flow-drift?"),
        (["rnu"], "did you mean run?"),
    ],
)
def test_that_a_mistyped_option_or_command_gets_the_nearest_one(
    argv: list[str], hint: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as stop:
        main(argv)
    lines = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2
    assert len(lines) == 1 and lines[0].endswith(hint), lines


def test_that_an_option_like_no_other_gets_no_suggestion(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--zzz"])
    assert capsys.readouterr().err.strip() == "nanoswarm: error: unrecognized arguments: --zzz"


def _closed_pipe() -> int:
    """The write end of a pipe whose reader has already gone (every write: EPIPE)."""
    r, w = os.pipe()
    os.close(r)
    return w


def test_that_a_listing_whose_reader_has_gone_stops_quietly_with_status_141() -> None:
    w = _closed_pipe()
    try:
        proc = subprocess.run(
            [*nanoswarm_cmd(), "worlds"], stdout=w, stderr=subprocess.PIPE, env=child_env(),
            timeout=60,
        )  # fmt: skip
    finally:
        os.close(w)
    assert proc.returncode == 141
    assert proc.stderr == b""


def test_that_a_run_whose_terminal_has_gone_flies_to_its_end_and_writes_its_files(
    tmp_path: Path,
) -> None:
    out = tmp_path / "run"
    w = _closed_pipe()
    try:
        proc = subprocess.run(
            [*nanoswarm_cmd(), "run", "--duration", "5", "--out", str(out)],
            stdout=w, stderr=w, env=child_env(), timeout=120,
        )  # fmt: skip
    finally:
        os.close(w)
    assert proc.returncode == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["sim_seconds"] == 5.0 and not s["interrupted"]
    assert (out / "recording.rrd").is_file() and (out / "report.png").is_file()

"""The onboard interface in process: finding an onboard by name, the errors a user can act
on, the platform's rules on what an onboard answers, the explorer seam and the baselines."""

from __future__ import annotations

import importlib.metadata
import math
import textwrap
from pathlib import Path

import pytest

from agent.host import OnboardError, OnboardHost
from agent.interface import OnboardConfig
from agent.loader import (
    LoadError,
    OnboardChoice,
    find_explorer,
    find_onboard,
    preflight,
    resolve,
)
from agent.onboard import Onboard
from deploy.local import fly_local
from protocol.messages import SensorFrame, Telemetry
from tests.conftest import REPO
from world.worldfile import load_world

#: a user's onboard that hovers; its ``tick`` is on line 9 of the file (see `_module`)
HOVER = """\
from protocol.messages import Setpoint


class Hover:
    def __init__(self, uav, seed, config):
        self.uav = uav
        self.ticks = 0

    def tick(self, frame):
        self.ticks += 1
        return Setpoint(frame.tick, self.uav, 0.0, 0.0, 0.0), None
"""


def _module(tmp_path: Path, body: str, name: str = "mine.py") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


def _frame(tick: int = 0, uav: int = 0) -> SensorFrame:
    return SensorFrame(tick, tick * 0.1, uav, (1000,) * 4 + (32767, 400), (0.1, 0.2, 0.3))


def _host(path: Path, cls: str, uav: int = 0) -> OnboardHost:
    return OnboardHost(resolve(OnboardChoice(f"{path}:{cls}")), uav, 0, OnboardConfig())


def _answering(tmp_path: Path, answer: str) -> OnboardHost:
    """A host over an onboard whose ``tick`` (line 6) returns ``answer``."""
    body = f"""\
import math
from protocol.messages import Setpoint, Telemetry
class Bad:
    def __init__(self, uav, seed, config):
        self.uav = uav
    def tick(self, frame):
        return {answer}
"""
    return _host(_module(tmp_path, body, "bad.py"), "Bad")


# -- finding an onboard --------------------------------------------------------------------


def test_that_the_paper_onboard_is_found_by_its_name_and_flies_through_the_interface() -> None:
    assert find_onboard("paper").cls is Onboard
    assert find_onboard("agent.onboard:Onboard").cls is Onboard
    host = OnboardHost(resolve(OnboardChoice()), 1, 0, OnboardConfig(map_size=120))
    assert isinstance(host.onboard, Onboard) and host.onboard.p.map_size == 120
    run = fly_local(load_world("two_rooms"), 2, 0, 3.0)
    assert run.summary["onboard"] == "paper" and run.summary["explorer"] is None
    assert all(a["error"] is None for a in run.summary["per_agent"])
    assert isinstance(run.agents[0], Onboard)


def test_that_a_module_name_a_file_and_an_entry_point_name_the_same_class(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _module(tmp_path, HOVER, "user_hover.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    by_module = find_onboard("user_hover:Hover")
    assert by_module.cls.__name__ == "Hover" and by_module.line == 4
    by_file = find_onboard(f"{tmp_path / 'user_hover.py'}:Hover")
    assert by_file.cls.__name__ == "Hover"
    ep = importlib.metadata.EntryPoint("hover", "user_hover:Hover", "nanoswarm.onboard")

    def entry_points(group: str) -> list[importlib.metadata.EntryPoint]:
        return [ep] if group == "nanoswarm.onboard" else []

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    assert find_onboard("hover").cls is by_module.cls


@pytest.mark.parametrize(
    ("body", "spec", "needles"),
    [
        (HOVER, "{path}:Nowhere", ["{path}", "has no name 'Nowhere'"]),
        ("def f(:\n    pass\n", "{path}:Hover", ["SyntaxError", "{path}:1"]),
        ("import math\n\nx = 1 / 0\n", "{path}:Hover", ["ZeroDivisionError", "{path}:3"]),
        ("import no_such_module_here\n", "{path}:Hover", ["no_such_module_here", "{path}:1"]),
        ("HOVER = 3\n", "{path}:HOVER", ["is not a class", "HOVER"]),
        ("class Hover:\n    pass\n", "{path}:Hover", ["has no method tick", "{path}:1"]),
    ],
)
def test_that_an_onboard_that_cannot_load_is_one_line_naming_the_file(
    tmp_path: Path, body: str, spec: str, needles: list[str]
) -> None:
    path = _module(tmp_path, body)
    with pytest.raises(LoadError) as err:
        find_onboard(spec.format(path=path))
    message = str(err.value)
    assert "\n" not in message
    for needle in needles:
        assert needle.format(path=path) in message, message


def test_that_unknown_names_and_modules_are_one_line() -> None:
    with pytest.raises(LoadError, match=r"not a registered name \(frontier, paper, random_walk"):
        find_onboard("nonesuch")
    with pytest.raises(LoadError, match="no module named 'no_such_pkg'"):
        find_onboard("no_such_pkg.explore:Mine")
    with pytest.raises(LoadError, match="no such file"):
        find_onboard("/nowhere/mine.py:Mine")


def test_that_a_constructor_that_raises_is_named_before_flight(tmp_path: Path) -> None:
    body = """\
    class Mine:
        def __init__(self, uav, seed, config):
            self.map = [0] * config.map_sides

        def tick(self, frame):
            return None
    """
    path = _module(tmp_path, body)
    with pytest.raises(LoadError) as err:
        preflight(OnboardChoice(f"{path}:Mine"), OnboardConfig())
    message = str(err.value)
    assert "AttributeError" in message and f"{path}:3" in message and "\n" not in message


def test_that_an_explorer_needs_its_step_and_the_paper_onboard(tmp_path: Path) -> None:
    body = """\
    class NoStep:
        def stamp(self, t_s, poses, grid):
            pass

        def state_bytes(self):
            return 0
    """
    path = _module(tmp_path, body)
    with pytest.raises(LoadError, match=r"has no method step .*ExplorationStep"):
        find_explorer(f"{path}:NoStep")
    with pytest.raises(LoadError, match="replaces the exploration step of the paper onboard"):
        resolve(OnboardChoice("random_walk", "paper"))


# -- the platform's rules on answers ---------------------------------------------------------


@pytest.mark.parametrize(
    ("answer", "needle"),
    [
        ("Setpoint(frame.tick, self.uav, math.nan, 0.0, 0.0), None", "vx = nan"),
        ("Setpoint(frame.tick, self.uav, 0.0, 0.0, math.inf), None", "yaw_rate = inf"),
        ("Setpoint(frame.tick + 1, self.uav, 0.0, 0.0, 0.0), None", "answers the frame of tick"),
        ("Setpoint(frame.tick, self.uav + 1, 0.0, 0.0, 0.0), None", "UAV 1 answers"),
        ("None", "tick returned NoneType, not (Setpoint"),
        ("(0.1, 0.0, 0.0), None", "returned tuple where a Setpoint is due"),
        (
            "Setpoint(frame.tick, self.uav, 0.0, 0.0, 0.0, (b'x' * 2000,)), None",
            "at most 64 of 1024 go on the wire",
        ),
        ("Setpoint(frame.tick, self.uav, 0.0, 0.0, 0.0, ('hello',)), None", "not bytes"),
        (
            "Setpoint(frame.tick, self.uav, 0.0, 0.0, 0.0), Telemetry(frame.tick, 5, (0, 0, 0))",
            "telemetry of tick 0, UAV 5",
        ),
        (
            "Setpoint(frame.tick, self.uav, 0.0, 0.0, 0.0), "
            "Telemetry(frame.tick, self.uav, (math.nan, 0, 0))",
            "is not three finite numbers",
        ),
    ],
)
def test_that_an_answer_breaking_the_rules_is_an_error_naming_the_tick(
    tmp_path: Path, answer: str, needle: str
) -> None:
    host = _answering(tmp_path, answer)
    with pytest.raises(OnboardError) as err:
        host.tick(_frame())
    message = str(err.value)
    assert needle in message and f"{tmp_path / 'bad.py'}:6" in message, message
    assert host.error == message


def test_that_an_exception_in_tick_names_its_last_line_and_the_user_s_line(
    tmp_path: Path,
) -> None:
    body = """\
    import numpy as np
    from protocol.messages import Setpoint

    class Mine:
        def __init__(self, uav, seed, config):
            self.uav = uav

        def tick(self, frame):
            return self.helper(frame)

        def helper(self, frame):
            return np.linalg.inv(np.zeros((2, 2)))
    """
    path = _module(tmp_path, body)
    host = _host(path, "Mine")
    with pytest.raises(OnboardError) as err:
        host.tick(_frame())
    message = str(err.value)
    assert "raised numpy.linalg.LinAlgError: Singular matrix in tick" in message, message
    assert f"({path}:12)" in message  # the user's line, not numpy's


def test_that_numbers_are_taken_as_floats_and_an_oversize_packet_is_said_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    host = _answering(tmp_path, "Setpoint(frame.tick, self.uav, 1, 0.5, 0, [b'x' * 80]), None")
    for tick in range(3):
        sp = host.decide(_frame(tick))
        assert (sp.vx, sp.vy, sp.yaw_rate, sp.radio) == (1.0, 0.5, 0.0, (b"x" * 80,))
        assert type(sp.vx) is float
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "80-byte radio packet" in err[0] and "bad.py:6" in err[0]


def test_that_the_radio_medium_drops_packets_over_60_bytes_and_counts_them(
    tmp_path: Path,
) -> None:
    body = """\
    from protocol.messages import Setpoint

    class Loud:
        def __init__(self, uav, seed, config):
            self.uav = uav

        def tick(self, frame):
            size = 61 if frame.tick % 2 else 60  # one over the MTU, one at it
            return Setpoint(frame.tick, self.uav, 0.0, 0.0, 0.0, (bytes(size),)), None
    """
    path = _module(tmp_path, body)
    run = fly_local(load_world("two_rooms"), 2, 0, 2.0, onboard=OnboardChoice(f"{path}:Loud"))
    radio = run.summary["radio"]
    assert radio["packets_sent"] == 2 * 20  # the last tick's truth precedes its setpoints
    assert radio["oversize_dropped"] == 2 * 10  # the odd ticks' 61-byte packets
    assert run.summary["per_agent"][0]["radio_bytes_sent"] == 11 * 60 + 10 * 61


def test_that_an_onboard_without_telemetry_has_the_flow_deck_s_pose_reported(
    tmp_path: Path,
) -> None:
    host = _host(_module(tmp_path, HOVER), "Hover")
    tels = [host.tick(_frame(tick))[1] for tick in range(4)]
    assert tels[1] is None and tels[3] is None
    assert isinstance(tels[0], Telemetry) and tels[0].pose == (0.1, 0.2, 0.3)
    assert tels[2] is not None and tels[2].tick == 2 and tels[2].error is None


# -- flying in process -------------------------------------------------------------------


def test_that_an_onboard_failing_in_flight_is_dead_and_the_others_go_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    body = """\
    from agent.onboard import Onboard

    class Fragile(Onboard):
        def tick(self, frame):
            if self.uav == 1 and frame.tick == 30:
                raise RuntimeError("boom")
            return super().tick(frame)
    """
    path = _module(tmp_path, body)
    run = fly_local(load_world("two_rooms"), 3, 0, 8.0, onboard=OnboardChoice(f"{path}:Fragile"))
    s = run.summary
    dead = s["per_agent"][1]
    assert not dead["alive_at_end"]
    assert "raised RuntimeError: boom in tick" in dead["error"] and f"{path}:6" in dead["error"]
    for a in (s["per_agent"][0], s["per_agent"][2]):
        assert a["alive_at_end"] and a["error"] is None
        assert a["pose_samples"] == 41  # every even tick of the 8 s
    assert dead["pose_samples"] == 18  # ticks 0, 2, …, 28 and its map ticks 9, 19, 29
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("agent 1 failed: onboard ")


def test_that_an_explorer_replaces_only_the_exploration_step(tmp_path: Path) -> None:
    body = """\
    from agent.interface import ExplorerBase

    class Forward(ExplorerBase):
        steps = 0

        def step(self, t_s, pose, beams_m, grid, others_xy, right_of_way_xy=None):
            Forward.steps += 1
            return (0.1 if beams_m[0] > 0.6 else 0.0), 0.0, 0.3
    """
    path = _module(tmp_path, body)
    choice = OnboardChoice("paper", f"{path}:Forward")
    run = fly_local(load_world("two_rooms"), 2, 0, 40.0, onboard=choice)
    s = run.summary
    assert s["onboard"] == "paper" and s["explorer"] == f"{path}:Forward"
    explorer = run.agents[0].explorer
    assert type(explorer).__name__ == "Forward" and type(explorer).steps > 100
    assert s["icp"]["pairs"], "the ICP alignment runs as before"
    for a in s["per_agent"]:
        assert a["ate_rmse_m"] is not None and a["ate_rmse_m"] < 0.1  # tinySLAM localises
        assert a["distance_m"] > 1.0


@pytest.mark.parametrize(("name", "least_coverage"), [("frontier", 0.4), ("random_walk", 0.15)])
def test_that_the_baselines_fly_the_paper_s_rooms(name: str, least_coverage: float) -> None:
    run = fly_local(load_world("two_rooms"), 3, 0, 60.0, onboard=OnboardChoice(name))
    s = run.summary
    assert s["onboard"] == name
    assert s["coverage"]["final"] > least_coverage
    for a in s["per_agent"]:
        assert a["alive_at_end"] and a["error"] is None and a["distance_m"] > 3.0
        assert a["ate_rmse_m"] is not None
    if name == "frontier":
        assert all(a["ate_rmse_m"] < 0.1 for a in s["per_agent"])  # its own tinySLAM
        assert all(a["radio_packets_received"] > 0 for a in s["per_agent"])
        assert s["radio"]["oversize_dropped"] == 0
    else:
        assert s["radio"]["packets_sent"] == 0


def test_that_the_example_is_short_and_flies(tmp_path: Path) -> None:
    example = REPO / "examples" / "wall_follower.py"
    assert len(example.read_text().splitlines()) <= 150
    run = fly_local(
        load_world("two_rooms"), 2, 0, 30.0, onboard=OnboardChoice(f"{example}:WallFollower")
    )
    s = run.summary
    assert s["safety"]["wall_contacts"] == 0
    assert all(a["distance_m"] > 2.0 for a in s["per_agent"])
    assert set(run.agents[0].heard) == {1} and set(run.agents[1].heard) == {0}  # by radio
    assert s["radio"]["packets_delivered"] > 0
    assert math.isfinite(s["per_agent"][0]["ate_rmse_m"])

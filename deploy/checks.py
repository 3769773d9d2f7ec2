"""The options that ``nanoswarm run`` and every role command share, checked before any
process starts: one line naming the option and the problem (`OptionError`, exit status 2).

`check_role` looks at a role command's shared options (``--seed``, ``--id``, ``--ids``,
``--agents``, ``--map-size``, ``--run``, the locators) before its own parser and its Zenoh
session see them; `run_role` runs the role and turns a link that cannot be opened (a port
in use, no router answering: `protocol.zconfig.LinkError`) into one line too.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from protocol.messages import MAX_MAP_SIDE, MAX_UAVS

#: seeds are 32-bit: every random generator of a run takes one (numpy, the C kernels)
MAX_SEED = 2**32 - 1
#: the smallest SLAM map that flies [cells]: 2 m, the camera footprint and its margins
#: around the start (a 3-cell map has no room for a single scan)
MIN_MAP_SIDE = 20
#: a run's name is one segment of the key space (`protocol.keys`)
RUN_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
_LOCATOR = re.compile(
    r"(?P<proto>tcp|tls|udp)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})"
    r"(?:[?#].*)?"
)


class OptionError(ValueError):
    """A command-line value that cannot be used; the message names the option."""


def integer(name: str, text: str, lo: int, hi: int) -> int:
    """``text`` as an integer in ``[lo, hi]``."""
    try:
        v = int(text)
    except ValueError:
        raise OptionError(f"{name} {text!r}: not an integer") from None
    if not lo <= v <= hi:
        raise OptionError(f"{name} {text}: must be in {lo}..{hi}")
    return v


def seconds(name: str, text: str) -> float:
    """A positive, finite time [s]."""
    try:
        v = float(text)
    except ValueError:
        raise OptionError(f"{name} {text!r}: not a number") from None
    if not 0.0 < v < 1e9:  # also refuses nan
        raise OptionError(f"{name} {text}: must be a positive number of seconds")
    return v


def seed(text: str, name: str = "--seed") -> int:
    return integer(name, text, 0, MAX_SEED)


def agents(text: str) -> int:
    return integer("--agents", text, 1, MAX_UAVS)


def agent_id(text: str, name: str = "--id") -> int:
    return integer(name, text, 0, MAX_UAVS - 1)


def map_side(text: str) -> int:
    """A SLAM map side [cells]: room for a scan, and no larger than a telemetry map."""
    try:
        v = int(text)
    except ValueError:
        raise OptionError(f"--map-size {text!r}: not an integer") from None
    if v < MIN_MAP_SIDE:
        raise OptionError(
            f"--map-size {v}: at least {MIN_MAP_SIDE} cells (2 m: the camera footprint)"
        )
    if v > MAX_MAP_SIDE:
        raise OptionError(f"--map-size {v}: at most {MAX_MAP_SIDE} cells (a telemetry map)")
    return v


def run_name(text: str) -> str:
    if not RUN_NAME.fullmatch(text):
        raise OptionError(f"--run {text!r}: 1-64 letters, digits, '-' or '_'")
    return text


def locator(name: str, text: str, listen: bool = False) -> str:
    """A Zenoh locator ``PROTO/HOST:PORT`` (port 0, any free one, only to listen on)."""
    m = _LOCATOR.fullmatch(text)
    if m is None:
        raise OptionError(f"{name} {text!r}: not a locator (tcp/HOST:PORT or tls/HOST:PORT)")
    port = int(m.group("port"))
    if not (0 if listen else 1) <= port <= 65535:
        raise OptionError(f"{name} {text}: port {port} out of range")
    return text


def input_file_problem(path: Path) -> str | None:
    """Why ``path`` cannot be read as an input file: 'no such file', 'a directory' or 'not a
    regular file' (a device, a pipe); ``None`` when it is one."""
    if path.is_file():
        return None
    if path.is_dir():
        return "a directory"
    return "not a regular file" if path.exists() else "no such file"


def out_folder(name: str, path: Path) -> None:
    """An output folder: absent (to be made under a writable folder) or a writable folder."""
    import os

    if path.exists() and not path.is_dir():
        raise OptionError(f"{name} {path}: not a folder")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise OptionError(f"{name} {path}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OptionError(f"{name} {path}: {probe} is not writable")


def starts_apart(source: str, starts: object, n_agents: int) -> None:
    """Refuse a world whose first ``n_agents`` starts put two UAVs in contact (closer than
    the simulation's `world.motion.MotionParams.uav_contact_m`): they would fly from a
    collision. Raises `world.worldfile.WorldError` naming the world and the starts."""
    import numpy as np

    from world.motion import MotionParams
    from world.worldfile import WorldError

    xy = np.asarray(starts, dtype=np.float64).reshape(-1, 3)[:n_agents, :2]
    contact = MotionParams().uav_contact_m
    for i in range(len(xy)):
        d = np.hypot(*(xy[i + 1 :] - xy[i]).T)
        close = np.nonzero(d < contact)[0]
        if close.size:
            j = i + 1 + int(close[0])
            raise WorldError(
                f"{source}: starts[{i}] and starts[{j}] are {float(d[close[0]]):.2f} m apart: "
                f"UAVs start at least {contact:g} m apart"
            )


def disk_room(out: Path, n_agents: int, duration_s: float, budget_mb: float) -> None:
    """Refuse a run whose files would not fit the free disk under ``out``."""
    from deploy.recording_budget import estimate_bytes, free_bytes

    need = estimate_bytes(n_agents, duration_s, budget_mb)
    free = free_bytes(out)
    if need > free:
        raise OptionError(
            f"--duration {duration_s:g}: the run's files need about {need / 2**20:.0f} MB, "
            f"{out} has {free / 2**20:.0f} MB free (a smaller --recording-budget needs less)"
        )


_Check = Callable[[str], object]
#: the shared options each role takes, with their checks
_ROLE_OPTIONS: dict[str, dict[str, _Check]] = {
    "router": {
        "--listen": lambda t: locator("--listen", t, listen=True),
        "--agents": agents,
        "--max-seconds": lambda t: seconds("--max-seconds", t),
    },
    "world": {"--agents": agents, "--seed": seed, "--world": lambda t: t},
    "agent": {"--id": agent_id, "--seed": seed, "--map-size": map_side},
    "monitor": {
        "--agents": agents,
        "--seed": seed,
        "--out": lambda t: out_folder("--out", Path(t)),
    },
    "bridge": {"--seed": seed},
}
_CLIENT_OPTIONS: dict[str, _Check] = {
    "--connect": lambda t: locator("--connect", t),
    "--peer-listen": lambda t: locator("--peer-listen", t, listen=True),
    "--run": run_name,
}


class _Lenient(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise OptionError(message)


def check_role(role: str, argv: list[str]) -> None:
    """Check ``role``'s shared options in ``argv``; raise `OptionError` for a bad one. What
    this cannot parse is left to the role's own parser."""
    checks = dict(_ROLE_OPTIONS.get(role, {}))
    if role != "router":
        checks.update(_CLIENT_OPTIONS)
    p = _Lenient(add_help=False, allow_abbrev=False)
    for opt in checks:
        p.add_argument(opt, default=None)
    if role == "bridge":
        p.add_argument("--ids", nargs="+", default=None)
    try:
        args, _ = p.parse_known_args(argv)
    except OptionError:
        return  # the role's parser says what is wrong
    for opt, check in checks.items():
        value = getattr(args, opt[2:].replace("-", "_"))
        if value is not None:
            check(value)
    for i in getattr(args, "ids", None) or []:
        agent_id(i, "--ids")
    if role == "world":
        _world_starts(args.world or "two_rooms", int(args.agents or 3))


def _world_starts(spec: str, n_agents: int) -> None:
    """The world role's starts apart (`starts_apart`); a world that does not load is left
    to the role, which names what is wrong with it."""
    from world.worldfile import WorldError, load_world

    try:
        world = load_world(spec)
    except WorldError:
        return
    try:
        starts_apart(spec, world.starts, n_agents)
    except WorldError as exc:
        raise OptionError(str(exc)) from None


def run_role(role: str, main: Callable[[list[str]], int], argv: list[str]) -> int:
    """Run a role command: bad shared options, or a link it cannot open, are one line and
    exit status 2; Ctrl-C before its loop is status 130 without a traceback."""
    from protocol.zconfig import LinkError

    try:
        check_role(role, argv)
        return main(argv)
    except (OptionError, LinkError) as exc:
        sys.stderr.write(f"nanoswarm {role}: {exc}\n")
        return 2
    except KeyboardInterrupt:
        return 130

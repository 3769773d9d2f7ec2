"""The ``nanoswarm`` command line.

Subcommands: ``run`` (a whole mission), ``view`` (a run's recording), ``worlds`` (the
built-in worlds, or a generated floor plan), ``slam-log`` (tinySLAM on a recorded laser log),
``certs`` (certificates for a swarm across machines), ``crazyflies`` (simulated Crazyflies
for cflib scripts, :mod:`deploy.crazyflies`), and one per process role (``router``,
``world``, ``agent``, ``monitor``, ``bridge``) so that a run can be spread over several
machines.
Bad input exits with status 2 and a one-line message naming the input.
"""

from __future__ import annotations

import signal
import sys


def _interrupted(signum: int, frame: object) -> None:
    raise SystemExit(130)


if __name__ == "__main__" or sys.argv[0].endswith("nanoswarm"):
    # Ctrl-C while the command's modules still load: exit 130 without a traceback (a run
    # puts its own handler in place before it starts any process)
    signal.signal(signal.SIGINT, _interrupted)

import argparse  # noqa: E402
import math  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, TextIO, cast  # noqa: E402

from deploy.specs import RunOptions  # noqa: E402
from protocol.lifecycle import OneLineParser  # noqa: E402


class BadInputError(ValueError):
    """A command-line value that cannot be used."""


def _map_size(text: str) -> int:
    from deploy.checks import OptionError, map_side

    try:
        return map_side(text)
    except OptionError as exc:
        raise BadInputError(str(exc)) from None


def _number(
    name: str, text: str, lo: float, hi: float, lo_open: bool = False, hi_open: bool = True
) -> float:
    try:
        v = float(text)
    except ValueError:
        raise BadInputError(f"{name} {text!r}: not a number") from None
    if not math.isfinite(v) or v < lo or (lo_open and v == lo) or v > hi or (hi_open and v == hi):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise BadInputError(f"{name} {text}: must be in {lb}{lo:g}, {hi:g}{rb}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="nanoswarm", description="a swarm of nano-UAVs: tinySLAM, ICP, coverage")
    p.add_argument("--version", action=_VersionAction, help="show the version and exit")
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    _add_run_parser(sub)
    wl = sub.add_parser("worlds", help="list the built-in worlds, or generate a floor plan")
    wl.add_argument(
        "--generate", choices=["office", "house"], default=None, help="write a plan of this kind"
    )
    wl.add_argument("--seed", type=lambda t: _nonnegative_int("--seed", t), default=0)
    wl.add_argument(
        "--area", default=None, help="floor area [m²] (default: 90 for offices, 110 for houses)"
    )
    wl.add_argument("--size", type=_plan_size, default=None, help="WIDTHxHEIGHT [m], e.g. 12x7")
    wl.add_argument("--out", default=None, help="the world file to write (with --generate)")

    v = sub.add_parser("view", help="open a run's recording: native viewer, or web on 127.0.0.1")
    v.add_argument("target", metavar="RUN_DIR|FILE.rrd")
    v.add_argument("--web", action="store_true", help="the web viewer even with a display")

    s = sub.add_parser("slam-log", help="tinySLAM on a recorded laser log (.dat)")
    s.add_argument("file")
    s.add_argument("--out", required=True)

    for role in ("router", "world", "agent", "monitor", "bridge"):
        sub.add_parser(role, help=f"run the {role} process alone", add_help=False)
    sub.add_parser("certs", help="certificates for a swarm across machines", add_help=False)
    sub.add_parser(
        "crazyflies", help="simulated Crazyflies on udp://127.0.0.1 for cflib", add_help=False
    )
    return p


def _add_run_parser(sub: Any) -> None:
    """``nanoswarm run``'s options, each default from `RunOptions`."""
    d = RunOptions
    r = sub.add_parser("run", help="fly a mission: router, world, agents, monitor")
    r.add_argument("--world", default=d.world, help="built-in world name or world file (.json)")
    r.add_argument("--agents", default=str(d.agents), help=f"number of UAVs (default {d.agents})")
    r.add_argument("--seed", default=str(d.seed), help=f"random seed (default {d.seed})")
    r.add_argument(
        "--duration", default=f"{d.duration:g}", help=f"simulated seconds (default {d.duration:g})"
    )
    r.add_argument(
        "--speed",
        default=f"{d.speed:g}",
        help="0 = lockstep, as fast as possible; X = X times real time",
    )
    r.add_argument("--out", default=None, help="output folder (default runs/<timestamp>)")
    r.add_argument(
        "--overwrite", action="store_true", help="replace an earlier run's results in --out"
    )
    r.add_argument(
        "--recording-budget",
        default=f"{d.recording_budget_mb:g}",
        help="the recording's size budget [MB], at least 1: it is thinned to stay within "
        f"(default {d.recording_budget_mb:g})",
    )
    r.add_argument(
        "--loss", default=f"{d.loss:g}", help="radio packet loss probability, 0 <= P < 1"
    )
    r.add_argument(
        "--flow-drift",
        default=f"{d.flow_drift:g}",
        help="the simulated flow deck's errors times this, 0 <= F <= 10 "
        f"(default {d.flow_drift:g})",
    )
    r.add_argument("--faults", default=None, help="fault schedule (JSON)")
    r.add_argument("--viewer", action="store_true", help="open a live Rerun viewer")
    r.add_argument(
        "--quiet", action="store_true", help="no progress output (the results table stays)"
    )
    r.add_argument("--no-table", action="store_true", help="no results table at the end")
    r.add_argument(
        "--crtp",
        action="store_true",
        help="fly every agent through the cflib bridge and a simulated Crazyflie (real time)",
    )
    r.add_argument(
        "--map-size",
        default=None,
        help="SLAM map side in 10 cm cells (default: 100, or what the world needs)",
    )

    r.add_argument(
        "--known-starts",
        action="store_true",
        help="tell the agents where each UAV starts (for swarms spread over the plan)",
    )
    r.add_argument(
        "--certs",
        default=None,
        help="use these certificates (nanoswarm certs) instead of a set made for the run",
    )
    r.add_argument(
        "--insecure",
        action="store_true",
        help="plain TCP on loopback: no TLS, no access control",
    )
    r.add_argument(
        "--onboard",
        default=d.onboard,
        help="the agents' software: paper, frontier, random_walk, a registered name, "
        "module:Class or file.py:Class (docs/onboard.md)",
    )
    r.add_argument(
        "--explorer",
        default=None,
        help="replace only the paper onboard's exploration step: module:Class or file.py:Class",
    )


def _version() -> str:
    from importlib import metadata  # 30-40 ms of every command's start: only when asked

    try:
        return metadata.version("nanoswarm")
    except metadata.PackageNotFoundError:
        return "0+unknown"


class _VersionAction(argparse.Action):
    """``--version``, looked up only when given."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        print(f"nanoswarm {_version()}")
        parser.exit()


def main(argv: list[str] | None = None) -> int:
    if signal.getsignal(signal.SIGINT) is _interrupted:  # the modules are in: Ctrl-C as usual
        signal.signal(signal.SIGINT, signal.default_int_handler)
    argv = list(sys.argv[1:] if argv is None else argv)
    roles = {
        "router": "deploy.router",
        "world": "world.process",
        "agent": "agent.process",
        "monitor": "deploy.monitor",
        "bridge": "deploy.bridge",
        "certs": "deploy.certs",
        "crazyflies": "deploy.crazyflies",
    }
    try:
        if argv and argv[0] in roles:
            return _role(argv[0], roles[argv[0]], argv[1:])
        try:
            return _command(build_parser().parse_args(argv))
        except BrokenPipeError:  # the reader went away: `nanoswarm worlds | head -1`
            return _reader_gone()
    except KeyboardInterrupt:  # Ctrl-C before a command's own handler is in place
        return 130


#: the exit status of a command whose output's reader went away: a shell's for a process
#: that SIGPIPE ended (128 + 13)
READER_GONE = 141


def _reader_gone() -> int:
    """Stop writing to the closed pipe quietly (the interpreter's last flush would raise
    again); return `READER_GONE`."""
    from deploy.terminal import QuietWhenGone

    for stream in (sys.stdout, sys.stderr):
        QuietWhenGone(stream).flush()
    return READER_GONE


def _role(role: str, module_name: str, argv: list[str]) -> int:
    import importlib

    from deploy.checks import run_role

    module = importlib.import_module(module_name)
    if role == "certs":
        code: int = module.main(argv)
        return code
    return run_role(role, module.main, argv)


def _command(args: argparse.Namespace) -> int:
    from deploy.checks import OptionError
    from world.worldfile import WorldError  # numpy: not before a Ctrl-C can be caught

    try:
        if args.command == "run":
            return _run(args)
        if args.command == "worlds":
            return _worlds() if args.generate is None else _generate(args)
        if args.command == "view":
            return _view(args)
        if args.command == "slam-log":
            from deploy import slam_log

            code = slam_log.main([args.file, "--out", args.out])
            return code
    except (BadInputError, WorldError, OptionError) as exc:
        sys.stderr.write(f"nanoswarm: {exc}\n")
        return 2
    return 2


def _run(args: argparse.Namespace) -> int:
    import time

    from deploy import checks
    from deploy.launcher import run_mission
    from deploy.terminal import QuietWhenGone

    try:
        agents = checks.agents(args.agents)
        seed = checks.seed(args.seed)
    except checks.OptionError as exc:
        raise BadInputError(str(exc)) from None
    duration = _number("--duration", args.duration, 0.0, 1e6, lo_open=True, hi_open=False)
    speed = _number("--speed", args.speed, 0.0, 1e4, hi_open=False)
    loss = _number("--loss", args.loss, 0.0, 1.0)
    flow_drift = _number("--flow-drift", args.flow_drift, 0.0, 10.0, hi_open=False)
    faults = None
    if args.faults is not None:
        faults = Path(args.faults)  # `read_json` names a file missing or not regular
        from world.faults import FaultError, load_faults

        try:
            load_faults(faults, agents)
        except FaultError as exc:
            raise BadInputError(f"--faults {exc}") from None
    certs = None
    if args.certs is not None:
        if args.insecure:
            raise BadInputError("--certs and --insecure: one or the other")
        from protocol.access import role_names
        from protocol.zconfig import Tls, TlsError

        certs = Path(args.certs)
        try:
            for name in role_names(agents):
                Tls.of(certs, name, ())
        except TlsError as exc:
            raise BadInputError(str(exc).replace("--tls", "--certs", 1)) from None
    out = Path(args.out) if args.out else Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    checks.out_folder("--out", out)
    budget = _number("--recording-budget", args.recording_budget, 1.0, 1e6)
    checks.disk_room(out, agents, duration, budget)
    opts = RunOptions(
        world=args.world,
        agents=agents,
        seed=seed,
        duration=duration,
        speed=speed,
        out=out,
        loss=loss,
        flow_drift=flow_drift,
        faults=faults,
        viewer=args.viewer,
        quiet=args.quiet,
        crtp=args.crtp,
        map_size=_map_size(args.map_size) if args.map_size else None,
        known_starts=args.known_starts,
        tls=not args.insecure,
        certs=certs,
        onboard=_user_file(args.onboard),
        explorer=_user_file(args.explorer) if args.explorer is not None else None,
        overwrite=args.overwrite,
        recording_budget_mb=budget,
    )
    from agent.loader import LoadError

    try:
        # a reader gone mid-run: the run goes on (the stream writes, flushes and knows a TTY)
        stream = cast(TextIO, QuietWhenGone(sys.stderr))
        return run_mission(opts, stream, lambda: _results(out, not args.no_table, stream))
    except LoadError as exc:
        raise BadInputError(str(exc)) from None


def _results(out: Path, table: bool, stream: TextIO | None = None) -> None:
    """The end of a run at the terminal (``stream``, default stderr): the results table, the
    timing's warnings, the files."""
    stream = sys.stderr if stream is None else stream
    summary = out / "summary.json"
    if summary.exists():
        import json

        from deploy.terminal import summary_table, timing_warnings

        s = json.loads(summary.read_text())
        if table:
            stream.write(summary_table(s, color=stream.isatty()) + "\n")
        for line in timing_warnings(s):
            stream.write(f"nanoswarm: {line}\n")
    wrote = [
        f
        for f in ("summary.json", "recording.rrd", "report.png", "report.svg")
        if (out / f).is_file()
    ]
    if wrote:
        stream.write(f"nanoswarm: wrote {out}/{', '.join(wrote)}\n")


def _view(args: argparse.Namespace) -> int:
    from deploy.viewer import ViewerError, recording_of, view

    try:
        rrd = recording_of(Path(args.target))
    except ViewerError as exc:
        raise BadInputError(str(exc)) from None
    try:
        return view(rrd, "web" if args.web else "auto")
    except ViewerError as exc:
        sys.stderr.write(f"nanoswarm: {exc}\n")
        return 1


def _user_file(name: str) -> str:
    """``file.py:Class`` with the file's absolute path (the agents may start elsewhere)."""
    module, sep, attr = name.rpartition(":")
    if sep and module.endswith(".py"):
        return f"{Path(module).resolve()}:{attr}"
    return name


def _worlds() -> int:
    from world.worldfile import builtin_names, load_world

    print(f"{'name':<12} {'size (m)':>12} {'free (m²)':>10} {'starts':>7}")
    for name in builtin_names():
        w = load_world(name)
        x0, y0, x1, y1 = w.bounds
        size = f"{x1 - x0:.1f} x {y1 - y0:.1f}"
        print(f"{name:<12} {size:>12} {w.free.area_m2:>10.1f} {len(w.starts):>7}")
    return 0


def _generate(args: argparse.Namespace) -> int:
    import json

    from world.generate import PlanError, generate

    if args.out is None:
        raise BadInputError("--generate needs --out FILE.json")
    area = None if args.area is None else _number("--area", args.area, 20.0, 2000.0, hi_open=False)
    try:
        plan = generate(args.generate, args.seed, size=args.size, area_m2=area)
    except PlanError as exc:
        raise BadInputError(f"--generate {args.generate}: {exc}") from None
    try:
        Path(args.out).write_text(json.dumps(plan, indent=1) + "\n")
    except OSError as exc:
        raise BadInputError(f"--out {args.out}: cannot write ({exc.strerror})") from None
    print(
        f"nanoswarm: wrote {args.out}: {plan['name']}, {len(plan['rooms'])} rooms,"
        f" {len(plan['starts'])} starts"
    )
    return 0


def _nonnegative_int(name: str, text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name} must be an integer, not {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{name} must be 0 or more, not {v}")
    return v


def _plan_size(text: str) -> tuple[float, float]:
    try:
        w, h = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--size must be WIDTHxHEIGHT in metres, not {text!r}"
        ) from None
    if not (math.isfinite(w) and math.isfinite(h)):
        raise argparse.ArgumentTypeError(f"--size must be finite, not {text!r}")
    return w, h


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entry()

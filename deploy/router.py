"""The Zenoh router of a run: every other process is its client.

It listens on ``tcp/127.0.0.1:<port>`` unless told otherwise, prints ``READY router`` once
it accepts connections, and runs until SIGTERM/SIGINT (or its parent dies).
"""

from __future__ import annotations

import sys

from protocol.lifecycle import OneLineParser, announce_ready, die_with_parent, stop_on_signals
from protocol.zconfig import open_router


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="nanoswarm router", description="the run's Zenoh router")
    p.add_argument("--listen", required=True, help="locator, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--max-seconds", type=float, default=24 * 3600.0, help="stop after this long")
    args = p.parse_args(argv)
    die_with_parent()
    stop = stop_on_signals()
    with open_router(args.listen):
        announce_ready("router")
        stop.wait(args.max_seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())

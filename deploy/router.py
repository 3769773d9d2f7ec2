"""The Zenoh router of a run: every other process is its client (or a peer it introduces).

It listens on ``tcp/127.0.0.1:<port>`` unless told otherwise, prints ``READY router`` once
it accepts connections, and runs until SIGTERM/SIGINT (or its parent dies). With ``--tls
DIR`` it accepts only mutual TLS from certificates of the swarm's authority and enforces the
access control of a swarm of ``--agents`` (:mod:`protocol.access`). It refuses to listen
anywhere but on loopback without TLS, unless ``--insecure`` (a closed lab network).
"""

from __future__ import annotations

import sys

from protocol.access import ROUTER
from protocol.lifecycle import OneLineParser, announce_ready, die_with_parent, stop_on_signals
from protocol.messages import MAX_UAVS
from protocol.zconfig import TLS_HELP, is_loopback, open_router, tls_option


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="nanoswarm router", description="the run's Zenoh router")
    p.add_argument("--listen", required=True, help="locator, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--tls", default=None, help=TLS_HELP)
    p.add_argument("--agents", type=int, default=None, help="the swarm's agents (with --tls)")
    p.add_argument(
        "--insecure",
        action="store_true",
        help="listen off loopback without TLS: anyone who reaches the router can fly the swarm",
    )
    p.add_argument("--max-seconds", type=float, default=24 * 3600.0, help="stop after this long")
    args = p.parse_args(argv)
    if args.tls is not None and not (args.agents is not None and 0 < args.agents <= MAX_UAVS):
        p.error(f"--tls needs --agents N (1..{MAX_UAVS}): the access control lists each agent")
    tls = tls_option(p, args.tls, ROUTER, range(args.agents or 0), [args.listen])
    if tls is None and not is_loopback(args.listen):
        if not args.insecure:
            p.error(
                f"--listen {args.listen} is not loopback: give --tls DIR (nanoswarm certs), "
                "or --insecure on a closed network"
            )
        print(
            f"nanoswarm router: warning: {args.listen} without TLS or access control: anyone "
            "who reaches it can fly the swarm",
            file=sys.stderr,
        )
    die_with_parent()
    stop = stop_on_signals()
    with open_router(args.listen, tls):
        announce_ready("router")
        stop.wait(args.max_seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())

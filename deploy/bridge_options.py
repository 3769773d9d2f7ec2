"""The bridge's options (``nanoswarm bridge``'s command line), validated, in SI units."""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass

from deploy.bridge_commander import Limits
from protocol import keys
from protocol.lifecycle import OneLineParser
from protocol.messages import MAX_UAVS
from protocol.zconfig import PEER_LISTEN_HELP, TLS_HELP


@dataclass(frozen=True)
class BridgeOptions:
    """Everything the bridge needs, in SI units (seconds, metres, volts)."""

    uris: tuple[str, ...]
    ids: tuple[int, ...]
    connect: str
    run: str
    height_m: float = 0.4
    height_step_m: float = 0.1
    max_height_m: float = 2.0
    takeoff_s: float = 2.0
    land_s: float = 2.0
    duration_s: float = 0.0  # 0: until interrupted
    max_speed: float = 0.5
    max_yaw_rate_dps: float = 90.0
    geofence_m: float = 0.0  # 0: off
    min_vbat: float = 3.2
    seed: int = 0
    loss: float = 0.0
    wait_agents_s: float = 30.0
    as_world: bool = False
    check_decks: bool = True
    cache_dir: str | None = None

    @property
    def limits(self) -> Limits:
        return Limits(self.max_speed, self.max_yaw_rate_dps)


def build_parser() -> argparse.ArgumentParser:
    d = BridgeOptions
    p = OneLineParser(prog="nanoswarm bridge", description="fly Crazyflies for the agents of a run")
    p.add_argument("--uri", action="append", required=True, help="cflib URI, once per UAV")
    p.add_argument("--connect", required=True, help="router locator, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--peer-listen", default=None, help=PEER_LISTEN_HELP)
    p.add_argument("--tls", default=None, help=TLS_HELP)
    p.add_argument("--run", required=True)
    p.add_argument("--ids", type=int, nargs="+", default=None, help="agent ids (default 0..N-1)")
    p.add_argument("--height", type=float, default=d.height_m, help="height of the first UAV [m]")
    p.add_argument(
        "--height-step", type=float, default=d.height_step_m, help="extra height per UAV [m]"
    )
    p.add_argument(
        "--max-height",
        type=float,
        default=d.max_height_m,
        help="no UAV above this [m]: the steps start again at --height",
    )
    p.add_argument("--takeoff-s", type=float, default=d.takeoff_s)
    p.add_argument("--land-s", type=float, default=d.land_s)
    p.add_argument(
        "--duration", type=float, default=d.duration_s, help="seconds of flight, 0 = until ^C"
    )
    p.add_argument("--max-speed", type=float, default=d.max_speed, help="[m/s]")
    p.add_argument("--max-yaw-rate", type=float, default=d.max_yaw_rate_dps, help="[deg/s]")
    p.add_argument(
        "--geofence", type=float, default=d.geofence_m, help="radius from start [m], 0 = off"
    )
    p.add_argument("--min-vbat", type=float, default=d.min_vbat, help="land below this battery [V]")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--loss", type=float, default=d.loss, help="extra radio loss in the medium")
    p.add_argument(
        "--wait-agents", type=float, default=d.wait_agents_s, help="[s], 0 = do not wait"
    )
    p.add_argument("--as-world", action="store_true", help="also hold the world's token")
    p.add_argument("--no-deck-check", action="store_true")
    p.add_argument("--cache", default=_default_cache(), help="cflib TOC cache folder ('' for none)")
    return p


def options(args: argparse.Namespace) -> BridgeOptions:
    """Validated options; ValueError names the bad input."""
    uris = tuple(args.uri)
    ids = tuple(args.ids) if args.ids is not None else tuple(range(len(uris)))
    if len(ids) != len(uris):
        raise ValueError(f"--ids: {len(ids)} ids for {len(uris)} URIs")
    if len(set(ids)) != len(ids) or not all(0 <= i < MAX_UAVS for i in ids):
        raise ValueError(f"--ids {' '.join(map(str, ids))}: must be distinct, 0..{MAX_UAVS - 1}")
    for u in uris:
        if not u.startswith(("radio://", "udp://", "usb://", "tcp://")):
            raise ValueError(f"--uri {u!r}: not a cflib URI")
    checks = {
        "--height": (args.height, 0.1, 2.0),
        "--height-step": (args.height_step, 0.0, 0.5),
        "--max-height": (args.max_height, 0.1, 3.0),
        "--takeoff-s": (args.takeoff_s, 0.1, 30.0),
        "--land-s": (args.land_s, 0.1, 30.0),
        "--duration": (args.duration, 0.0, 86400.0),
        "--max-speed": (args.max_speed, 0.0, 2.0),
        "--max-yaw-rate": (args.max_yaw_rate, 0.0, 360.0),
        "--geofence": (args.geofence, 0.0, 1000.0),
        "--min-vbat": (args.min_vbat, 0.0, 4.2),
        "--loss": (args.loss, 0.0, 0.999),
        "--wait-agents": (args.wait_agents, 0.0, 3600.0),
    }
    for name, (v, lo, hi) in checks.items():
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{name} {v}: must be in [{lo:g}, {hi:g}]")
    if args.max_height < args.height:
        raise ValueError(f"--max-height {args.max_height}: below --height {args.height}")
    if 0.0 < args.height_step < 0.01:
        raise ValueError(f"--height-step {args.height_step}: 0, or at least 0.01 m")
    keys.run_prefix(args.run)
    return BridgeOptions(
        uris=uris,
        ids=ids,
        connect=args.connect,
        run=args.run,
        height_m=args.height,
        height_step_m=args.height_step,
        max_height_m=args.max_height,
        takeoff_s=args.takeoff_s,
        land_s=args.land_s,
        duration_s=args.duration,
        max_speed=args.max_speed,
        max_yaw_rate_dps=args.max_yaw_rate,
        geofence_m=args.geofence,
        min_vbat=args.min_vbat,
        seed=args.seed,
        loss=args.loss,
        wait_agents_s=args.wait_agents,
        as_world=args.as_world,
        check_decks=not args.no_deck_check,
        cache_dir=args.cache or None,
    )


def _default_cache() -> str:
    """``$XDG_CACHE_HOME/nanoswarm/cflib`` (``~/.cache/...``): TOCs by CRC, for fast connects."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "nanoswarm", "cflib")

"""Who may say what in a run: the roles' certificate names and Zenoh's access control.

Every process holds a certificate whose common name is its role (:func:`role_names`); its
links are mutual TLS, so each end knows the other's role. :func:`policy` is Zenoh's
``access_control`` section, the same on every process of a run that enforces it: anything
not allowed is denied. On the ingress of a link each role may publish only its own keys,
declare subscribers only for what it reads, and hold only its own liveliness token:

* ``world``: publishes truth and every ``uav/<i>/sensor``; subscribes to the setpoints and
  ``monitor/done``; holds ``alive/world/0``;
* ``monitor``: publishes ``monitor/done`` and ``progress``; subscribes to truth and the
  telemetry; holds ``alive/monitor/0``;
* ``agent-<i>``: publishes ``uav/<i>/setpoint`` and ``telemetry/<i>``; subscribes to
  ``uav/<i>/sensor`` and the world's token; holds ``alive/agent/<i>``;
* ``bridge``: publishes its UAVs' sensor frames; subscribes to their setpoints and
  ``monitor/done``; holds ``alive/bridge/0`` and (standing in for the world) ``alive/world/0``;
* ``launcher``: publishes nothing; subscribes to progress, truth, ``monitor/done`` and the
  monitor's token.

The world, the monitor and the bridge also watch every token. What the router forwards it
has checked on the way in, so the other processes take anything from the ``router``. On the
way out a process sends a role samples only on the keys that role may subscribe to: a peer
that has just linked, before its declarations are known, may otherwise be sent a sample it
never could have subscribed to; declarations and tokens go out to every role. The keys hold
a wildcard for the run's id (the certificates are a swarm's, not a run's).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from protocol.keys import ROOT

ROUTER, WORLD, MONITOR, BRIDGE, LAUNCHER = "router", "world", "monitor", "bridge", "launcher"
CA_FILE = "ca.pem"

_ALL = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
]


#: the messages that carry a sample to a subscriber
_DATA = ("put", "delete")


def agent_name(uav: int) -> str:
    return f"agent-{int(uav)}"


def role_names(n_agents: int) -> list[str]:
    """The certificate names of a swarm of ``n_agents``."""
    return [ROUTER, WORLD, MONITOR, BRIDGE, LAUNCHER, *map(agent_name, range(n_agents))]


def cert_file(folder: Path, name: str) -> Path:
    return folder / f"{name}.pem"


def key_file(folder: Path, name: str) -> Path:
    return folder / f"{name}.key"


def _k(*parts: str) -> str:
    return "/".join((ROOT, "*", *parts))


def _grants(uavs: Sequence[int]) -> dict[str, dict[str, list[str]]]:
    """Each role's ingress rights: ``{role: {message kind: key expressions}}``."""
    every_alive = [_k("alive", "**")]
    grants: dict[str, dict[str, list[str]]] = {
        WORLD: {
            "put": [_k("truth"), _k("uav", "*", "sensor")],
            "declare_subscriber": [_k("uav", "*", "setpoint"), _k("monitor", "done")],
            "liveliness_token": [_k("alive", "world", "0")],
            "declare_liveliness_subscriber": every_alive,
        },
        MONITOR: {
            "put": [_k("monitor", "done"), _k("progress")],
            "declare_subscriber": [_k("truth"), _k("telemetry", "*")],
            "liveliness_token": [_k("alive", "monitor", "0")],
            "declare_liveliness_subscriber": every_alive,
        },
        LAUNCHER: {
            "declare_subscriber": [_k("progress"), _k("truth"), _k("monitor", "done")],
            "declare_liveliness_subscriber": [_k("alive", "monitor", "0")],
        },
        BRIDGE: {
            "put": [_k("uav", str(i), "sensor") for i in uavs],
            "declare_subscriber": [
                *(_k("uav", str(i), "setpoint") for i in uavs),
                _k("monitor", "done"),
            ],
            "liveliness_token": [_k("alive", "bridge", "0"), _k("alive", "world", "0")],
            "declare_liveliness_subscriber": every_alive,
        },
    }
    for i in uavs:
        grants[agent_name(i)] = {
            "put": [_k("uav", str(i), "setpoint"), _k("telemetry", str(i))],
            "declare_subscriber": [_k("uav", str(i), "sensor")],
            "liveliness_token": [_k("alive", "agent", str(i))],
            "declare_liveliness_subscriber": [_k("alive", "world", "0")],
        }
    if not uavs:
        del grants[BRIDGE]
    return grants


def policy(uavs: Iterable[int]) -> dict[str, Any]:
    """The ``access_control`` section for a run whose UAVs are ``uavs`` (a process that
    deals with some of them only lists those: the others' agents are then denied)."""
    grants = _grants(sorted(set(uavs)))
    rules: list[dict[str, Any]] = [
        {
            "id": "out",
            "permission": "allow",
            "flows": ["egress"],
            "messages": [m for m in _ALL if m not in _DATA],
            "key_exprs": [f"{ROOT}/**"],
        },
        {
            "id": "out:data",
            "permission": "allow",
            "flows": ["egress"],
            "messages": list(_DATA),
            "key_exprs": [f"{ROOT}/**"],
        },
        {
            "id": "router",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": _ALL,
            "key_exprs": [f"{ROOT}/**"],
        },
    ]
    subjects = [{"id": ROUTER, "cert_common_names": [ROUTER]}]
    policies = [{"rules": ["out", "out:data", "router"], "subjects": [ROUTER]}]
    for role, rights in grants.items():
        # data goes out to a role only on the keys it may subscribe to (a peer that links
        # before its declarations are known is sent nothing else)
        ids = [f"{role}:out"]
        rules.append(
            {
                "id": ids[-1],
                "permission": "allow",
                "flows": ["egress"],
                "messages": list(_DATA),
                "key_exprs": rights.get("declare_subscriber", []),
            }
        )
        for kind, exprs in rights.items():
            ids.append(f"{role}:{kind}")
            rules.append(
                {
                    "id": ids[-1],
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": [kind],
                    "key_exprs": exprs,
                }
            )
        subjects.append({"id": role, "cert_common_names": [role]})
        policies.append({"rules": ["out", *ids], "subjects": [role]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }

"""The live viewer: web mode answers on 127.0.0.1 and on no other address."""

from __future__ import annotations

import os
import socket
import subprocess
import urllib.request
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from deploy.viewer import HOST, open_viewer, port_open


def _other_addresses() -> set[str]:
    """This machine's IPv4/IPv6 addresses other than loopback (and link-local IPv6)."""
    found: set[str] = set()
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None):
            found.add(str(info[4][0]))
    except OSError:
        pass
    try:
        out = subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True, timeout=5)
        for line in out.stdout.splitlines():
            parts = line.split()
            if len(parts) > 3 and parts[2] in ("inet", "inet6"):
                found.add(parts[3].split("/")[0])
    except (OSError, subprocess.SubprocessError):
        pass
    return {a for a in found if not a.startswith(("127.", "fe80")) and a not in ("::1", "::")}


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) with a socket listening on ``port``."""
    addrs = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A = LISTEN
                addrs.append(addr)
    return addrs


def _refused(addr: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in addr else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.settimeout(1.0)
        try:
            s.connect((addr, port))
        except OSError:
            return True
        return False


def test_that_web_viewer_answers_on_loopback_only(tmp_path: Path) -> None:
    with open_viewer("web", log_path=tmp_path / "viewer.log") as viewer:
        grpc_port, web_port = viewer.ports
        with urllib.request.urlopen(f"http://{HOST}:{web_port}/", timeout=5) as page:
            status = page.status
        others = _other_addresses()
        refused = {(a, p): _refused(a, p) for a in others for p in viewer.ports}
        bound = {p: _listening(p) for p in viewer.ports}
        url, grpc_url = viewer.url, viewer.grpc_url
        pid = viewer.process.pid

    assert status == 200
    assert url.startswith(f"http://{HOST}:{web_port}/?url=")
    assert grpc_url == f"rerun+http://{HOST}:{grpc_port}/proxy"
    assert all(refused.values()), refused
    for port, addrs in bound.items():
        assert addrs == ["0100007F"], (port, addrs)  # 127.0.0.1, and nothing on tcp6
    assert viewer.process.poll() is not None
    assert not port_open(grpc_port) and not port_open(web_port)
    with pytest.raises(ProcessLookupError):
        os.killpg(pid, 0)  # the whole process group is gone


def test_that_recorder_streams_to_the_viewer_and_still_writes_the_file(tmp_path: Path) -> None:
    from deploy.recording import Recorder
    from deploy.recording_scene import Scene

    walls = np.array([[0.0, 0.0, 4.0, 0.0], [4.0, 0.0, 4.0, 4.0]])
    starts = np.array([[1.0, 1.0, 0.0]])
    path = tmp_path / "recording.rrd"
    with open_viewer("web") as viewer:
        with Recorder(path, Scene("w", walls, starts, 1), viewer_url=viewer.grpc_url) as rec:
            for k in range(5):
                rec.log_truth(k, 0.1 * k, starts, np.array([True]))
        still_up = viewer.alive()

    assert still_up
    assert path.stat().st_size > 0


def test_that_an_unknown_mode_is_rejected() -> None:
    with pytest.raises(ValueError, match="viewer mode"):
        open_viewer("holographic")


def test_that_losing_the_viewer_keeps_the_file_whole(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from deploy.recording import Recorder, RecorderConfig
    from deploy.recording_scene import Scene

    starts = np.array([[1.0, 1.0, 0.0]])
    path = tmp_path / "recording.rrd"
    viewer = open_viewer("web")
    scene = Scene("w", np.array([[0.0, 0.0, 4.0, 0.0]]), starts, 1)
    config = replace(RecorderConfig(), flush_every=10)
    rec = Recorder(path, scene, config, viewer_url=viewer.grpc_url)
    for k in range(30):
        rec.log_truth(k, 0.1 * k, starts, np.array([True]))
    viewer.close()  # the user closes the viewer mid-run
    for k in range(30, 100):
        rec.log_truth(k, 0.1 * k, starts, np.array([True]))
    rec.close()

    rows = sum(
        c.num_rows
        for c in RrdReader(path).stream().to_chunks()
        if c.entity_path == "/world/uav/0" and not c.is_static
    )
    assert rows == 100

"""What an agent process loads: agents fork from one process that imported their code
(`deploy.forkserver`), so a module first imported while flying costs every agent its own
import time and private pages."""

from __future__ import annotations

import subprocess
import sys

_FLY = """
import sys
import agent.process, agent.onboard
from agent.onboard import Onboard
from protocol.messages import SensorFrame
before = set(sys.modules)
ob = Onboard(0, seed=0)
for tick in range(120):  # 12 s in a 2 m x 2 m box, turning on the spot
    r = (1000 + tick % 7, 1000, 1000 - tick % 5, 1000, 32767, 300)
    frame = SensorFrame(tick=tick, t_s=tick * 0.1, uav=0, ranges_mm=r, est=(0.0, 0.0, 0.05 * tick))
    ob.decide(frame)
    ob.finish(frame)
print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))
print(sorted(m for m in set(sys.modules) - before if m.split('.')[0] in ('numpy', 'scipy')))
"""


def test_that_an_agent_loads_no_scipy_and_no_numpy_module_once_flying() -> None:
    # SciPy's import was 36 MB of an agent's ~65 MB resident memory (issue: <= 60 MB each);
    # numpy.random (SLAM's generator) and numpy.ma (np.unique's first call) were imported
    # by each forked agent on its own
    out = subprocess.run([sys.executable, "-c", _FLY], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    scipy_loaded, imported_flying = out.stdout.strip().splitlines()
    assert scipy_loaded == "[]"
    assert imported_flying == "[]"

"""The on-board kernels cross-compiled for the Crazyflie's STM32F405 (Cortex-M4F).

``make firmware-size`` (and ``make bench``) compiles every kernel family in ``agent/csrc``
(not its Python binding) with ``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfloat-abi=hard
-mfpu=fpv4-sp-d16 -Os`` and reports each object's ``.text``, ``.data`` and ``.bss`` beside
the RAM a Crazyflie 2.1 leaves free to an application and the agent's measured algorithm
state (``state_bytes``: its maps and point sets, which the kernels' caller owns). Where the
cross compiler is absent (Debian: ``apt-get install gcc-arm-none-eabi libnewlib-dev``) it
skips with a note. The kernels compute in double precision, as the numpy reference does;
the M4's FPU is single precision, so a port would choose ``float`` where that is enough.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CSRC = ROOT / "agent" / "csrc"
CC, SIZE = "arm-none-eabi-gcc", "arm-none-eabi-size"
FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-Os"]
FLAGS += ["-std=c99", "-ffreestanding", "-Wall", "-Werror"]
NEWLIB = Path("/usr/include/newlib")  # Debian's libnewlib-dev: <math.h> for the target
#: RAM a Crazyflie 2.1 leaves to an app (its 192 KB minus the firmware's own use) [B]
FREE_RAM_B = 29 * 1024


def kernel_sources() -> list[Path]:
    """Every kernel family's C file (its ``*_module.c`` binding left out)."""
    return sorted(p for p in CSRC.glob("*.c") if not p.name.endswith("_module.c"))


def sizes(sources: list[Path], out_dir: Path) -> dict[str, dict[str, int]]:
    """``{family: {"text": B, "data": B, "bss": B}}`` of each source compiled for the M4
    (read-only data counted in ``text``: it lives in flash)."""
    include = ["-isystem", str(NEWLIB)] if NEWLIB.is_dir() else []
    out: dict[str, dict[str, int]] = {}
    for src in sources:
        obj = out_dir / f"{src.stem}.o"
        subprocess.run([CC, *FLAGS, *include, "-c", str(src), "-o", str(obj)], check=True)
        text = subprocess.run([SIZE, str(obj)], check=True, capture_output=True, text=True)
        t, d, b = (int(v) for v in text.stdout.splitlines()[1].split()[:3])
        out[src.stem] = {"text": t, "data": d, "bss": b}
    return out


def agent_state_bytes() -> int:
    """The largest ``state_bytes`` of the paper mission's agents after 60 s in process."""
    from deploy.local import fly_local
    from world.worldfile import load_world

    run = fly_local(load_world("two_rooms"), 3, 0, 60.0)
    return max(a.state_bytes() for a in run.agents)


def run() -> dict[str, Any]:
    if shutil.which(CC) is None or shutil.which(SIZE) is None:
        return {"skipped": f"{CC} is not installed (apt-get install gcc-arm-none-eabi)"}
    with tempfile.TemporaryDirectory() as tmp:
        per = sizes(kernel_sources(), Path(tmp))
    return {
        "compiler": subprocess.run(
            [CC, "--version"], capture_output=True, text=True
        ).stdout.splitlines()[0],
        "flags": " ".join(FLAGS),
        "kernels": per,
        "text_total_b": sum(v["text"] for v in per.values()),
        "ram_total_b": sum(v["data"] + v["bss"] for v in per.values()),
        "free_ram_b": FREE_RAM_B,
        "agent_state_bytes": agent_state_bytes(),
    }


def main() -> int:
    r = run()
    if "skipped" in r:
        print(f"firmware-size: skipped: {r['skipped']}")
        return 0
    print(f"{r['compiler']}\n{r['flags']}\n")
    print(f"{'kernels':<12} {'.text':>8} {'.data':>8} {'.bss':>8}")
    for name, v in r["kernels"].items():
        print(f"{name:<12} {v['text']:>8} {v['data']:>8} {v['bss']:>8}")
    print(f"{'total':<12} {r['text_total_b']:>8} {r['ram_total_b']:>17}")
    state = r["agent_state_bytes"]
    print(
        f"\nRAM: the kernels' static {r['ram_total_b']} B + the agent's state {state} B"
        f" = {r['ram_total_b'] + state} B of the ~{FREE_RAM_B} B a Crazyflie leaves free"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

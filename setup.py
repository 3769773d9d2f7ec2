"""The compiled on-board kernels; everything else is in pyproject.toml.

Each kernel family is a pair of C99 files in ``agent/csrc``: ``NAME.c`` (the kernels, plain
C over caller-owned buffers, as the Crazyflie's firmware would run them; declared in
``NAME.h``) and ``NAME_module.c`` (its Python binding), built as the module ``agent._NAME``.
"""

from pathlib import Path

from setuptools import Extension, setup

CSRC = Path("agent") / "csrc"
FLAGS = ["-std=c99", "-O3", "-Wall", "-Wextra", "-Werror=vla", "-Werror=implicit"]


def _extensions() -> list[Extension]:
    out = []
    for binding in sorted(CSRC.glob("*_module.c")):
        name = binding.name.removesuffix("_module.c")
        out.append(
            Extension(
                f"agent._{name}",
                sources=[str(binding), str(CSRC / f"{name}.c")],
                depends=[str(CSRC / f"{name}.h")],
                extra_compile_args=FLAGS,
            )
        )
    return out


setup(ext_modules=_extensions())

"""The compiled on-board kernels (agent/csrc, C99); everything else is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "agent._kernels",
            sources=["agent/csrc/module.c", "agent/csrc/grid.c"],
            depends=["agent/csrc/kernels.h"],
            extra_compile_args=["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror=vla"],
        )
    ]
)

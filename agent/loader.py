"""Finding an onboard or an explorer by name, and checking it before any UAV flies.

A name is one of:

- a built-in name (:data:`ONBOARDS`: ``paper``, ``frontier``, ``random_walk``);
- a name an installed package registers in the entry-point group ``nanoswarm.onboard``
  (``nanoswarm.explorer`` for explorers), e.g. in its ``pyproject.toml``::

      [project.entry-points."nanoswarm.onboard"]
      mine = "mypkg.explore:MyOnboard"

- ``module:Class`` (``mypkg.explore:MyOnboard``, the module importable from the current
  folder or the installed packages) or ``path/to/file.py:Class``.

Whatever is wrong is a :class:`LoadError` of one line naming the user's file and line
where there is one: a module that does not import, a name that is not there, a class
without the interface, a constructor that raises.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import inspect
import os
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType, TracebackType
from typing import Any

from agent.interface import OnboardConfig, OnboardSoftware
from protocol.messages import MAX_ERROR_CHARS

#: the built-in onboards: the paper's, and the two baselines built on the interface
ONBOARDS = {
    "paper": "agent.onboard:Onboard",
    "frontier": "agent.baselines.frontier:FrontierOnboard",
    "random_walk": "agent.baselines.random_walk:RandomWalk",
}
EXPLORERS = {"paper": "agent.explorer:Explorer"}
ONBOARD_GROUP = "nanoswarm.onboard"
EXPLORER_GROUP = "nanoswarm.explorer"


class LoadError(ValueError):
    """An onboard or explorer that cannot fly, in one line."""


def where(path: str | None, line: int | None = None) -> str:
    """``path:line`` for a message, relative to the current folder when inside it."""
    if not path:
        return "?"
    try:
        rel = os.path.relpath(path)
        shown = rel if not rel.startswith("..") else path
    except ValueError:
        shown = path
    return f"{shown}:{line}" if line else shown


@functools.lru_cache(maxsize=256)
def source_of(obj: Any) -> tuple[str | None, int | None]:
    """The file and first line of a class or function (None where unknown); remembered, so
    that the agents forked from a process that found their onboard do not read its source
    again (5 ms an agent)."""
    try:
        path = inspect.getsourcefile(obj)
    except TypeError:
        return None, None
    try:
        line = inspect.getsourcelines(obj)[1]
    except (OSError, TypeError):
        line = None
    return path, line


def last_line(exc: BaseException) -> str:
    """The exception as its traceback's last line: ``Type: message``, on one line."""
    if isinstance(exc, SyntaxError):
        return f"{type(exc).__name__}: {exc.msg}"
    text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    return " ".join(text.split())


def blame(tb: TracebackType | None, files: frozenset[str]) -> tuple[str | None, int | None]:
    """The frame of a traceback to name: the deepest in one of ``files`` (the user's), else
    the deepest outside the standard library and the installed packages, else the last."""
    frames = traceback.extract_tb(tb)
    if not frames:
        return None, None
    real = {os.path.realpath(f) for f in files}
    for fr in reversed(frames):
        if os.path.realpath(fr.filename) in real:
            return fr.filename, fr.lineno
    libs = tuple(os.path.realpath(p) for p in {sys.prefix, sys.base_prefix, sys.exec_prefix} if p)
    for fr in reversed(frames):
        path = os.path.realpath(fr.filename)
        if not path.startswith(libs) and not fr.filename.startswith("<"):
            return fr.filename, fr.lineno
    return frames[-1].filename, frames[-1].lineno


def clip(text: str) -> str:
    """``text`` cut to what a telemetry message carries."""
    return text if len(text) <= MAX_ERROR_CHARS else text[: MAX_ERROR_CHARS - 1] + "…"


@dataclass(frozen=True)
class Loaded:
    """A class found by name: what it was called, its spec and the files it came from."""

    name: str  # as given: "paper", "mypkg.explore:MyOnboard", …
    spec: str  # module:Class or file.py:Class
    cls: type
    file: str | None
    line: int | None

    @property
    def files(self) -> frozenset[str]:
        return frozenset({self.file} if self.file else set())

    def at(self) -> str:
        return where(self.file, self.line)


def _registered(name: str, group: str, builtin: dict[str, str]) -> str | None:
    if name in builtin:
        return builtin[name]
    from importlib.metadata import entry_points  # tens of ms: only for a name not built in

    for ep in entry_points(group=group):
        if ep.name == name:
            return str(ep.value)
    return None


def _import(module: str, option: str, name: str) -> ModuleType:
    """Import ``module`` (a dotted name or a .py file); `LoadError` naming where it failed."""
    try:
        if module.endswith(".py"):
            path = Path(module)
            if not path.is_file():
                raise LoadError(f"{option} {name}: no such file {module}")
            spec = importlib.util.spec_from_file_location(f"_nanoswarm_user_{path.stem}", path)
            if spec is None or spec.loader is None:
                raise LoadError(f"{option} {name}: cannot load {module}")
            mod = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = mod
            spec.loader.exec_module(mod)
            return mod
        if os.getcwd() not in sys.path:  # as `python -m` has it: the current folder's modules
            sys.path.append(os.getcwd())
        return importlib.import_module(module)
    except LoadError:
        raise
    except SyntaxError as exc:
        at = where(exc.filename, exc.lineno)
        raise LoadError(
            f"{option} {name}: {module} does not import: {last_line(exc)} ({at})"
        ) from None
    except ModuleNotFoundError as exc:
        if exc.name and (module == exc.name or module.startswith(exc.name + ".")):
            raise LoadError(f"{option} {name}: no module named {exc.name!r}") from None
        at = where(*blame(exc.__traceback__, frozenset()))
        raise LoadError(
            f"{option} {name}: {module} does not import: {last_line(exc)} ({at})"
        ) from None
    except Exception as exc:
        at = where(*blame(exc.__traceback__, frozenset()))
        raise LoadError(
            f"{option} {name}: {module} does not import: {last_line(exc)} ({at})"
        ) from None


def find(name: str, option: str, group: str, builtin: dict[str, str]) -> Loaded:
    """The class ``name`` stands for (see the module docstring); `LoadError` if none."""
    spec = name if ":" in name else _registered(name, group, builtin)
    if spec is None:
        known = ", ".join(sorted(builtin))
        raise LoadError(
            f"{option} {name}: not a registered name ({known}, or in the entry-point group "
            f"{group}) nor module:Class"
        )
    module, _, attr = spec.rpartition(":")
    if not module or not attr:
        raise LoadError(f"{option} {name}: expected module:Class, got {spec!r}")
    mod = _import(module, option, name)
    obj: Any = mod
    for part in attr.split("."):
        if not hasattr(obj, part):
            at = where(getattr(mod, "__file__", None))
            raise LoadError(f"{option} {name}: {at} has no name {attr!r}")
        obj = getattr(obj, part)
    if not isinstance(obj, type):
        file, line = source_of(obj)
        raise LoadError(f"{option} {name}: {attr} is not a class ({where(file, line)})")
    file, line = source_of(obj)
    return Loaded(name, spec, obj, file, line)


def _lacks(cls: type, methods: tuple[str, ...]) -> list[str]:
    return [m for m in methods if not callable(getattr(cls, m, None))]


def _as_loaded(x: str | type, find_it: Callable[[str], Loaded]) -> Loaded:
    if isinstance(x, str):
        return find_it(x)
    name = f"{x.__module__}:{x.__qualname__}"
    return Loaded(name, name, x, *source_of(x))


def checked_onboard(found: Loaded) -> Loaded:
    """``found``, if its class has the interface's ``tick``."""
    if _lacks(found.cls, ("tick",)):
        raise LoadError(
            f"--onboard {found.name}: {found.cls.__name__} has no method tick(frame) -> "
            f"(Setpoint, Telemetry | None) (agent.interface.OnboardSoftware; {found.at()})"
        )
    return found


def checked_explorer(found: Loaded) -> Loaded:
    """``found``, if its class has the exploration step's methods
    (`agent.interface.ExplorationStep`)."""
    missing = _lacks(found.cls, ("step", "stamp", "state_bytes"))
    if missing:
        raise LoadError(
            f"--explorer {found.name}: {found.cls.__name__} has no method "
            f"{', '.join(missing)} (agent.interface.ExplorationStep; subclass "
            f"agent.interface.ExplorerBase for stamp and state_bytes; {found.at()})"
        )
    return found


def find_onboard(name: str) -> Loaded:
    """The onboard class ``name`` stands for, checked."""
    return checked_onboard(find(name, "--onboard", ONBOARD_GROUP, ONBOARDS))


def find_explorer(name: str) -> Loaded:
    """The explorer class ``name`` stands for, checked."""
    return checked_explorer(find(name, "--explorer", EXPLORER_GROUP, EXPLORERS))


@dataclass(frozen=True)
class OnboardChoice:
    """The onboard a run flies (``--onboard``: a name, or the class itself in-process) and,
    for the built-in one, its explorer (``--explorer``)."""

    onboard: str | type = "paper"
    explorer: str | type | None = None


@dataclass(frozen=True)
class Resolved:
    """An `OnboardChoice` found: the classes, and how to build one UAV's onboard."""

    onboard: Loaded
    explorer: Loaded | None

    @property
    def name(self) -> str:
        return self.onboard.name

    @property
    def explorer_name(self) -> str | None:
        return self.explorer.name if self.explorer is not None else None

    @property
    def files(self) -> frozenset[str]:
        return self.onboard.files | (self.explorer.files if self.explorer else frozenset())

    def build(self, uav: int, seed: int, config: OnboardConfig) -> OnboardSoftware:
        """``Class(uav, seed, config)`` (with the explorer in the built-in's config)."""
        if self.explorer is not None:
            from agent.onboard import AgentParams

            config = _with_explorer(AgentParams.told(config), self.explorer.cls)
        built: OnboardSoftware = self.onboard.cls(uav, seed, config)
        return built


def _with_explorer(params: Any, cls: type) -> Any:
    import dataclasses

    return dataclasses.replace(params, explorer=cls)


def resolve(choice: OnboardChoice) -> Resolved:
    """Find the classes of ``choice``; `LoadError` for whatever cannot fly."""
    onboard = checked_onboard(_as_loaded(choice.onboard, find_onboard))
    explorer = None
    if choice.explorer is not None:
        from agent.onboard import Onboard

        explorer = checked_explorer(_as_loaded(choice.explorer, find_explorer))
        if not issubclass(onboard.cls, Onboard):
            raise LoadError(
                f"--explorer {explorer.name}: replaces the exploration step of the paper "
                f"onboard, and --onboard {onboard.name} is not it"
            )
    return Resolved(onboard, explorer)


def preflight(choice: OnboardChoice, config: OnboardConfig, seed: int = 0) -> Resolved:
    """`resolve`, then build agent 0's onboard once: what is wrong shows before flight."""
    resolved = resolve(choice)
    try:
        built = resolved.build(0, seed, config)
    except Exception as exc:
        at = where(*blame(exc.__traceback__, resolved.files))
        raise LoadError(
            clip(
                f"--onboard {resolved.name}: {resolved.onboard.cls.__name__}(uav, seed, "
                f"config) raised {last_line(exc)} ({at})"
            )
        ) from None
    if resolved.explorer is not None:
        step = getattr(built, "explorer", None)
        missing = [a for a in ("target", "coverage") if not hasattr(step, a)]
        if missing:
            raise LoadError(
                f"--explorer {resolved.explorer_name}: {resolved.explorer.cls.__name__} has no "
                f"attribute {', '.join(missing)} (agent.interface.ExplorationStep; "
                f"{resolved.explorer.at()})"
            )
    return resolved

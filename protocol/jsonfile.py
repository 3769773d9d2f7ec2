"""Reading a user's JSON file with bounds: a size cap, a nesting-depth cap, regular files only.

World files and fault schedules come from users; a huge or hostile file must give one line
naming it, not a hang, a traceback or the OOM killer. `read_json` reads at most
``max_bytes`` (one more to know the file is larger), refuses what is not a regular file
(``/dev/zero``, a directory, a pipe), and checks the nesting depth before parsing (Python's
parser recurses: ``[`` × 100,000 would raise ``RecursionError``).
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any

#: the largest JSON file a user may give [bytes]: a floor plan of 10,000 walls is ~0.5 MB
MAX_JSON_BYTES = 8 * 1024 * 1024
#: the deepest nesting of lists and objects a file may have
MAX_JSON_DEPTH = 32


class JsonFileError(ValueError):
    """A file that cannot be read as bounded JSON: the message names it and the problem."""


def nesting_depth(text: str) -> int:
    """The deepest nesting of ``[`` and ``{`` in JSON ``text``, outside strings."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def read_json(
    path: str | Path, max_bytes: int = MAX_JSON_BYTES, max_depth: int = MAX_JSON_DEPTH
) -> Any:
    """The parsed contents of the JSON file ``path``; :class:`JsonFileError` otherwise."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise JsonFileError(f"{p}: cannot read ({exc.strerror or type(exc).__name__})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise JsonFileError(f"{p}: not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise JsonFileError(f"{p}: cannot read ({exc.strerror or type(exc).__name__})") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise JsonFileError(f"{p}: larger than {max_bytes:,} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise JsonFileError(f"{p}: not UTF-8 text") from None
    if nesting_depth(text) > max_depth:
        raise JsonFileError(f"{p}: nested deeper than {max_depth} levels")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise JsonFileError(
            f"{p}: not valid JSON (line {exc.lineno} column {exc.colno}: {exc.msg})"
        ) from None

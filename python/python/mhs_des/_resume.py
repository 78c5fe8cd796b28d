"""Progress logs for `mhs_des.evaluate`, in the format the command line's
long commands use (``docs/robustness.md``): JSON lines, a header naming the
settings, then one ``{"k": key, "v": value}`` line per finished episode. A
resumed call runs only the episodes its log lacks and returns what an
uninterrupted call would; a log written with other settings is refused,
naming the setting."""

from __future__ import annotations

import json
import os
from typing import Any

FORMAT = "mhs-des-progress/1"


def _atomic_write(path: str, text: str) -> None:
    """Writes ``text`` to ``path`` whole or not at all: a temporary file
    beside it, flushed to disk, renamed over it."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _differences(there: dict, here: dict) -> list[str]:
    out = []
    for k in list(there) + [k for k in here if k not in there]:
        a, b = there.get(k), here.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b)
        elif a != b:
            out.append(f"{k} ({json.dumps(a)} there, {json.dumps(b)} here)")
    return out


class ProgressLog:
    """An open progress log: ``done`` maps keys to logged values; `append`
    adds one (written and flushed at once, so a killed process loses only
    the episodes that were running)."""

    def __init__(self, path: str, command: str, settings: dict[str, Any], resume: bool):
        self.path = path
        header = {"format": FORMAT, "command": command, "settings": settings}
        self.done: dict[str, Any] = {}
        if resume and os.path.exists(path):
            with open(path, encoding="utf-8") as f:
                lines = f.read().splitlines()
            try:
                first = json.loads(lines[0])
            except (IndexError, ValueError):
                raise ValueError(f"{path}: no header line, so not a progress log; "
                                 "rerun without resume=True to start over") from None
            diff = _differences(first, header)
            if diff:
                raise ValueError(f"{path} was written by another run: {', '.join(diff)} "
                                 f"differ{'s' if len(diff) == 1 else ''}; rerun without resume=True to start over")
            kept = [lines[0]]
            for line in lines[1:]:
                try:
                    r = json.loads(line)
                except ValueError:
                    break  # a torn last line: the run was killed writing it
                self.done[r["k"]] = r["v"]
                kept.append(line)
            _atomic_write(path, "\n".join(kept) + "\n")
        else:
            _atomic_write(path, json.dumps(header) + "\n")
        self._file = open(path, "a", encoding="utf-8")

    def append(self, key: str, value: Any) -> None:
        self._file.write(json.dumps({"k": key, "v": value}) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()

"""Output folders of runs: refuse folders we would clobber, clear our own finished runs, mark a run finished.

One rule for every command that writes a run folder (`sim --out`, `eval --out`, `calibrate --out`, `sim dataset
--out`, and each run of a `campaign`): a folder holding a *finished run of the same command* (the marker file below)
is cleared and replaced, so re-running a command just works; any other non-empty folder is refused unless forced;
a path that cannot be written gives an `OutDirError` that says what to do.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Mapping

from neo_flight.errors import NeoFlightError

#: Written last, atomically, into a folder whose run finished; its JSON names the command that wrote it.
FINISHED_MARKER = ".neo-flight-finished.json"


class OutDirError(NeoFlightError):
    """An output folder cannot be used (not writable, a file, or holding something we would overwrite)."""


def read_marker(path: Path | str) -> dict[str, Any] | None:
    """The finished-run marker of folder `path`, or None when it has none (or an unreadable one)."""
    try:
        data = json.loads((Path(path) / FINISHED_MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return data if isinstance(data, dict) else None


def is_finished(path: Path | str, command: str | None = None) -> bool:
    """True when `path` holds a finished run (of `command`, when given)."""
    marker = read_marker(path)
    return marker is not None and (command is None or marker.get("command") == command)


def prepare_out_dir(path: Path | str, command: str, force: bool = False) -> Path:
    """Make `path` an empty, writable folder for a run of `command`; see the module docstring for the rule."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OutDirError(f"--out {out}: is an existing file, not a folder; give a folder path")
    if out.is_dir() and any(out.iterdir()):
        if is_finished(out, command) or force:
            _clear(out)
        else:
            raise OutDirError(f"--out {out}: the folder is not empty and holds no finished `{command}` run; "
                              f"give an empty or new folder, or pass --force to replace its contents")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-", delete=True)
        probe.close()
    except OSError as exc:
        raise OutDirError(f"--out {out}: cannot write there ({exc.strerror or exc}); "
                          f"choose a folder you can write to") from exc
    return out


def mark_finished(path: Path | str, command: str, extra: Mapping[str, Any] | None = None) -> None:
    """Write the finished-run marker into `path` atomically (a temporary file renamed into place)."""
    out = Path(path)
    body = {"command": command, "finished_unix_s": time.time(), **dict(extra or {})}
    tmp = out / (FINISHED_MARKER + ".tmp")
    tmp.write_text(json.dumps(body, sort_keys=True), encoding="utf-8")
    os.replace(tmp, out / FINISHED_MARKER)


def _clear(out: Path) -> None:
    for child in out.iterdir():
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child)
        else:
            child.unlink()

"""`--out FILE` for commands that write one file (calibrate): the file counterpart of neo_flight/run_dir.py.

A file of the same kind (recognised by `is_ours`) is replaced, so re-running a command just works; any other
existing file is refused unless forced; a folder, or a path that cannot be written, is an `OutDirError`.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Callable

from neo_flight.run_dir import OutDirError


def prepare_out_file(path: Path | str, is_ours: Callable[[Path], bool], what: str, force: bool = False) -> Path:
    """Check that `path` can be written as `what`; creates missing parent folders."""
    out = Path(path)
    if out.is_dir():
        raise OutDirError(f"--out {out}: is a folder; give a file path (e.g. {out / 'calibration.yaml'})")
    if out.exists() and not force and not is_ours(out):
        raise OutDirError(f"--out {out}: the file exists and is not {what}; give another path, or pass --force "
                          f"to overwrite it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tempfile.NamedTemporaryFile(dir=out.parent, prefix=".write-test-", delete=True).close()
    except OSError as exc:
        raise OutDirError(f"--out {out}: cannot write there ({exc.strerror or exc}); choose a path you can "
                          f"write to") from exc
    return out

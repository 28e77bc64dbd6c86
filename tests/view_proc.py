"""A `neo-flight` command in a subprocess whose output is read on a thread (the ground-view tests)."""
from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time


class CliProcess:
    """`python -m neo_flight.cli ARGS` in its own process group; `url()` waits for the printed page URL."""

    def __init__(self, args: list[str], stdin: int | None = subprocess.DEVNULL) -> None:
        cmd = [sys.executable, "-u", "-m", "neo_flight.cli", *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, stdin=stdin,
                                     start_new_session=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.text: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            self.text.append(line)
            self.lines.put(line)

    @property
    def output(self) -> str:
        return "".join(self.text)

    def url(self, what: str = "live", timeout: float = 60.0) -> str:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            try:
                line = self.lines.get(timeout=1.0)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            m = re.search(rf"ground view \({what}\): open (http://\S+)", line)
            if m:
                return m.group(1)
        raise AssertionError("the command never printed the page URL:\n" + self.output)

    def interrupt(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

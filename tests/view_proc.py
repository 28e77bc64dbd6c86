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


def _sigint_default() -> None:
    """In the child before exec: SIGINT at its default, as in a terminal's foreground job. A test run started as
    a background job of a non-interactive shell (`cmd &`) inherits SIGINT ignored, and Python then installs no
    KeyboardInterrupt handler: `interrupt()` would reach a command that cannot hear it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class CliProcess:
    """`python -m neo_flight.cli ARGS` in its own process group; `url()` waits for the printed page URL."""

    def __init__(self, args: list[str], stdin: int | None = subprocess.DEVNULL) -> None:
        # -X faulthandler: `dump_stacks` can make a hung command print every thread's stack into its output
        cmd = [sys.executable, "-u", "-X", "faulthandler", "-m", "neo_flight.cli", *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, stdin=stdin,
                                     start_new_session=True, preexec_fn=_sigint_default)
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

    def wait_or_dump(self, timeout: float) -> int:
        """The exit code within `timeout` s; else every thread's stack (SIGABRT to faulthandler) and an
        AssertionError with the output, so a hang says where it hangs."""
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGABRT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                pass
            time.sleep(0.5)  # let the reader thread take the dump
            raise AssertionError(f"the command did not exit within {timeout:.0f} s:\n" + self.output) from None

    def interrupt(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

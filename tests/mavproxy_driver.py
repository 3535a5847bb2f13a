"""MAVProxy as a real ground station in tests, driven through its stdin
(docs/ground-stations.md)."""

from __future__ import annotations

import os
import pathlib
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Sequence


def mavproxy_path() -> str:
    exe = pathlib.Path(sys.executable).parent / "mavproxy.py"
    if not exe.exists():
        raise RuntimeError(f"MAVProxy is not installed beside {sys.executable}: `make test` "
                           "installs it (pip install --no-deps mavproxy)")
    return str(exe)


class MavProxy:
    """``mavproxy.py --master=udpin:127.0.0.1:PORT`` with its console on a pipe; given several
    ports, one ``--master`` for each, in that order (MAVProxy's links 0, 1, ...).

    MAVProxy records what it receives and sends in :attr:`tlog` (``mav.tlog`` in its state
    directory; the low two bits of each record's time are the link, 3 for what it sent)."""

    def __init__(self, port: int | Sequence[int], workdir: pathlib.Path):
        workdir.mkdir(parents=True, exist_ok=True)
        ports = [port] if isinstance(port, int) else list(port)
        self.tlog = workdir / "mav.tlog"
        self.log = open(workdir / "mavproxy.log", "w")
        env = {**os.environ, "MAVLINK20": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, mavproxy_path(),
             *(f"--master=udpin:127.0.0.1:{p}" for p in ports),
             f"--state-basedir={workdir}", "--nowait"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            bufsize=1, cwd=workdir, env=env)
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.log.write(line)
            self.log.flush()
            self.lines.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pred, timeout: float = 20.0) -> str:
        """The first console line (from now on) with ``pred(line)`` true; AssertionError."""
        if isinstance(pred, str):
            text = pred
            pred = lambda line: text in line  # noqa: E731
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=max(0.01, end - time.monotonic()))
            except queue.Empty:
                break
            self.seen.append(line)
            if pred(line):
                return line
        raise AssertionError("MAVProxy never printed what was expected; last lines:\n"
                             + "\n".join(self.seen[-25:]))

    def drain(self, quiet: float = 0.3) -> list[str]:
        """Every console line printed so far, until ``quiet`` s pass without one, taken into
        :attr:`seen`; :attr:`seen` is returned (what MAVProxy printed since it started, as far
        as this driver has read it)."""
        while True:
            try:
                self.seen.append(self.lines.get(timeout=quiet))
            except queue.Empty:
                return self.seen

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()

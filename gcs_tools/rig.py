"""Start a SITL and an autopilot on free ports, hand over a ground client, tear them down.

In the spirit of ArduPilot's autotest: ``tests/conftest.py`` wraps it in the ``rig`` fixture,
and ``airship fly`` uses it too. Each process writes its output to a log file in the rig's
directory; the fixture keeps the logs of a failed test under ``out/test-logs/``.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from autopilot.flight.vehicle import AUTO
from gcs_tools.ground.client import GroundClient


def free_udp_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    out = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return out


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGTERM (a clean stop), then SIGKILL after ``timeout`` s; the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def free_instance() -> int:
    """An instance number whose Zenoh TCP ports (7447/7448 + 10 N) are free now."""
    for n in range(30 + os.getpid() % 50, 400):
        ok = True
        for port in (7447 + 10 * n, 7448 + 10 * n):
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    ok = False
        if ok:
            return n
    raise RuntimeError("no free instance")


@functools.cache
def _warm_kernels_once() -> None:
    """The compiled kernels in numba's cache before the first pair of processes starts."""
    from gcs_tools.sim import warm_kernels

    warm_kernels()


class SitlRig:
    """One SITL + autopilot pair in lockstep (by default) on free ports.

    ``autopilot_args`` and ``sitl_args`` go to the processes' command lines as they are.
    With ``telemetry`` both publish over Zenoh on the endpoints of :attr:`instance`.
    """

    def __init__(self, workdir: str | os.PathLike, scenario: str = "nominal",
                 disturbance_scale: float = 0.0, controller: str = "do-bsmc2",
                 vehicle: str = "paper-dt", duration: float = 600.0,
                 reference: str = "mission", telemetry: bool = False,
                 autopilot_args=(), sitl_args=()):
        self.dir = Path(workdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.sitl_port, self.hil_port, self.gcs_port, self.listen_port = free_udp_ports(4)
        self.instance = free_instance() if telemetry else 0
        tel = ["--telemetry", "on" if telemetry else "off"]
        ports = ["--instance", str(self.instance)]
        self.autopilot_cmd = [
            sys.executable, "-m", "autopilot", *ports, "--vehicle", vehicle,
            "--controller", controller, "--reference", reference,
            "--sitl-port", str(self.sitl_port), "--hil-port", str(self.hil_port),
            "--gcs-port", str(self.gcs_port), "--gcs-listen-port", str(self.listen_port),
            "--state-dir", str(self.dir / "state"), *tel, *autopilot_args]
        self.sitl_cmd = [
            sys.executable, "-m", "sitl", *ports, "--vehicle", vehicle, "--scenario", scenario,
            "--disturbance-scale", repr(float(disturbance_scale)), "--duration",
            repr(float(duration)), "--sitl-port", str(self.sitl_port), "--autopilot-port",
            str(self.hil_port), "--log", str(self.dir / "sitl.npz"), *tel, *sitl_args]
        self.autopilot = self.sitl = None
        self.ground: GroundClient | None = None
        self._logs = []

    @property
    def logs(self) -> dict[str, Path]:
        return {"autopilot": self.dir / "autopilot.log", "sitl": self.dir / "sitl.log"}

    def _spawn(self, name: str, cmd: list[str]) -> subprocess.Popen:
        log = open(self.dir / f"{name}.log", "ab")
        self._logs.append(log)
        log.write(("$ " + " ".join(cmd) + "\n").encode())
        log.flush()
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)

    def start_autopilot(self) -> None:
        self.autopilot = self._spawn("autopilot", self.autopilot_cmd)

    def start_sitl(self) -> None:
        self.sitl = self._spawn("sitl", self.sitl_cmd)

    def start(self, connect_timeout: float = 30.0) -> GroundClient:
        """Both processes up, the vehicle's heartbeat heard and its position known (the SITL's
        data reached it: it can arm): the ground client."""
        _warm_kernels_once()
        self.start_autopilot()
        self.start_sitl()
        self.ground = GroundClient(port=self.listen_port)
        try:
            self.ground.wait_heartbeat(connect_timeout)
            wait_ready(self.ground, connect_timeout)
        except Exception:
            self.stop()
            raise
        return self.ground

    def stop_process(self, proc, timeout: float = 10.0) -> int | None:
        return None if proc is None else stop_process(proc, timeout)

    def wait_sitl(self, timeout: float) -> int:
        """Until the SITL has flown its duration (it exits by itself)."""
        return self.sitl.wait(timeout)

    def stop(self) -> dict[str, int | None]:
        codes = {"sitl": self.stop_process(self.sitl),
                 "autopilot": self.stop_process(self.autopilot)}
        if self.ground is not None:
            self.ground.close()
        for log in self._logs:
            log.close()
        return codes

    def log_text(self, name: str) -> str:
        try:
            return self.logs[name].read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def mode_then_arm(ground: GroundClient, mode: int = AUTO) -> None:
    """Switch to ``mode`` (AUTO by default), then arm; RuntimeError with the vehicle's words
    when either is refused (arming is not tried after a refused mode)."""
    from airship.io import mavlink as mav
    for what, send in (("mode", lambda: ground.set_mode(mode)), ("arm", ground.arm)):
        if send().result != mav.dialect.MAV_RESULT_ACCEPTED:
            ground.pump(0.2)
            raise RuntimeError(f"{what} refused: {ground.texts[-2:]}")


def last_json(text: str) -> dict:
    """The last JSON line of a process log (the stats both processes print at exit)."""
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                obj = json.loads(line)
            except ValueError:
                continue
            if isinstance(obj, dict):
                return obj
    return {}


def wait_ready(ground: GroundClient, timeout: float = 30.0):
    """Until the vehicle streams its position: sensor data from the SITL has arrived."""
    return ground.wait("GLOBAL_POSITION_INT", None, timeout)


def wait_until(pred, timeout: float, what: str, step: float = 0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(step)
    raise TimeoutError(f"{what} within {timeout:g} s")

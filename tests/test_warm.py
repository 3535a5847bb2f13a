"""The compiled kernels ahead of the processes: ``airship warm``, the cold-cache detector, and
the first start of an autopilot that has to compile (it says so and serves the ground link)."""

from __future__ import annotations

import importlib.util
import os
import re
import socket
import subprocess
import sys
import time

import pytest

from airship.io import hil_wire
from airship.io import mavlink as mav
from airship.physics import vehicle as V
from airship.physics.state import Measurement
from autopilot.__main__ import COMPILE_NOTICE, cache_is_cold, flight_kernels
from gcs_tools.cli import main as cli_main
from gcs_tools.ground.client import GroundClient
from gcs_tools.rig import free_udp_ports, stop_process

WARM_LINE = re.compile(r"warm: (compiled \d+ kernels|kernels loaded from cache) in \d+\.\d s")


def test_warm_fills_the_cache_and_says_what_it_did():
    out = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "warm"], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert WARM_LINE.fullmatch(out.stdout.strip()), out.stdout
    assert not cache_is_cold(flight_kernels())  # an autopilot starting now has nothing to say


def test_warm_takes_no_arguments(capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["warm", "--vehicle", "paper"])
    assert exc.value.code == 2
    assert "unrecognized arguments: --vehicle paper" in capsys.readouterr().err


def test_the_detector_sees_a_kernel_go_from_cold_to_cached(tmp_path):
    source = tmp_path / "warm_probe_kernels.py"
    source.write_text("from numba import njit\n\n\n@njit(cache=True)\n"
                      "def twice(x):\n    return 2.0 * x\n")
    spec = importlib.util.spec_from_file_location("warm_probe_kernels", source)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert cache_is_cold([module.twice])
    assert module.twice(1.5) == 3.0
    assert not cache_is_cold([module.twice])


def test_the_detector_says_nothing_when_it_cannot_tell():
    assert not cache_is_cold([len])  # not a numba kernel: no cache to read


def _wait_text(client: GroundClient, text: str, timeout: float) -> None:
    end = time.monotonic() + timeout
    while text not in client.texts:
        assert time.monotonic() < end, f"no STATUSTEXT {text!r}; heard {client.texts}"
        client.pump(0.1)


def _first_answer(sitl: socket.socket, hil_port: int, timeout: float):
    """Sensor datagrams to the autopilot, as the SITL sends them, until one is answered."""
    link = hil_wire.SensorLink(mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1), V.PAPER_DT)
    sample = Measurement(0.0, (0.0, 0.0, -20000.0), (1.0, 0.0, 0.0, 0.0), (18.0, 0.0, 0.0),
                         (0.0, 0.0, 0.0), 18.0, 0.0, 0.0).values
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        sitl.sendto(link.datagram(sample, 0), ("127.0.0.1", hil_port))
        try:
            act, _, _, _ = link.answers(sitl.recv(65536), 0)
        except TimeoutError:
            continue
        if act is not None:
            return act
    raise AssertionError(f"no HIL_ACTUATOR_CONTROLS within {timeout:g} s")


@pytest.mark.slow
def test_a_first_start_says_it_compiles_and_keeps_the_ground_link(tmp_path):
    """An autopilot with an empty kernel cache: the notice on stderr, the STATUSTEXT for the
    station at the default address and for one that connects while it compiles, the
    HEARTBEAT meanwhile, and the HIL loop answering once the kernels are there."""
    sitl_port, hil_port, gcs_port, listen = free_udp_ports(4)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    at_default = GroundClient(port=listen, bind_port=gcs_port)  # as udpin:14550 listens
    late = GroundClient(port=listen)
    sitl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sitl.bind(("127.0.0.1", sitl_port))
    sitl.settimeout(0.5)
    log = open(tmp_path / "autopilot.log", "w+")
    proc = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--sitl-port", str(sitl_port),
         "--hil-port", str(hil_port), "--gcs-port", str(gcs_port),
         "--gcs-listen-port", str(listen), "--state-dir", str(tmp_path / "state"),
         "--telemetry", "off"], env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        _wait_text(at_default, COMPILE_NOTICE, 120.0)
        assert at_default.heartbeat is not None  # it came first
        late.wait_heartbeat(120.0)
        _wait_text(late, COMPILE_NOTICE, 10.0)
        assert len(_first_answer(sitl, hil_port, 120.0)) == 7
    finally:
        stop_process(proc)
        sitl.close()
        at_default.close()
        late.close()
        log.seek(0)
        output = log.read()
        log.close()
    assert f"autopilot: {COMPILE_NOTICE}" in output, output

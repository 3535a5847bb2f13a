"""The stores' writes, off the control task: one :class:`autopilot.link.store.Writer` thread
per autopilot process writes the parameters, the mission, the flight state and the signing
timestamp. The link answers (PARAM_VALUE, MISSION_ACK) without waiting for the disk, the
latest queued for a file wins, a failed write is said and the flight goes on, and a clean
stop leaves every queued save written.

Real files, the real writer thread; ``store.save`` is wrapped only to see which thread writes
and to hold the writes back (a gate), so that a write on the caller would block the caller.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
from link_serving import polled
from mission_link import A, Link, acked, mission, same, upload
from test_hil_session import SITL_COMP, _cruise, _Sitl, _Texts, looping
from test_input_hygiene import lone_autopilot

from airship.io import hil_wire as W
from airship.io import mavlink as mav
from airship.physics import vehicle as V
from autopilot.flight.vehicle import Vehicle
from autopilot.link import store
from autopilot.link.gcs import GcsLink
from autopilot.link.hil import Autopilot
from autopilot.link.missions import MissionServer
from gcs_tools.ground.client import GroundClient
from gcs_tools.rig import free_udp_ports, stop_process
from params import table

d = mav.dialect
START = table.load_set("do-bsmc2")


class Saves:
    """``store.save`` wrapped: which thread wrote which file, in order; :attr:`gate` (open at
    first) holds every write until it opens."""

    def __init__(self, monkeypatch):
        self.writes: list[tuple[str, str]] = []
        self.gate = threading.Event()
        self.gate.set()
        real = store.save

        def save(path, fmt, data):
            self.writes.append((threading.current_thread().name, Path(path).name))
            if not self.gate.wait(20.0):
                raise OSError("the test's gate never opened")
            real(path, fmt, data)

        monkeypatch.setattr(store, "save", save)

    def threads(self) -> set[str]:
        return {name for name, _ in self.writes}


@pytest.fixture
def saves(monkeypatch):
    s = Saves(monkeypatch)
    yield s
    s.gate.set()  # never leave a writer thread waiting


@pytest.fixture
def writer():
    w = store.Writer()
    yield w
    w.close()


def _param(path: Path, name: str):
    return store.ParamStore(path, START).values()[name]


# -- (a) a PARAM_SET through the ground link -------------------------------------------------

def test_a_param_set_is_answered_at_once_and_written_by_the_writer_thread(tmp_path, saves,
                                                                          writer):
    path = tmp_path / "params.json"
    params = store.ParamStore(path, START, writer)
    v = Vehicle(V.PAPER_DT, params.values())
    callers = []

    def on_change(values):
        callers.append(threading.current_thread().name)
        params.save(values)

    gcs = GcsLink(v, gcs_port=9, on_param_change=on_change, writer=writer)
    g = GroundClient(port=gcs.sock.getsockname()[1], signing_key=None)
    saves.gate.clear()  # the disk "stalls": only a write off the link can let it answer
    try:
        with polled(gcs, 0.002):
            assert g.param_set("VEL_K3", 2.5) == (2.5, "")
            assert v.params["VEL_K3"] == 2.5  # in force at the answer
            assert not path.exists() and not writer.flush(0.1)  # its write held back
            saves.gate.set()
            assert writer.flush()
    finally:
        g.close()
        gcs.close()
    assert callers and "store-writer" not in callers  # the link's thread queued it...
    assert saves.writes == [("store-writer", "params.json")]  # ... the writer wrote it
    assert _param(path, "VEL_K3") == 2.5


# -- (b) a mission upload through the mission link -------------------------------------------

def test_a_mission_upload_is_acked_at_once_and_written_by_the_writer_thread(tmp_path, saves,
                                                                          writer):
    path = tmp_path / "mission.json"
    link = Link(MissionServer(str(path), writer=writer))
    items = mission()
    saves.gate.clear()
    assert acked(upload(link, items), A)  # answered with the write held back
    assert all(same(a, b) for a, b in zip(link.server.items, items, strict=True))
    assert not path.exists() and not writer.flush(0.1)
    link.server.set_current(2)  # a jump: queued too, over the upload not yet written
    saves.gate.set()
    assert writer.flush()
    assert saves.threads() == {"store-writer"}  # not this thread, the link's
    got, current, note = store.load_mission(path)
    assert note == "" and current == 2
    assert all(same(a, b) for a, b in zip(got, items, strict=True))


def test_without_a_writer_the_stores_write_at_once_on_the_caller(tmp_path, saves):
    """Tools and tests that build a store or a mission server alone: written before the call
    returns, and a failed save refuses the upload (the old mission in force)."""
    params = store.ParamStore(tmp_path / "params.json", START)
    params.save({**START, "VEL_K3": 2.5})
    link = Link(MissionServer(str(tmp_path / "mission.json")))
    assert acked(upload(link, mission()), A)
    me = threading.current_thread().name
    assert saves.writes == [(me, "params.json"), (me, "mission.json")]
    (tmp_path / "blocker").write_text("a file where a directory should be")
    bad = Link(MissionServer(str(tmp_path / "blocker" / "mission.json")))
    assert acked(upload(bad, mission()), d.MAV_MISSION_ERROR) and bad.server.items == []


# -- (c) the latest queued wins ---------------------------------------------------------------

def test_the_latest_of_quick_saves_wins_and_each_save_is_a_snapshot(tmp_path, saves, writer):
    ppath, mpath = tmp_path / "params.json", tmp_path / "mission.json"
    params = store.ParamStore(ppath, START, writer)
    server = MissionServer(str(mpath), writer=writer)
    saves.gate.clear()
    params.save({**START, "VEL_K3": 1.0})  # taken by the thread, held at the gate
    deadline = time.monotonic() + 5.0
    while not saves.writes:
        assert time.monotonic() < deadline
        time.sleep(0.005)
    values = {**START}
    for k in range(2, 7):
        values["VEL_K3"] = float(k)
        params.save(values)  # the same dict, changed after each save: each save a copy
    values["VEL_K3"] = 99.0
    items = mission()
    link = Link(server)
    for n in (1, 2, 3, len(items)):
        assert acked(upload(link, items[:n]), A)
    server.set_current(1)
    saves.gate.set()
    assert writer.flush() and writer.take_errors() == []
    # The held write, then one for each file: the saves queued behind it merged into the last.
    assert sorted(saves.writes) == sorted([("store-writer", "params.json")] * 2
                                          + [("store-writer", "mission.json")])
    assert _param(ppath, "VEL_K3") == 6.0
    assert store.load(store.previous(ppath), "params")["VEL_K3"] == 1.0
    got, current, _ = store.load_mission(mpath)
    assert len(got) == len(items) and current == 1


# -- (d) a failed write is said, and the flight goes on ---------------------------------------

def test_a_failed_write_is_said_naming_the_file_and_the_flight_goes_on(tmp_path, writer):
    blocker = tmp_path / "blocker"
    blocker.write_text("a regular file where the state directory should be")
    params = store.ParamStore(blocker / "params.json", START, writer)
    sitl_port, hil_port = free_udp_ports(2)
    texts = _Texts()
    v = Vehicle(V.PAPER_DT, params.values(), arm_at_first_data=True)
    server = MissionServer(None, writer=writer, on_change=v.set_mission,
                           on_current=v.set_current)
    server.store_path = str(blocker / "mission.json")  # as the autopilot loads it
    gcs = GcsLink(v, gcs_port=texts.port, on_param_change=params.save, missions=server,
                  writer=writer)
    ap = Autopilot(v, gcs, hil_port, sitl_port, flight_store=tmp_path / "flight.json",
                   writer=writer)
    sitl = _Sitl(sitl_port, hil_port)
    g = GroundClient(port=gcs.sock.getsockname()[1], signing_key=None)
    with looping(ap, 10.0, closing=(sitl, ap, gcs, g, texts)) as result:
        a = W.SensorLink(mav.Codec(1, SITL_COMP), V.PAPER_DT, session=W.new_session())
        msg = sitl.first_answer(a.datagram(_cruise(0.0), 0), 0)  # the loop is up
        a.answers(sitl.codec_bytes(msg), 0)
        assert sitl.exchange(a, 0.01) is not None and v.armed
        assert g.param_set("VEL_K3", 2.5) == (2.5, "")  # in force, not kept
        assert g.mission_upload(mission()) == A
        for k in range(2, 30):  # the flight goes on meanwhile
            assert sitl.exchange(a, 0.01 * k) is not None
        for what, name in (("Parameters", "params.json"), ("Mission", "mission.json")):
            with pytest.raises(OSError) as why:  # what the disk says of that file
                store.save(blocker / name, "x", {})
            said = f"{what} not saved ({blocker / name}): {why.value}"
            assert texts.wait(said, 5.0), texts.texts
        assert v.params["VEL_K3"] == 2.5 and len(server.items) == len(mission())
        assert sitl.exchange(a, 0.30) is not None and v.armed
        assert writer.flush()
        assert store.load(tmp_path / "flight.json", store.FLIGHT_FORMAT)["armed"]
    assert result and result["armed"]
    assert writer.take_errors() == []  # each failure said once, by the loop


# -- (e) close, and a clean stop of the process -----------------------------------------------

def test_close_writes_everything_queued(tmp_path, saves):
    w = store.Writer()
    saves.gate.clear()
    flight = {"armed": True, "mode": 5, "mission_current": 1, "t": 3.5}
    w.save(tmp_path / "flight.json", store.FLIGHT_FORMAT, flight)
    store.ParamStore(tmp_path / "params.json", START, w).save({**START, "VEL_K3": 3.0})
    MissionServer(str(tmp_path / "mission.json"), writer=w)._save(mission(), 2)
    key = bytes(range(1, 33))
    keeper = store.TimestampKeeper(tmp_path / "signing.json", 60.0, 0.0, w)
    assert keeper.keep(key, 1234, 1.0) == []
    threading.Timer(0.2, saves.gate.set).start()  # the disk comes back while close waits
    assert w.close()
    assert store.load(tmp_path / "flight.json", store.FLIGHT_FORMAT) == flight
    assert _param(tmp_path / "params.json", "VEL_K3") == 3.0
    assert store.load_mission(tmp_path / "mission.json")[1] == 2
    assert store.load_key(tmp_path / "signing.json")[:2] == (key, 1234)
    # After close a save is written at once, on the caller: nothing queued is left behind.
    w.save(tmp_path / "flight.json", store.FLIGHT_FORMAT, {**flight, "t": 4.0})
    assert saves.writes[-1] == (threading.current_thread().name, "flight.json")
    assert store.load(tmp_path / "flight.json", store.FLIGHT_FORMAT)["t"] == 4.0


def test_a_shared_writer_keeps_the_signing_timestamp_and_its_owner_gets_the_failures(tmp_path,
                                                                                     writer):
    key = bytes(range(1, 33))
    keeper = store.TimestampKeeper(tmp_path / "a-file" / "signing.json", 60.0, 0.0, writer)
    (tmp_path / "a-file").write_text("not a folder")
    assert keeper.keep(key, 10, 61.0) == []  # not the keeper's to report
    keeper.close(key, 20)  # the last one queued and flushed, not the shared writer closed
    texts = writer.take_texts()  # one, or two if the first was written before the last came
    assert texts and all(t.startswith(f"Signing timestamp not saved ({tmp_path / 'a-file'}")
                         for t in texts)
    good = store.TimestampKeeper(tmp_path / "signing.json", 60.0, 0.0, writer)
    good.close(key, 30)
    assert store.load_key(tmp_path / "signing.json")[:2] == (key, 30)


def test_a_clean_stop_right_after_the_answers_leaves_the_last_set_and_mission(tmp_path):
    """SIGTERM at once after the last PARAM_VALUE and MISSION_ACK: the process writes what it
    queued before it exits, so that its next start has the last set and the last mission."""
    state = tmp_path / "state"
    proc, listen = lone_autopilot(state)
    g = GroundClient(port=listen, signing_key=None)
    try:
        g.wait_heartbeat(60)
        for value in (1.5, 2.0, 2.5, 3.0):
            assert g.param_set("VEL_K3", value) == (value, "")
        items = mission()
        assert g.mission_upload(items[:1]) == A
        assert g.mission_upload(items) == A
        code = stop_process(proc)
        out, err = proc.communicate()
    finally:
        g.close()
        if proc.poll() is None:
            proc.kill()
    assert code == 0, err
    assert json.loads(out.splitlines()[-1])["sysid"] == 1
    assert "not saved" not in err
    assert _param(state / "params.json", "VEL_K3") == 3.0
    got, current, note = store.load_mission(state / "mission.json")
    assert note == "" and current == 0
    assert all(same(a, b) for a, b in zip(got, items, strict=True)) and len(got) == len(items)

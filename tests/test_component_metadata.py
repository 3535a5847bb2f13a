"""Parameter metadata: generated from the table, announced by COMPONENT_METADATA and served
read-only over MAVFTP; fetched by MAVSDK and by a pymavlink-level FTP client, checked against
the MAVLink schema's rules and by CRC; exported by ``airship param metadata`` in a form
MAVProxy's ``param help`` reads; and a link that NAKs damaged FTP requests and keeps serving.

The schema rules below are those of mavlink/mavlink ``component_metadata/general.schema.json``
and ``parameter.schema.json`` (draft-07), written out here for jsonschema.
"""

from __future__ import annotations

import asyncio
import json
import random
import select
import socket
import struct
import subprocess
import sys
import time

import jsonschema
import pytest
from mavsdk.plugins.component_metadata import MetadataType
from mavsdk_driver import Station, within
from pymavlink.generator import mavcrc, mavparse

from airship.io import mavlink as mav
from airship.physics import vehicle as V
from autopilot.flight.vehicle import Vehicle
from airship.io import mavlink as cm
from autopilot.link.gcs import GcsLink
from autopilot.link.mavftp import DATA_MAX, HEADER, Err, Op
from params import table

D = mav.dialect
TYPES = ["Uint8", "Int8", "Uint16", "Int16", "Uint32", "Int32", "Float"]
PARAMETER_SCHEMA = {
    "type": "object", "required": ["version", "parameters"], "additionalProperties": False,
    "properties": {
        "version": {"type": "integer", "minimum": 3}, "translation": {"type": "object"},
        "parameters": {"type": "array", "items": {
            "type": "object", "required": ["name"], "additionalProperties": False,
            "properties": {
                "name": {"type": "string", "pattern": r"^[\.\-a-zA-Z0-9_\{\}]{1,16}$"},
                "type": {"type": "string", "enum": TYPES},
                **{k: {"type": "string"} for k in ("shortDesc", "longDesc", "units", "group",
                                                   "category")},
                **{k: {"type": "number"} for k in ("default", "min", "max", "increment")},
                "decimalPlaces": {"type": "integer", "minimum": 0},
                **{k: {"type": "boolean"} for k in ("rebootRequired", "volatile", "readOnly")},
                "values": {"type": "array", "items": {"type": "object", "properties": {
                    "value": {"type": "number"}, "description": {"type": "string"}}}},
                "bitmask": {"type": "array", "items": {"type": "object", "properties": {
                    "index": {"type": "integer"}, "description": {"type": "string"}}}}}}}}}
VERSION = {"type": "string", "pattern": r"^\d+\.\d+\.\d+(\.\d+)?$"}
GENERAL_SCHEMA = {
    "type": "object", "required": ["version", "metadataTypes"], "additionalProperties": False,
    "properties": {
        "version": {"type": "integer", "minimum": 1}, "vendorName": {"type": "string"},
        "modelName": {"type": "string"}, "firmwareVersion": VERSION, "hardwareVersion": VERSION,
        "metadataTypes": {"type": "array", "items": {
            "type": "object", "required": ["type", "uri"], "additionalProperties": False,
            "properties": {
                "type": {"type": "integer"}, "fileCrc": {"type": "integer"},
                "fileCrcFallback": {"type": "integer"},
                **{k: {"type": "string"} for k in ("uri", "uriFallback", "translationUri",
                                                   "translationUriFallback")}}}}}}
# COMPONENT_METADATA as common.xml defines it, for pymavlink's own generator.
XML = """<?xml version="1.0"?><mavlink><version>3</version><messages>
<message id="397" name="COMPONENT_METADATA"><description>d</description>
<field type="uint32_t" name="time_boot_ms">a</field><field type="uint32_t" name="file_crc">b
</field><field type="char[100]" name="uri">c</field></message>
<message id="395" name="COMPONENT_INFORMATION"><description>d</description>
<field type="uint32_t" name="time_boot_ms">a</field>
<field type="uint32_t" name="general_metadata_file_crc">b</field>
<field type="char[100]" name="general_metadata_uri">c</field>
<field type="uint32_t" name="peripherals_metadata_file_crc">d</field>
<field type="char[100]" name="peripherals_metadata_uri">e</field></message>
</messages></mavlink>"""


def reference_crc32(data: bytes) -> int:
    """MAVLink's CRC32 bit by bit: reflected 0xEDB88320, register from 0, no final XOR."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


@pytest.fixture(scope="module")
def crc_extras(tmp_path_factory):
    path = tmp_path_factory.mktemp("xml") / "component.xml"
    path.write_text(XML)
    return {m.id: m.crc_extra for m in mavparse.MAVXML(str(path), mavparse.PROTOCOL_2_0).message}


def check_parameters(doc: dict) -> None:
    jsonschema.validate(doc, PARAMETER_SCHEMA)
    by_name = {e["name"]: e for e in doc["parameters"]}
    assert list(by_name) == [p.name for p in table.TABLE]
    for p in table.TABLE:
        e = by_name[p.name]
        assert e["type"] == ("Int32" if p.kind is int else "Float")
        assert (e["units"], e["min"], e["max"], e["default"]) == (p.unit, p.lo, p.hi, p.default)
        assert e["shortDesc"] == p.text


# ---------------------------------------------------------------------------------------------
# A pymavlink-level station: COMMAND_LONG out, raw frames in (pymavlink drops 395 and 397).


class RawStation:
    def __init__(self, vehicle_addr):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.to = vehicle_addr
        self.codec, self.rx = mav.Codec(255, 190), mav.Codec(200, 1)
        self.link: GcsLink | None = None  # polled while waiting, when in this process
        self.seq = 0

    def send(self, msg) -> None:
        self.sock.sendto(self.codec.encode(msg), self.to)

    def datagrams(self, seconds: float):
        """What arrives for ``seconds``, and b"" every 5 ms nothing does (so that callers can
        stop on a quiet link)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if self.link is not None:
                self.link.poll()
            select.select([self.sock], [], [], 0.005)
            try:
                yield self.sock.recv(65536)
            except BlockingIOError:
                yield b""

    def raw_message(self, msg_id: int, extras: dict, seconds=5.0) -> bytes:
        """The payload of the first frame of ``msg_id``, its CRC checked with the CRC extra
        pymavlink's generator computes."""
        for data in self.datagrams(seconds):
            if data[:1] == b"\xfd" and int.from_bytes(data[7:10], "little") == msg_id:
                n = data[1]
                crc = mavcrc.x25crc(data[1:10 + n] + bytes((extras[msg_id],))).crc
                assert struct.unpack("<H", data[10 + n:12 + n])[0] == crc
                return data[10:10 + n]
        raise AssertionError(f"no message {msg_id}")

    def ftp(self, opcode: int = 0, *, session=0, size=None, offset=0, data=b"", raw=None) -> list:
        """The FILE_TRANSFER_PROTOCOL payloads answering one request: the link in this process
        sends them all in the poll that reads the request, so 50 ms of quiet ends them."""
        self.seq = (self.seq + 1) & 0xFFFF
        if raw is None:
            raw = HEADER.pack(self.seq, session, opcode, len(data) if size is None else size,
                              0, 0, offset) + data
        self.send(D.MAVLink_file_transfer_protocol_message(0, 1, 1, list(raw.ljust(251, b"\0"))))
        got, quiet = [], time.monotonic() + 0.3
        for datagram in self.datagrams(5.0):
            for m in self.rx.decode(datagram):
                if m.get_type() == "FILE_TRANSFER_PROTOCOL":
                    got.append(bytes(m.payload))
                    quiet = time.monotonic() + 0.05
            if time.monotonic() > quiet:
                break
        return got

    def download(self, path: str) -> bytes:
        (opened,) = self.ftp(Op.OPEN_FILE_RO, data=path.encode())
        assert opened[3] == Op.ACK, opened[:13]
        session, size = opened[2], struct.unpack_from("<I", opened, 12)[0]
        content = bytearray()
        while len(content) < size:
            for p in self.ftp(Op.BURST_READ_FILE, session=session, offset=len(content),
                              size=DATA_MAX):
                if p[3] == Op.ACK and struct.unpack_from("<I", p, 8)[0] == len(content):
                    content += p[12:12 + p[4]]
        (done,) = self.ftp(Op.TERMINATE_SESSION, session=session)
        assert done[3] == Op.ACK
        return bytes(content)

    def close(self):
        self.sock.close()


@pytest.fixture
def link():
    """The real ground link in this process, on loopback, and a raw station speaking to it."""
    vehicle = Vehicle(V.PAPER_DT, table.load_set("do-bsmc2"))
    gcs = GcsLink(vehicle, gcs_port=0)
    station = RawStation(gcs.sock.getsockname())
    station.link = gcs
    yield gcs, station
    station.close()
    gcs.close()


def fetch_metadata(station: RawStation, extras: dict, mid: int) -> tuple[dict, dict]:
    """COMPONENT_METADATA (or INFORMATION) -> the general file -> the parameter file, each
    CRC checked against what announced it."""
    station.send(D.MAVLink_command_long_message(1, 1, D.MAV_CMD_REQUEST_MESSAGE, 0, mid,
                                                0, 0, 0, 0, 0, 0))
    fields = cm.decode_component_metadata(mid, station.raw_message(mid, extras))
    uri = fields.get("uri", fields.get("general_metadata_uri"))
    crc = fields.get("file_crc", fields.get("general_metadata_file_crc"))
    assert uri.startswith("mftp://")
    general_bytes = station.download(uri.removeprefix("mftp://"))
    assert reference_crc32(general_bytes) == crc
    general = json.loads(general_bytes)
    jsonschema.validate(general, GENERAL_SCHEMA)
    (entry,) = [e for e in general["metadataTypes"] if e["type"] == 1]
    params_bytes = station.download(entry["uri"].removeprefix("mftp://"))
    assert reference_crc32(params_bytes) == entry["fileCrc"]
    (ack,) = [p for p in station.ftp(Op.CALC_FILE_CRC32, data=entry["uri"][7:].encode())]
    assert struct.unpack_from("<I", ack, 12)[0] == entry["fileCrc"]
    return general, json.loads(params_bytes)


def test_the_crc_extras_are_the_generators(crc_extras):
    assert crc_extras[cm.MSG_ID_COMPONENT_METADATA] == cm.ComponentMetadataMessage.crc_extra
    assert crc_extras[cm.MSG_ID_COMPONENT_INFORMATION] == \
        cm.ComponentInformationMessage.crc_extra


@pytest.mark.parametrize("mid", [cm.MSG_ID_COMPONENT_METADATA, cm.MSG_ID_COMPONENT_INFORMATION])
def test_a_station_fetches_the_metadata_over_mavftp(link, crc_extras, mid):
    _, station = link
    general, params = fetch_metadata(station, crc_extras, mid)
    assert general["firmwareVersion"] == "0.1.0"
    check_parameters(params)


def test_damaged_ftp_requests_get_naks_and_the_link_keeps_serving(link, crc_extras):
    _, station = link
    rng = random.Random(15)
    crafted = [
        dict(opcode=Op.OPEN_FILE_RO, data=b"\xff\xfe/metadata"),       # not ASCII
        dict(opcode=Op.OPEN_FILE_RO, data=b"@PARAM/param.pck?withdefaults=1"),
        dict(opcode=Op.OPEN_FILE_RO, size=240, data=b"metadata/general.json"),
        dict(opcode=Op.READ_FILE, session=3, offset=0),                 # no such session
        dict(opcode=Op.BURST_READ_FILE, session=200, offset=2**32 - 1),
        dict(opcode=Op.TERMINATE_SESSION, session=9),
        dict(opcode=Op.WRITE_FILE, data=b"metadata/general.json"),
        dict(opcode=Op.REMOVE_FILE, data=b"metadata/parameters.json"),
        dict(opcode=Op.LIST_DIRECTORY, data=b"/nowhere"),
        dict(opcode=Op.LIST_DIRECTORY, data=b"/", offset=999),
        dict(opcode=0), dict(opcode=16), dict(opcode=127), dict(opcode=255)]
    for kw in crafted:
        (nak,) = station.ftp(**kw)
        assert (nak[3], nak[5]) == (Op.NAK, kw["opcode"]), kw
        assert nak[12] != Err.NONE
    for _ in range(150):  # garbage and truncated payloads
        raw = rng.randbytes(rng.randrange(0, 252))
        if len(raw) > 3 and raw[3] in (Op.ACK, Op.NAK):
            assert station.ftp(raw=raw) == []  # an answer is not a request: none back
            continue
        answers = station.ftp(raw=raw)
        assert answers and all(a[3] in (Op.ACK, Op.NAK) for a in answers), raw
        if answers[0][3] == Op.NAK:
            assert len(answers) == 1
    station.ftp(Op.RESET_SESSIONS)
    _, params = fetch_metadata(station, crc_extras, cm.MSG_ID_COMPONENT_METADATA)
    check_parameters(params)


def test_sessions_are_bounded(link):
    _, station = link
    opened = [station.ftp(Op.OPEN_FILE_RO, data=b"/metadata/general.json")[0]
              for _ in range(6)]
    assert [p[3] for p in opened[:4]] == [Op.ACK] * 4
    assert [(p[3], p[12]) for p in opened[4:]] == [(Op.NAK, Err.NO_SESSIONS_AVAILABLE)] * 2
    assert station.ftp(Op.RESET_SESSIONS)[0][3] == Op.ACK
    assert station.ftp(Op.OPEN_FILE_RO, data=b"metadata/general.json")[0][3] == Op.ACK


def test_mavsdk_fetches_the_parameter_metadata(rig):
    r = rig(scenario="nominal")

    async def session():
        async with Station(f"udpin://127.0.0.1:{r.gcs_port}", r.dir / "mavsdk.log") as gs:
            system = await gs.autopilot(10.0)
            meta = gs.component_metadata(system)
            await within(meta.request_autopilot_component(), 5.0, "request_autopilot_component")
            end = time.monotonic() + 15.0
            while time.monotonic() < end:
                try:
                    got = await within(meta.get_metadata(1, MetadataType.PARAMETER), 5.0,
                                       "get_metadata")
                    return json.loads(got.json_metadata)
                except Exception as exc:  # not there yet: NOT_AVAILABLE until downloaded
                    if "NOT_AVAILABLE" not in str(exc) and "NOT_REQUESTED" not in str(exc):
                        raise
                await asyncio.sleep(0.2)
            raise AssertionError("MAVSDK never had the parameter metadata")

    check_parameters(asyncio.run(session()))


# ---------------------------------------------------------------------------------------------
# `airship param metadata`


def airship(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", "param", "metadata", *args],
                          capture_output=True, text=True, timeout=60)


def test_the_export_is_the_served_file_and_mavproxy_reads_its_help(tmp_path):
    from MAVProxy.modules.lib.param_help import ParamHelp

    from autopilot.link.gcs_ftp import FILES, PARAMETER_PATH

    out = airship("--format", "mavlink")
    assert out.returncode == 0, out.stderr
    assert out.stdout.encode() == FILES[PARAMETER_PATH]
    check_parameters(json.loads(out.stdout))
    xml = tmp_path / "airship.pdef.xml"
    done = airship("--format", "mavproxy", "--out", str(xml))
    assert done.returncode == 0, done.stderr
    helper = ParamHelp()
    helper.xml_filepath = str(xml)
    tree = helper.param_help_tree()
    assert set(tree) == {p.name for p in table.TABLE}
    for p in table.TABLE:
        fields = {f.get("name"): str(f) for f in tree[p.name].field}
        assert fields["Range"] == f"{p.lo:g} {p.hi:g}", p.name
        assert fields.get("Units", "") == ("" if p.unit in ("", "-") else p.unit), p.name
        assert tree[p.name].get("humanName") == p.text


@pytest.mark.parametrize("args, words", [(("--format", "xml"), "invalid choice"),
                                         (("--out", "/nonexistent/dir/m.json"), "cannot write"),
                                         (("--bogus",), "unrecognized arguments")])
def test_bad_export_arguments_exit_2_with_a_message(args, words):
    out = airship(*args)
    assert out.returncode == 2 and words in out.stderr and "Traceback" not in out.stderr

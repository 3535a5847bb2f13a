"""MAVFTP (FILE_TRANSFER_PROTOCOL) of the ground link, and the component metadata it serves.

Read-only (:class:`autopilot.link.mavftp.ReadOnlyServer`): two files, generated once from the
parameter table by :mod:`params.metadata`,

- ``/metadata/general.json``: COMP_METADATA_TYPE_GENERAL, naming the parameter file by
  ``mftp://`` URI with its CRC32;
- ``/metadata/parameters.json``: COMP_METADATA_TYPE_PARAMETER (names, types, units, ranges,
  defaults, descriptions).

They are announced by COMPONENT_METADATA (QGroundControl asks for it first, MAVSDK only for
it) and the deprecated COMPONENT_INFORMATION (QGroundControl's fallback), each answered to
MAV_CMD_REQUEST_MESSAGE with the general file's URI and CRC (the messages are encoded in
:mod:`airship.io.mavlink`; the request is the command protocol's,
:mod:`autopilot.link.gcs_commands`).

Everything else is refused at once with a NAK, in particular ArduPilot's ``@PARAM/param.pck``,
which MAVProxy asks for first: it falls back to the parameter protocol immediately instead of
waiting about 11 s; that request also tells the parameter protocol the station reads
ArduPilot's C-cast encoding (:mod:`autopilot.link.gcs_params`).

A mixin of :class:`autopilot.link.gcs.GcsLink`: it uses the link's ``_send``, ``clock``,
``time_boot_ms``, ``_ack`` (the command protocol's) and ``_station_shows`` (the parameter
protocol's).
"""

from __future__ import annotations

from airship.io import mavlink as mav
from airship.io.mavlink import (MSG_ID_COMPONENT_INFORMATION, MSG_ID_COMPONENT_METADATA,
                                ComponentInformationMessage, ComponentMetadataMessage)
from autopilot.link import mavftp
from autopilot.link.gcs_messages import FLIGHT_SW_VERSION
from params import metadata

d = mav.dialect
GENERAL_PATH = "metadata/general.json"
PARAMETER_PATH = "metadata/parameters.json"
ARDUPILOT_PARAM_FILES = "@PARAM/"  # ArduPilot's virtual parameter files (MAVProxy asks)


def uri(path: str) -> str:
    """The ``mftp://`` URI of a served path (MAVSDK and QGroundControl take what follows
    ``mftp://`` as the path to open)."""
    return f"mftp://{path}"


def _version(packed: int) -> str:
    return ".".join(str(packed >> shift & 0xFF) for shift in (24, 16, 8))


def _files() -> dict[str, bytes]:
    params = metadata.to_bytes(metadata.parameter_json())
    general = metadata.to_bytes(metadata.general_json(
        _version(FLIGHT_SW_VERSION), uri(PARAMETER_PATH), metadata.crc32(params)))
    return {GENERAL_PATH: general, PARAMETER_PATH: params}


FILES = _files()
GENERAL_CRC = metadata.crc32(FILES[GENERAL_PATH])
METADATA_MESSAGES = (MSG_ID_COMPONENT_METADATA, MSG_ID_COMPONENT_INFORMATION)


class FtpProtocol:
    """FILE_TRANSFER_PROTOCOL requests and the component-metadata announcement."""

    def _ftp_server(self) -> mavftp.ReadOnlyServer:
        server = self.__dict__.get("_mavftp")
        if server is None:
            server = self.__dict__["_mavftp"] = mavftp.ReadOnlyServer(FILES, metadata.crc32)
        return server

    def _ftp_request(self, msg, addr, src) -> None:
        """Answer one FILE_TRANSFER_PROTOCOL request (any payload) to its sender."""
        payload = bytes(msg.payload)
        req = mavftp.Request.parse(payload)
        if req.opcode == mavftp.Op.OPEN_FILE_RO:
            path = req.path() or ""
            if path.lstrip("/").startswith(ARDUPILOT_PARAM_FILES):
                self._station_shows(addr, "c-cast", decided=False)
        for out in self._ftp_server().handle(payload, addr, self.clock()):
            self._send([d.MAVLink_file_transfer_protocol_message(0, src[0], src[1],
                                                                 list(out))], to=addr)

    def _metadata_message(self, mid: int):
        """COMPONENT_METADATA or COMPONENT_INFORMATION for the general metadata file."""
        if mid == MSG_ID_COMPONENT_METADATA:
            return ComponentMetadataMessage(self.time_boot_ms, GENERAL_CRC, uri(GENERAL_PATH))
        return ComponentInformationMessage(self.time_boot_ms, GENERAL_CRC, uri(GENERAL_PATH))


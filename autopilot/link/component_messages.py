"""COMPONENT_METADATA (397) and COMPONENT_INFORMATION (395), by the names the ground link's
MAVFTP mixin (:mod:`autopilot.link.gcs_ftp`), the tests and the tools use.

The messages are encoded (and decoded, for tests and tools) in :mod:`airship.io.mavlink`, with
every other message, from their ``common.xml`` definitions; their layouts, CRC extras and the
clients that ask for them are told there. MAV_CMD_REQUEST_MESSAGE for either is answered by the
command protocol (:mod:`autopilot.link.gcs_commands`).
"""

from __future__ import annotations

from airship.io.mavlink import (METADATA_URI_LEN as URI_LEN, MSG_ID_COMPONENT_INFORMATION,
                                MSG_ID_COMPONENT_METADATA, ComponentInformationMessage,
                                ComponentMetadataMessage,
                                decode_component_metadata as decode_payload)

__all__ = ["URI_LEN", "MSG_ID_COMPONENT_INFORMATION", "MSG_ID_COMPONENT_METADATA",
           "ComponentInformationMessage", "ComponentMetadataMessage", "decode_payload"]

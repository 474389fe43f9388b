"""COMPONENT_METADATA (397) and the deprecated COMPONENT_INFORMATION (395): the messages that name
the vehicle's general metadata file (sitl.mav.metadata), answered to MAV_CMD_REQUEST_MESSAGE.

pymavlink's common.xml here has neither message, so each is laid out from the MAVLink XML
(common.xml: fields in wire order, largest type first, and CRC_EXTRA as mavgen computes it) and
framed by sitl.mav.framing as a Packed payload; tests/test_compinfo.py pins both to the XML with
pymavlink's own generator (mavparse). As PX4: the URI is mftp://etc/extras/component_general.json.xz
and the CRC is MAVLink's CRC32 of the uncompressed general file.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from sitl.mav.framing import Packed

URI_BYTES = 100
"""char[100] of both messages (zero-terminated when shorter)."""


class Layout(NamedTuple):
    """A message as the wire carries it: id, name, CRC_EXTRA and the payload's struct in wire order."""

    msg_id: int
    name: str
    crc_extra: int
    wire_fields: tuple[str, ...]
    payload: struct.Struct


COMPONENT_METADATA = Layout(397, "COMPONENT_METADATA", 182, ("time_boot_ms", "file_crc", "uri"),
                            struct.Struct(f"<II{URI_BYTES}s"))
COMPONENT_INFORMATION = Layout(395, "COMPONENT_INFORMATION", 0,
                               ("time_boot_ms", "general_metadata_file_crc", "peripherals_metadata_file_crc",
                                "general_metadata_uri", "peripherals_metadata_uri"),
                               struct.Struct(f"<III{URI_BYTES}s{URI_BYTES}s"))
LAYOUTS = {layout.msg_id: layout for layout in (COMPONENT_METADATA, COMPONENT_INFORMATION)}


def uri_field(uri: str) -> bytes:
    """A URI for a char[100] field (ValueError when it does not fit with its terminator)."""
    raw = uri.encode("ascii")
    if len(raw) >= URI_BYTES:
        raise ValueError(f"URI of {len(raw)} bytes does not fit char[{URI_BYTES}] with its terminator")
    return raw


def component_metadata(time_boot_ms: int, file_crc: int, uri: str) -> Packed:
    """COMPONENT_METADATA: the general metadata file's URI and CRC32."""
    layout = COMPONENT_METADATA
    payload = layout.payload.pack(time_boot_ms & 0xFFFFFFFF, file_crc, uri_field(uri))
    return Packed(layout.msg_id, layout.crc_extra, payload, layout.name)


def component_information(time_boot_ms: int, file_crc: int, uri: str) -> Packed:
    """COMPONENT_INFORMATION (QGroundControl 4.2 asks for it): the same file, no peripherals file."""
    layout = COMPONENT_INFORMATION
    payload = layout.payload.pack(time_boot_ms & 0xFFFFFFFF, file_crc, 0, uri_field(uri), b"")
    return Packed(layout.msg_id, layout.crc_extra, payload, layout.name)


BUILDERS = {COMPONENT_METADATA.msg_id: component_metadata, COMPONENT_INFORMATION.msg_id: component_information}
"""Message id -> builder(time_boot_ms, file_crc, uri): what REQUEST_MESSAGE may ask for."""

"""COMPONENT_METADATA (397) and COMPONENT_INFORMATION (395), pinned to the MAVLink XML: field
order and CRC_EXTRA as pymavlink's own generator (mavparse) computes them from the definitions
below (common.xml of mavlink/mavlink, the fields' types and names as written there), and the
frames as pymavlink would write them, signed or not."""

import struct

import pytest

from pymavlink.generator import mavparse

from sitl.mav import compinfo, framing, metadata
from sitl.mav.mavlink import mavlink

M = mavlink

COMMON_XML_EXCERPT = """<?xml version="1.0"?>
<mavlink>
  <version>3</version>
  <messages>
    <message id="395" name="COMPONENT_INFORMATION">
      <description>-</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">-</field>
      <field type="uint32_t" name="general_metadata_file_crc">-</field>
      <field type="char[100]" name="general_metadata_uri">-</field>
      <field type="uint32_t" name="peripherals_metadata_file_crc">-</field>
      <field type="char[100]" name="peripherals_metadata_uri">-</field>
    </message>
    <message id="397" name="COMPONENT_METADATA">
      <description>-</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">-</field>
      <field type="uint32_t" name="file_crc">-</field>
      <field type="char[100]" name="uri">-</field>
    </message>
  </messages>
</mavlink>
"""
FORMATS = {"uint32_t": "I", "char": "s"}


def _xml_messages(tmp_path):
    path = tmp_path / "excerpt.xml"
    path.write_text(COMMON_XML_EXCERPT)
    return {m.id: m for m in mavparse.MAVXML(str(path), "2.0").message}


def test_layouts_follow_the_xml(tmp_path):
    xml = _xml_messages(tmp_path)
    assert set(xml) == set(compinfo.LAYOUTS)
    for msg_id, layout in compinfo.LAYOUTS.items():
        m = xml[msg_id]
        assert layout.name == m.name
        assert layout.crc_extra == m.crc_extra, f"{m.name}: CRC_EXTRA {layout.crc_extra}, XML gives {m.crc_extra}"
        assert layout.wire_fields == tuple(f.name for f in m.ordered_fields)
        fmt = "<" + "".join(f"{f.array_length}s" if f.array_length else FORMATS[f.type] for f in m.ordered_fields)
        assert layout.payload.format == fmt
        assert layout.payload.size == m.wire_length
    assert (compinfo.COMPONENT_METADATA.crc_extra, compinfo.COMPONENT_INFORMATION.crc_extra) == (182, 0)


class _Capture:
    closed = False
    quiet = False

    def __init__(self):
        self.mav = M.MAVLink(self, srcSystem=1, srcComponent=1)
        self.frames: list[bytes] = []

    def write(self, buf):
        self.frames.append(bytes(buf))


def _decode(frame: bytes, crc_extra: int) -> tuple[int, bytes]:
    """(message id, payload zero-extended) of an unsigned or signed MAVLink 2 frame, its checksum checked."""
    assert frame[0] == 253
    n = frame[1]
    body = frame[1:10 + n]
    crc = M.x25crc(body)
    crc.accumulate(bytes((crc_extra,)))
    assert struct.unpack_from("<H", frame, 10 + n)[0] == crc.crc, "checksum"
    msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
    return msg_id, frame[10:10 + n]


def test_component_metadata_frames_with_its_fields_in_place():
    msg = compinfo.component_metadata(123456, 0xDEADBEEF, metadata.GENERAL_URI)
    out = _Capture()
    framing.send_to_all(msg, [out])
    msg_id, payload = _decode(out.frames[0], 182)
    assert msg_id == 397
    t, crc, uri = struct.unpack("<II100s", payload.ljust(108, b"\0"))
    assert (t, crc) == (123456, 0xDEADBEEF)
    assert uri.rstrip(b"\0") == b"mftp://etc/extras/component_general.json.xz"


def test_component_information_frames_with_its_fields_in_place():
    msg = compinfo.component_information(7, 42, metadata.GENERAL_URI)
    out = _Capture()
    framing.send_to_all(msg, [out])
    msg_id, payload = _decode(out.frames[0], 0)
    assert msg_id == 395
    t, general_crc, periph_crc, uri, periph_uri = struct.unpack("<III100s100s", payload.ljust(212, b"\0"))
    assert (t, general_crc, periph_crc) == (7, 42, 0)
    assert uri.rstrip(b"\0") == metadata.GENERAL_URI.encode() and periph_uri.rstrip(b"\0") == b""


def test_a_signing_endpoint_signs_a_message_the_dialect_lacks():
    plain, signed = _Capture(), _Capture()
    signed.mav.signing.secret_key, signed.mav.signing.sign_outgoing = bytes(range(32)), True
    msg = compinfo.component_metadata(1, 2, metadata.GENERAL_URI)
    framing.send_to_all(msg, [plain, signed])
    assert signed.frames[0][2] & M.MAVLINK_IFLAG_SIGNED
    assert len(signed.frames[0]) == len(plain.frames[0]) + 13
    assert _decode(signed.frames[0], 182)[1] == _decode(plain.frames[0], 182)[1]
    # a parser with the key accepts the signature (it reports the id as unknown: not in its dialect)
    parser = M.MAVLink(None)
    parser.signing.secret_key = bytes(range(32))
    got = parser.parse_buffer(signed.frames[0])
    assert got and got[0].get_type() == "UNKNOWN_397" and parser.signing.badsig_count == 0


def test_a_uri_that_does_not_fit_is_refused():
    with pytest.raises(ValueError):
        compinfo.component_metadata(0, 0, "mftp://" + "x" * 93)
    compinfo.component_metadata(0, 0, "mftp://" + "x" * 92)  # 99 bytes and the terminator

"""Component metadata over MAVLink FTP, as QGroundControl 4.x reads it, against a real sitl-quad.

QGroundControl's ComponentInformationManager asks for COMPONENT_METADATA (397, then the deprecated
COMPONENT_INFORMATION 395), downloads the general file the URI names with FTPManager (OpenFileRO,
BurstReadFile, ReadFile for the holes, ResetSessions), decompresses it (xz), then the parameter file
the general file names, and builds its Parameters page from it. Replayed here with raw pymavlink
(proto_tests/ftp_client.py), one burst chunk "lost" on the way; then every PARAM_VALUE of the
parameter download is checked against its metadata and against the declaration in sitl.params.
An FTP fuzz (random opcodes, sizes, offsets, sessions) leaves a hovering vehicle flying.
"""

from __future__ import annotations

import json
import lzma
import random
import struct
import zlib

import numpy as np

import ftp_client as fc
import interop_helpers as ih
from interop_helpers import mavlink2 as M
from sitl import params as sitl_params
from vehicle_client import mavlink

STEP_BUDGET_S = 1.0
VEHICLE = (1, 1)
GENERAL_URI = b"mftp://etc/extras/component_general.json.xz"
LOST_OFFSET = 3 * 239
"""The burst chunk of the parameter file that the link "loses" (re-read by ReadFile)."""
SEED = 22
PAPER_REFS = ("Table", "Eq.", "Sec.")
START = sitl_params.vehicle_defaults()
"""The declared defaults as sitl-quad starts with them (QUAD_GROUND on)."""


def crc32(data: bytes) -> int:
    """MAVLink's CRC32 (initial 0, no final xor): zlib's CRC-32 without its two inversions."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


def request_message(gcs: ih.RawGcs, msg_id: int, layout):
    mark = gcs.mark()
    gcs.command_long(VEHICLE, M.MAV_CMD_REQUEST_MESSAGE, float(msg_id))
    _, ack = gcs.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE,
                      STEP_BUDGET_S, since=mark, what=f"COMMAND_ACK of REQUEST_MESSAGE({msg_id})")
    assert ack.result == M.MAV_RESULT_ACCEPTED, ack
    _, msg = gcs.wait(lambda m: m.get_type() == f"UNKNOWN_{msg_id}", STEP_BUDGET_S, since=mark, what=f"message {msg_id}")
    sysid, compid, fields = fc.decode_unknown(msg, layout)
    assert (sysid, compid) == VEHICLE
    return fields


def gcs_exchange(gcs: ih.RawGcs, latencies: list[float]) -> fc.Exchange:
    def exchange(payload: bytes, done) -> list:
        mark = gcs.mark()
        sent = gcs.send(gcs.mav.file_transfer_protocol_encode(0, VEHICLE[0], VEHICLE[1], list(payload)))
        got = gcs.collect(lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL",
                          lambda g: done([fc.parse(m.payload) for _, m in g]), STEP_BUDGET_S, since=mark,
                          what="FTP replies")
        for _, m in got:
            assert (m.target_system, m.target_component) == (ih.QGC_SYSID, ih.QGC_COMPID), m
        latencies.append(got[-1][0] - sent)
        return [fc.parse(m.payload) for _, m in got]
    return exchange


def download_params(gcs: ih.RawGcs) -> list:
    n = len(sitl_params.PARAMS)
    mark = gcs.mark()
    gcs.send(gcs.mav.param_request_list_encode(VEHICLE[0], M.MAV_COMP_ID_ALL))
    got = gcs.collect(lambda m: m.get_type() == "PARAM_VALUE", lambda g: len({m.param_index for _, m in g}) >= n,
                      10.0, since=mark, what="PARAM_VALUEs")
    by_index = {}
    for _, m in got:
        by_index.setdefault(m.param_index, m)
    return [by_index[i] for i in range(n)]


def check_entry(pv, e: dict, decl: sitl_params.Param) -> None:
    """One parameter's metadata against its PARAM_VALUE (at start: sitl-quad's default) and its declaration."""
    name = decl.mav_name
    if pv.param_type == M.MAV_PARAM_TYPE_INT32:
        value = struct.unpack("<i", struct.pack("<f", pv.param_value))[0]
        assert e["type"] == "Int32", name
        assert e["default"] == value == int(START[decl.symbol]), name
        assert (e["min"], e["max"]) == (int(decl.low), int(decl.high)), name
        assert "decimalPlaces" not in e, name
    else:
        assert pv.param_type == M.MAV_PARAM_TYPE_REAL32 and e["type"] == "Float", name
        assert np.float32(e["default"]) == np.float32(pv.param_value) == np.float32(START[decl.symbol]), name
        assert (np.float32(e["min"]), np.float32(e["max"])) == (np.float32(decl.low), np.float32(decl.high)), name
        shown = round(e["default"], e["decimalPlaces"])
        assert abs(shown - e["default"]) <= 5e-4 * abs(e["default"]), f"{name}: {e['default']} shown as {shown}"
        assert shown != 0.0 or e["default"] == 0.0, f"{name}: {e['default']} would display as 0"
    assert e.get("units", "") == ("" if decl.unit in ("", "-") else decl.unit), name
    assert e["rebootRequired"] is (decl.applies is not sitl_params.Applies.LIVE), name
    if decl.choices:
        assert [(v["value"], v["description"]) for v in e["values"]] == list(enumerate(decl.choices)), name
    else:
        assert "values" not in e, name
    assert e["group"] and e["group"] != "Misc" and e["category"] in ("Standard", "sitl-quad"), name
    assert e["shortDesc"], name
    assert decl.doc[1:] in e["longDesc"], name
    if decl.ref.startswith(PAPER_REFS):
        assert decl.ref in e["longDesc"], f"{name}: the paper's {decl.ref} is not in longDesc"


def test_qgc_reads_the_parameter_metadata_over_ftp(link, record_property):
    sitl, gcs = link
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 5.0, what="vehicle HEARTBEAT")
    gcs.heartbeat()

    t_ms, general_crc, uri = request_message(gcs, 397, fc.COMPONENT_METADATA)
    assert uri.rstrip(b"\0") == GENERAL_URI and uri.endswith(b"\0")
    _, info_crc, periph_crc, info_uri, periph_uri = request_message(gcs, 395, fc.COMPONENT_INFORMATION)
    assert (info_crc, info_uri.rstrip(b"\0"), periph_crc, periph_uri.rstrip(b"\0")) == (general_crc, GENERAL_URI, 0, b"")

    latencies: list[float] = []
    ftp = fc.QgcFtp(gcs_exchange(gcs, latencies))
    general = lzma.decompress(ftp.download("/" + GENERAL_URI.decode()[len("mftp://"):]))  # QGC keeps the '/'
    assert crc32(general) == general_crc, "COMPONENT_METADATA.file_crc is not the general file's CRC32"
    doc = json.loads(general)
    assert doc["version"] == 1
    [param_type] = [t for t in doc["metadataTypes"] if t["type"] == 1]
    assert param_type["uri"].startswith("mftp://")

    param_xz = ftp.download("/" + param_type["uri"][len("mftp://"):], drop=frozenset({LOST_OFFSET}))
    assert ftp.dropped == [LOST_OFFSET] and LOST_OFFSET in ftp.read_file_offsets
    assert crc32(param_xz) == param_type["fileCrc"], "fileCrc is not the CRC32 of the compressed parameter file"
    meta = json.loads(lzma.decompress(param_xz))
    assert meta["version"] == 1
    entries = {e["name"]: e for e in meta["parameters"]}

    values = download_params(gcs)
    assert len(entries) == len(values) == values[0].param_count
    for i, pv in enumerate(values):
        assert pv.param_id in entries, f"{pv.param_id} has no metadata: QGC would show it in Misc / Other"
        check_entry(pv, entries[pv.param_id], sitl_params.PARAMS[i])
    assert entries["MPC_XY_CRUISE"]["default"] == 2.0  # ours, not PX4's 5
    assert entries["OKF_Q_POS"]["decimalPlaces"] >= 3
    assert max(latencies) < STEP_BUDGET_S, latencies
    assert sitl.proc.poll() is None and gcs.bad == []
    record_property("ftp requests", ftp.requests)
    record_property("slowest FTP exchange (s)", round(max(latencies), 4))
    print(f"\n{ftp.requests} FTP requests, slowest exchange {max(latencies) * 1000:.1f} ms, "
          f"parameter file {len(param_xz)} bytes xz, {len(entries)} parameters")


def lockstep_exchange(v) -> fc.Exchange:
    """Send a request, run one period: every reply (a whole burst included) must be in it."""
    def exchange(payload: bytes, done) -> list:
        k0 = v.k
        v.send(v.mav.file_transfer_protocol_encode(0, 1, 1, list(payload)))
        v.step(1)
        got = [fc.parse(r.msg.payload) for r in v.log if r.k > k0 and r.type == "FILE_TRANSFER_PROTOCOL"]
        assert got and done(got), f"replies of the period after the request: {got[:2]} ..."
        return got
    return exchange


def test_every_ftp_reply_comes_in_the_period_of_its_request(vehicle):
    v = vehicle
    v.step(2)
    ftp = fc.QgcFtp(lockstep_exchange(v))
    data = ftp.download("/etc/extras/parameters.json.xz", drop=frozenset({239}))
    assert json.loads(lzma.decompress(data))["version"] == 1 and ftp.read_file_offsets == [239]
    r = ftp._one(fc.OPEN_FILE_RO, data=b"@PARAM/param.pck?withdefaults=1")
    assert r["opcode"] == fc.NAK and r["data"] == bytes((fc.ERR_FILE_NOT_FOUND,))
    r = ftp._one(fc.READ_FILE, session=3, size=239)
    assert r["opcode"] == fc.NAK and r["data"] == bytes((fc.ERR_INVALID_SESSION,))
    r = ftp._one(3, data=b"/")  # ListDirectory: not served
    assert r["opcode"] == fc.NAK and r["data"] == bytes((fc.ERR_UNKNOWN_COMMAND,))


def _random_request(rng: random.Random) -> bytes:
    opcode = rng.choice([0, 1, 2, 3, 4, 4, 5, 5, 15, 15, 6, 7, 8, 14, 16, 128, 129, rng.randrange(256)])
    data = rng.choice([b"/etc/extras/parameters.json.xz", b"etc/extras/component_general.json.xz", b"/nope",
                       bytes(rng.randrange(256) for _ in range(rng.randrange(0, 240)))])
    size = rng.choice([len(data), 0, 239, 240, 255, rng.randrange(256)])
    offset = rng.choice([0, 239, 4000, 2 ** 32 - 1, rng.randrange(2 ** 32), rng.randrange(6000)])
    return fc.request(rng.randrange(65536), opcode, session=rng.randrange(6), offset=offset, size=min(size, 255),
                      data=data[:239])


def test_ftp_fuzz_leaves_the_vehicle_flying(vehicle):
    v = vehicle
    v.takeoff_to(2.0)
    rng = random.Random(SEED)
    for i in range(300):  # one request a period: its first reply is checked
        payload = _random_request(rng)
        seq, opcode = struct.unpack_from("<H", payload)[0], payload[3]
        k0 = v.k
        v.send(v.mav.file_transfer_protocol_encode(0, 1, 1, list(payload)))
        v.step(1)
        got = [fc.parse(r.msg.payload) for r in v.log if r.k > k0 and r.type == "FILE_TRANSFER_PROTOCOL"]
        assert got, f"request {i} (opcode {opcode}) unanswered in its period"
        assert got[0]["seq"] == (seq + 1) & 0xFFFF and got[0]["req_opcode"] == opcode, (i, got[0])
    for i in range(100):  # then ten a period, from two clients
        for _ in range(10):
            src = v.mav if rng.random() < 0.5 else mavlink.MAVLink(None, srcSystem=42, srcComponent=7)
            v.send_raw(src.file_transfer_protocol_encode(0, 1, rng.choice([0, 1, 1, 5]),
                                                         list(_random_request(rng))).pack(src))
        v.step(1)
        assert v.alive(), f"sitl-quad died in the fuzz:\n{v.stderr_tail()}"
    v.step(10)
    assert v.alive(), v.stderr_tail()
    assert abs(v.position_ned()[2] + 2.0) < 0.3, f"no longer hovering at 2 m: {v.position_ned()}"
    assert not [t for t in v.texts() if "Internal error" in t], v.texts()
    ftp = fc.QgcFtp(lockstep_exchange(v))
    ftp.expected = rng.randrange(65536)
    assert ftp._one(fc.RESET_SESSIONS)["opcode"] == fc.ACK  # the fuzz may have left every session open
    assert json.loads(lzma.decompress(ftp.download("/etc/extras/parameters.json.xz")))["version"] == 1
    assert v.ack(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED

"""The mission protocol's float / INT mode per link (PX4's `_int_mode`), without sockets: a server on
two in-memory endpoints, each with its own ground station."""

import math

import numpy as np
import pytest

from sitl import frames, params
from sitl.mav.commands import CAPABILITIES
from sitl.mav.link import Link
from sitl.mav.mavlink import mavlink
from sitl.mav.server import Identity, Server
from sitl.flight.vehicle import Vehicle
from tests.test_realtime import RecordingEndpoint

M = mavlink
HOME = frames.Home(47.0, 8.0, 500.0)
REQUESTS = ("MISSION_REQUEST", "MISSION_REQUEST_INT")
WAYPOINTS = ((47.00002, 8.0, 2.0), (47.00002, 8.00003, 2.0), (47.0, 8.00003, 2.0))
"""(lat deg, lon deg, m above home) of a small mission about HOME."""


class TwoLinks:
    """A vehicle with two links (endpoints); gcs[i] talks over ep[i]."""

    def __init__(self):
        p = params.with_overrides(params.defaults(), {"ground": 1})
        self.ep = [RecordingEndpoint(), RecordingEndpoint()]
        self.server = Server(Vehicle(p, np.random.default_rng(0)), Link(self.ep),
                             Identity(1, 1, M.MAV_AUTOPILOT_PX4, HOME))
        self.gcs = [M.MAVLink(None, srcSystem=255, srcComponent=190), M.MAVLink(None, srcSystem=245, srcComponent=190)]
        self.decoder = M.MAVLink(None)

    def deliver(self, i: int, msg) -> list:
        """Hand link i's message to the handlers (after a pack/parse round trip); what link i got back."""
        parsed = M.MAVLink(None).parse_buffer(msg.pack(self.gcs[i]))[0]
        self.server.handlers.handle(self.ep[i], parsed)
        self.server.flush_statustext()
        return self.sent(i)

    def sent(self, i: int) -> list:
        out = []
        for frame in self.ep[i].frames:
            out.extend(self.decoder.parse_buffer(frame) or [])
        self.ep[i].frames.clear()
        return [m for m in out if m.get_type() not in ("STATUSTEXT",)]

    def item(self, i: int, seq: int, as_int: bool):
        lat, lon, up = WAYPOINTS[seq]
        if as_int:
            return self.gcs[i].mission_item_int_encode(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                       M.MAV_CMD_NAV_WAYPOINT, int(seq == 0), 1, 0.0, 0.5, 0.0,
                                                       math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), up)
        return self.gcs[i].mission_item_encode(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT,
                                               int(seq == 0), 1, 0.0, 0.5, 0.0, math.nan, lat, lon, up)

    def upload(self, i: int, answer_int: bool) -> tuple[list[str], int]:
        """Upload WAYPOINTS over link i, answering every request with MISSION_ITEM_INT (answer_int, as
        QGroundControl) or MISSION_ITEM (as DroneKit): (the request types, the MISSION_ACK's result)."""
        got = self.deliver(i, self.gcs[i].mission_count_encode(1, 1, len(WAYPOINTS), M.MAV_MISSION_TYPE_MISSION))
        kinds = []
        while True:
            (msg,) = got
            if msg.get_type() == "MISSION_ACK":
                return kinds, msg.type
            assert msg.get_type() in REQUESTS and msg.seq == len(kinds), msg
            kinds.append(msg.get_type())
            got = self.deliver(i, self.item(i, msg.seq, answer_int))

    def first_request(self, i: int) -> str:
        """MISSION_COUNT over link i: the type of the vehicle's first request (the upload is then cancelled)."""
        (msg,) = self.deliver(i, self.gcs[i].mission_count_encode(1, 1, len(WAYPOINTS), M.MAV_MISSION_TYPE_MISSION))
        self.deliver(i, self.gcs[i].mission_ack_encode(1, 1, M.MAV_MISSION_OPERATION_CANCELLED,
                                                       M.MAV_MISSION_TYPE_MISSION))
        return msg.get_type()

    def download(self, i: int, int_requests: bool) -> list:
        (count,) = self.deliver(i, self.gcs[i].mission_request_list_encode(1, 1, M.MAV_MISSION_TYPE_MISSION))
        encode = self.gcs[i].mission_request_int_encode if int_requests else self.gcs[i].mission_request_encode
        items = []
        for seq in range(count.count):
            items.extend(self.deliver(i, encode(1, 1, seq, M.MAV_MISSION_TYPE_MISSION)))
        self.deliver(i, self.gcs[i].mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION))
        return items


def test_a_new_link_is_asked_in_float_and_a_float_client_uploads_to_the_end():
    """DroneKit answers only MISSION_REQUEST, with MISSION_ITEM: every request of its upload is one."""
    w = TwoLinks()
    kinds, result = w.upload(0, answer_int=False)
    assert (kinds, result) == (["MISSION_REQUEST"] * 3, M.MAV_MISSION_ACCEPTED)
    items = w.download(0, int_requests=False)
    assert [m.get_type() for m in items] == ["MISSION_ITEM"] * 3
    assert [(m.frame, m.x, m.y, m.z) for m in items] == \
        [(M.MAV_FRAME_GLOBAL_RELATIVE_ALT, pytest.approx(lat, abs=1e-5), pytest.approx(lon, abs=1e-5), up)
         for lat, lon, up in WAYPOINTS]


def test_an_int_item_switches_the_link_to_int_for_the_rest_and_the_next_upload():
    """QGroundControl answers a MISSION_REQUEST with MISSION_ITEM_INT: from then on the link is INT."""
    w = TwoLinks()
    kinds, result = w.upload(0, answer_int=True)
    assert (kinds, result) == (["MISSION_REQUEST"] + ["MISSION_REQUEST_INT"] * 2, M.MAV_MISSION_ACCEPTED)
    assert w.first_request(0) == "MISSION_REQUEST_INT"


def test_unsupported_to_a_float_request_is_asked_again_in_int():
    """MAVSDK refuses MISSION_REQUEST with MISSION_ACK UNSUPPORTED: the same item is asked for in INT."""
    w = TwoLinks()
    (req,) = w.deliver(0, w.gcs[0].mission_count_encode(1, 1, len(WAYPOINTS), M.MAV_MISSION_TYPE_MISSION))
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST", 0)
    (req,) = w.deliver(0, w.gcs[0].mission_ack_encode(1, 1, M.MAV_MISSION_UNSUPPORTED, M.MAV_MISSION_TYPE_MISSION))
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST_INT", 0)
    (req,) = w.deliver(0, w.item(0, 0, as_int=True))
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST_INT", 1)


def test_the_mode_is_per_link():
    w = TwoLinks()
    assert w.upload(0, answer_int=True)[1] == M.MAV_MISSION_ACCEPTED  # link 0 is now INT
    assert w.first_request(1) == "MISSION_REQUEST"
    assert w.first_request(0) == "MISSION_REQUEST_INT"
    assert [m.get_type() for m in w.download(1, int_requests=True)] == ["MISSION_ITEM_INT"] * 3
    assert w.first_request(1) == "MISSION_REQUEST_INT"  # MISSION_REQUEST_INT switched link 1 to INT


def test_a_float_request_of_a_download_switches_an_int_link_back_to_float():
    """PX4: "The request comes in the old float mode, so we switch to it"."""
    w = TwoLinks()
    w.upload(0, answer_int=True)
    assert w.first_request(0) == "MISSION_REQUEST_INT"
    assert [m.get_type() for m in w.download(0, int_requests=False)] == ["MISSION_ITEM"] * 3
    assert w.first_request(0) == "MISSION_REQUEST"


def test_autopilot_version_says_mission_float_and_mission_int():
    w = TwoLinks()
    got = w.deliver(0, w.gcs[0].command_long_encode(1, 1, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0,
                                                    0, 0, 0))
    (av,) = [m for m in got if m.get_type() == "AUTOPILOT_VERSION"]
    assert av.capabilities == CAPABILITIES
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT

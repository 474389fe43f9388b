"""The modes on the wire: every flight mode has its PX4 custom_mode and its generic number, and the
generic numbers are a fixed table (they do not follow the order of sitl.flight.types.Mode)."""

import numpy as np
import pytest

from sitl import frames, params
from sitl.mav import modes
from sitl.mav.context import Identity
from sitl.mav.link import Link
from sitl.mav.mavlink import mavlink
from sitl.mav.server import Server
from sitl.flight.vehicle import Vehicle
from sitl.flight.types import Mode
from tests.test_realtime import RecordingEndpoint

M = mavlink

GENERIC_WIRE_VALUES = {"READY": 0, "TAKEOFF": 1, "HOLD": 2, "OFFBOARD": 3, "LAND": 4, "RETURN": 5, "PAPER": 6,
                       "MISSION": 7}
"""custom_mode with --autopilot generic, by mode name, as released (docs/protocol.md)."""
PX4_WIRE_VALUES = {"READY": 0x03040000, "TAKEOFF": 0x02040000, "HOLD": 0x03040000, "OFFBOARD": 0x00060000,
                   "LAND": 0x06040000, "RETURN": 0x05040000, "PAPER": 0x00060000, "MISSION": 0x04040000}
"""custom_mode with --autopilot px4 (PX4's px4_custom_mode.h main << 16 | sub << 24; docs/protocol.md)."""


def test_every_flight_mode_has_its_px4_row_and_its_generic_number():
    assert set(modes.PX4_MODES) == set(Mode)
    assert set(modes.GENERIC_MODES) == set(Mode)
    assert {m.name for m in Mode} == set(GENERIC_WIRE_VALUES)


def test_the_generic_wire_values_are_pinned_by_name_not_by_enum_order():
    assert {m.name: v for m, v in modes.GENERIC_MODES.items()} == GENERIC_WIRE_VALUES
    assert len(set(modes.GENERIC_MODES.values())) == len(Mode)


def test_the_px4_wire_values_are_px4s_custom_modes():
    assert {m.name: v for m, v in modes.PX4_MODES.items()} == PX4_WIRE_VALUES
    for mode, custom in modes.PX4_MODES.items():
        main, sub = modes.parts(custom)
        assert modes.custom_mode(main, sub) == custom, mode


@pytest.mark.parametrize("autopilot", [M.MAV_AUTOPILOT_PX4, M.MAV_AUTOPILOT_GENERIC])
def test_server_status_reports_every_mode(autopilot):
    """Server.status (HEARTBEAT, every stream's status) never fails on a mode: each one is reported
    with its table's custom_mode."""
    v = Vehicle(params.with_overrides(params.defaults(), {"ground": 1}), np.random.default_rng(0))
    server = Server(v, Link([RecordingEndpoint()]), Identity(1, 1, autopilot, frames.Home(47, 8, 500)))
    table = modes.PX4_MODES if autopilot == M.MAV_AUTOPILOT_PX4 else modes.GENERIC_MODES
    for mode in Mode:
        v.commander.enter(mode)
        st = server.status()
        assert st.custom_mode == table[mode], mode
        assert st.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

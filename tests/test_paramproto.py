"""The parameter protocol's store (sitl.mav.paramproto.ParamServer on a vehicle): any value in range
is stored and echoed as PX4 does; one that needs a reboot or a restart stays pending, the value in
force unchanged, until PREFLIGHT_REBOOT_SHUTDOWN (reboot) or never in this process (start)."""

import numpy as np

from sitl import params
from sitl.flight.vehicle import Vehicle
from sitl.mav.mavlink import mavlink as M
from sitl.mav.paramproto import ParamServer


def _server():
    v = Vehicle(params.with_overrides(params.defaults(), {"ground": 1}), np.random.default_rng(0))
    sent, said = [], []
    server = ParamServer(v.p, v.pending_params, sent.append, sent.append, lambda sev, text: said.append(text),
                         M.MAVLink(None), v.params_changed)
    return v, server, sent, said


def test_a_reboot_parameter_is_pending_until_the_reboot_and_a_start_parameter_after_it():
    v, server, sent, said = _server()
    server.set(b"BAT1_N_CELLS", 3.0, M.MAV_PARAM_TYPE_REAL32)
    server.set(b"SIM_DT", 0.01, M.MAV_PARAM_TYPE_REAL32)
    server.set(b"SIM_DT", 0.01, M.MAV_PARAM_TYPE_REAL32)
    assert said == ["BAT1_N_CELLS takes effect after reboot", "SIM_DT takes effect at the next start of sitl-quad"]
    assert v.p["bat_n_cells"] == 4 and v.p["dt"] == 0.02, "a pending value is not in force"
    assert v.pending_params == {"bat_n_cells": 3.0, "dt": 0.01}
    assert server.stored(params.BY_MAV_NAME["SIM_DT"]) == 0.01
    v.reboot()
    assert v.p["bat_n_cells"] == 3 and v.p["dt"] == 0.02 and v.pending_params == {"dt": 0.01}


def test_back_to_the_value_in_force_clears_the_pending_one_and_a_bad_value_stays_refused():
    v, server, sent, said = _server()
    server.set(b"BAT1_CAPACITY", 3000.0, M.MAV_PARAM_TYPE_REAL32)
    server.set(b"BAT1_CAPACITY", 5000.0, M.MAV_PARAM_TYPE_REAL32)
    assert v.pending_params == {} and v.p["bat_capacity"] == 5000.0
    server.set(b"BAT1_CAPACITY", 1e9, M.MAV_PARAM_TYPE_REAL32)
    assert v.pending_params == {} and said[-1].startswith("Param rejected: BAT1_CAPACITY")
    assert [m.param_value for m in sent] == [3000.0, 5000.0, 5000.0]

"""The parameter protocol, against the declared table `sitl.params.PARAMS`."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sitl import params as sp
from vehicle_client import MASK_POSITION, MODE_HOLD, f32, mavlink, param_number, protocol

NAMES = [p.mav_name for p in sp.PARAMS]
N = len(NAMES)


def _fetch_all(v, timeout_s: float = 5.0) -> dict[int, object]:
    k0 = v.k
    v.send(v.mav.param_request_list_encode(1, 1))

    def got():
        return {r.msg.param_index for r in v.log if r.k > k0 and r.type == "PARAM_VALUE"}

    v.until_true(lambda: len(got()) >= N, timeout_s, f"{N} PARAM_VALUEs")
    v.step(10)  # anything that trails
    return [r.msg for r in v.log if r.k > k0 and r.type == "PARAM_VALUE"]


def test_param_request_list_is_complete_and_consistent(vehicle):
    v = vehicle
    v.step(2)
    values = _fetch_all(v)
    counts = {pv.param_count for pv in values}
    assert counts == {N}, f"param_count values {counts}, want {{{N}}}"
    by_index: dict[int, object] = {}
    for pv in values:
        assert 0 <= pv.param_index < N, f"index {pv.param_index} out of 0..{N - 1}"
        assert pv.param_index not in by_index, f"index {pv.param_index} sent twice"
        by_index[pv.param_index] = pv
    assert sorted(by_index) == list(range(N))
    names = [by_index[i].param_id for i in range(N)]
    assert sorted(names) == sorted(NAMES), f"missing {set(NAMES) - set(names)}, extra {set(names) - set(NAMES)}"
    for pv in values:
        p = sp.BY_MAV_NAME[pv.param_id]
        want_type = mavlink.MAV_PARAM_TYPE_INT32 if p.integer else mavlink.MAV_PARAM_TYPE_REAL32
        assert pv.param_type == want_type, f"{pv.param_id}: param_type {pv.param_type}"
        assert f32(p.low) <= param_number(pv) <= f32(p.high), f"{pv.param_id} = {param_number(pv)} out of range"
        assert pv.get_srcSystem() == 1 and pv.get_srcComponent() == 1
    value = {pv.param_id: param_number(pv) for pv in values}
    assert value["COM_RC_IN_MODE"] == 4 and value["COM_OBL_RC_ACT"] == 5, value
    assert value["COM_OF_LOSS_T"] == f32(1.0) and value["MIS_TAKEOFF_ALT"] == f32(2.5), value


def test_param_request_read_by_index_and_by_name(vehicle):
    v = vehicle
    v.step(2)
    values = _fetch_all(v)
    index_of = {pv.param_id: pv.param_index for pv in values}
    for name in ("QUAD_M", "SMC_CZ", "MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", NAMES[-1]):
        v.param_read(name, -1)
        pv = v.wait_param(name, 0.1)
        assert pv.param_index == index_of[name] and pv.param_count == N, pv
        assert param_number(pv) == f32(sp.BY_MAV_NAME[name].value)
    for i in (0, 1, N // 2, N - 1):
        k0 = v.k
        v.param_read("", i)
        r = v.until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == i, 0.1, f"PARAM_VALUE #{i}")
        name = [n for n, j in index_of.items() if j == i][0]
        assert r.msg.param_id == name and r.msg.param_count == N
        assert r.k > k0


def test_param_set_is_echoed_and_sticks(vehicle):
    v = vehicle
    v.step(2)
    v.param_set("MIS_TAKEOFF_ALT", 1.5)
    pv = v.wait_param("MIS_TAKEOFF_ALT", 0.1)
    assert pv.param_value == f32(1.5) and pv.param_count == N and pv.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    v.param_read("MIS_TAKEOFF_ALT")
    assert v.wait_param("MIS_TAKEOFF_ALT", 0.1).param_value == f32(1.5)
    values = _fetch_all(v)
    assert [pv.param_value for pv in values if pv.param_id == "MIS_TAKEOFF_ALT"] == [f32(1.5)]
    assert {pv.param_count for pv in values} == {N}


BAD_VALUES = [
    ("MIS_TAKEOFF_ALT", 1000.0),
    ("MIS_TAKEOFF_ALT", -1.0),
    ("MIS_TAKEOFF_ALT", math.nan),
    ("MIS_TAKEOFF_ALT", math.inf),
    ("SMC_CZ", -math.inf),
    ("QUAD_M", 0.0),
    ("COM_OBL_RC_ACT", 4.5),  # a C-cast (REAL32) client's non-whole number
    ("COM_OBL_RC_ACT", 9.0),
    ("COM_OF_LOSS_T", 61.0),
    ("BAT1_N_CELLS", 15.0),  # a reboot-only parameter out of range stays refused
    ("SIM_DT", math.nan),
]


@pytest.mark.parametrize("name,value", BAD_VALUES)
def test_param_set_rejected_echoes_current_value_and_says_why(vehicle, name, value):
    v = vehicle
    v.step(2)
    k0 = v.k
    v.param_set(name, value)
    v.step(1)
    pvs = [r.msg for r in v.log if r.k > k0 and r.type == "PARAM_VALUE" and r.msg.param_id == name]
    assert pvs, f"PARAM_SET {name}={value} not echoed in the next period"
    assert param_number(pvs[0]) == f32(sp.BY_MAV_NAME[name].value), \
        f"rejected PARAM_SET {name}={value} echoed {param_number(pvs[0])}, not the current value"
    v.step(2)
    assert v.texts(k0), f"no STATUSTEXT saying why {name}={value} was refused"
    v.param_read(name)
    assert param_number(v.wait_param(name, 0.1)) == f32(sp.BY_MAV_NAME[name].value)


def _cells(v, since_k: int) -> int:
    """The cells of the first BATTERY_STATUS after period since_k (UINT16_MAX marks no cell)."""
    r = v.until(lambda m: m.get_type() == "BATTERY_STATUS", 3.0, "BATTERY_STATUS")
    while r.k <= since_k:
        r = v.until(lambda m: m.get_type() == "BATTERY_STATUS", 3.0, "BATTERY_STATUS")
    return sum(1 for c in r.msg.voltages if c != 0xFFFF)


def test_reboot_parameter_is_stored_echoed_and_applied_at_reboot(vehicle):
    """As PX4: BAT1_N_CELLS (reboot required) is stored and echoed at once, read back as stored,
    one STATUSTEXT (INFO) says when it applies, the battery keeps its 4 cells until
    PREFLIGHT_REBOOT_SHUTDOWN, then has 3."""
    v = vehicle
    v.step(2)
    k0 = v.k
    v.param_set("BAT1_N_CELLS", 3)
    echoed = v.wait_param("BAT1_N_CELLS", 0.2)
    assert param_number(echoed) == 3, f"PARAM_SET BAT1_N_CELLS=3 echoed {param_number(echoed)}"
    v.param_set("BAT1_N_CELLS", 3)  # QGC retries: no second notice
    assert param_number(v.wait_param("BAT1_N_CELLS", 0.2)) == 3  # the retry's echo
    v.param_read("BAT1_N_CELLS")
    assert param_number(v.wait_param("BAT1_N_CELLS", 0.2)) == 3
    v.step(10)
    notices = [t for t in v.texts(k0) if "BAT1_N_CELLS" in t]
    assert notices == ["BAT1_N_CELLS takes effect after reboot"], v.texts(k0)
    info = [r.msg for r in v.of_type("STATUSTEXT", k0) if "BAT1_N_CELLS" in r.msg.text]
    assert info[0].severity == mavlink.MAV_SEVERITY_INFO
    assert _cells(v, v.k) == 4, "the battery changed before the reboot"
    assert v.ack(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    k1 = v.k
    assert _cells(v, k1) == 3, "BAT1_N_CELLS=3 not in force after the reboot"
    v.param_read("BAT1_N_CELLS")
    assert param_number(v.wait_param("BAT1_N_CELLS", 0.2)) == 3


def test_start_parameter_is_stored_and_kept_pending_across_reboot(vehicle):
    """SIM_DT (the process's period) is stored and echoed; it says it applies at the next start,
    and a reboot neither applies it nor loses it: the periods stay 20 ms."""
    v = vehicle
    v.step(2)
    k0 = v.k
    v.param_set("SIM_DT", 0.01)
    assert v.wait_param("SIM_DT", 0.2).param_value == f32(0.01)
    assert v.ack(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    v.param_read("SIM_DT")
    assert v.wait_param("SIM_DT", 0.2).param_value == f32(0.01)
    assert "SIM_DT takes effect at the next start of sitl-quad" in v.texts(k0)
    v.step(5)
    t0 = v.of_type("ATTITUDE")[-1].msg.time_boot_ms
    v.step(50)
    t1 = v.of_type("ATTITUDE")[-1].msg.time_boot_ms
    assert abs((t1 - t0) - 1000) <= 40, f"50 periods took {t1 - t0} ms of vehicle time, want 1000 (T = 20 ms)"


def test_param_set_unknown_name_creates_nothing(vehicle):
    v = vehicle
    v.step(2)
    k0 = v.k
    v.param_set("NO_SUCH_PARAM", 3.0)
    v.step(3)
    assert not [r for r in v.log if r.k > k0 and r.type == "PARAM_VALUE" and r.msg.param_id == "NO_SUCH_PARAM"]
    v.param_read("NO_SUCH_PARAM")
    v.step(3)
    assert not [r for r in v.log if r.k > k0 and r.type == "PARAM_VALUE" and r.msg.param_id == "NO_SUCH_PARAM"]
    v.param_read("QUAD_M")
    assert v.wait_param("QUAD_M", 0.1).param_count == N


def test_mis_takeoff_alt_changes_the_takeoff_height(vehicle):
    """MAVSDK style: set MIS_TAKEOFF_ALT, arm, NAV_TAKEOFF with all NaN -> climbs to MIS_TAKEOFF_ALT."""
    v = vehicle
    v.step(2)
    v.set_param_checked("MIS_TAKEOFF_ALT", 1.2)
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    nan = math.nan
    assert v.ack(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_mode(MODE_HOLD, 15.0)
    v.advance(4.0)
    z = [r.msg.z for r in v.of_type("LOCAL_POSITION_NED")[-50:]]
    assert all(abs(zz + 1.2) < 0.1 for zz in z), f"hover z {min(z):.3f}..{max(z):.3f}, want -1.2 (MIS_TAKEOFF_ALT)"


def _offboard_step_response(start_vehicle, gain: float) -> list[float]:
    v = start_vehicle("--seed", "3")
    v.step(2)
    v.takeoff_to(0.8)
    stream = v.enter_offboard(0.0, 0.0, -0.8)
    v.advance(2.0)
    v.set_param_checked("SMC_CZ", gain)
    stream.active = False
    v.stop_periodic()
    v.stream_setpoints(0.0, 0.0, -1.8, mask=MASK_POSITION)
    k0 = v.k
    v.advance(2.0)
    return [r.msg.z for r in v.log if r.k > k0 and r.type == "LOCAL_POSITION_NED"]


def test_changed_smc_gain_takes_effect_in_flight(start_vehicle):
    """Same seed, same inputs; one run raises SMC_CZ (altitude surface slope) in offboard flight:
    the climb after the step in altitude setpoint must differ."""
    base = _offboard_step_response(start_vehicle, 1.0)
    stiff = _offboard_step_response(start_vehicle, 3.0)
    assert len(base) == len(stiff) and base
    diff = max(abs(a - b) for a, b in zip(base, stiff))
    assert diff > 0.05, f"SMC_CZ 1 -> 3 changed the altitude response by only {diff:.4f} m"
    # the stiffer altitude loop climbs faster
    assert stiff[len(stiff) // 2] < base[len(base) // 2], (stiff[len(stiff) // 2], base[len(base) // 2])


def test_param_flag_and_config_file_override_defaults(start_vehicle, tmp_path: Path):
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text("COM_OF_LOSS_T = 2.0\nMPC_LAND_SPEED = 0.7\n")
    v = start_vehicle("--param", "MIS_TAKEOFF_ALT=1.7", "--config", str(cfg))
    v.step(2)
    for name, want in (("MIS_TAKEOFF_ALT", 1.7), ("COM_OF_LOSS_T", 2.0), ("MPC_LAND_SPEED", 0.7),
                       ("QUAD_M", sp.BY_MAV_NAME["QUAD_M"].value)):
        v.param_read(name)
        assert param_number(v.wait_param(name, 0.1)) == f32(want), name


def test_custom_mode_helpers_match_protocol():
    # guard for the tests themselves: the PX4 encoding they rely on
    assert protocol.px4_custom_mode(6) == 0x00060000
    assert protocol.px4_custom_mode(4, 3) == 0x03040000

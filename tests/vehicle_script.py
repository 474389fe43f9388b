"""One vehicle driven through every command, mode and failsafe, and its per-period trace.

The flight is a generator (`flight`): it issues commands the way sitl/mav/commands.py does (the
Vehicle's public methods, paper frame) and yields once per control period; a driver steps the
vehicle (a single `Vehicle.advance()` or a whole `Fleet.step()`) between two yields. `gcs` says
whether a ground station's HEARTBEAT arrives (once per simulated second), as the wire would.

No sockets, no clock: simulated time only, so the same seed gives the same flight bit for bit
(tests/test_vehicle_golden.py pins it; tests/test_fleet_twins.py flies it in a fleet too).
"""

from __future__ import annotations

import math
from typing import Callable, Iterator

import numpy as np

from sitl import mission, params, scenarios

from sitl.flight.vehicle import Vehicle

from sitl.flight.types import Mode, Refused, Setpoint

HEARTBEAT_PERIODS = 50
"""A ground-station HEARTBEAT every this many periods (1 Hz at T = 0.02 s)."""

MODE_CODES = {"READY": 0, "TAKEOFF": 1, "HOLD": 2, "OFFBOARD": 3, "LAND": 4, "RETURN": 5, "PAPER": 6,
              "MISSION": 7}
"""Each mode's number in the trace, by its name (the trace does not depend on the enum's order)."""
LEG_CODES = {"climb": 0, "home": 1}
STATE_CODES = {s.value: i for i, s in enumerate(mission.State)}

FAILSAFE_TEXTS = ("Failsafe: offboard setpoints lost", "Failsafe: data link lost", "Data link regained",
                  "Low battery", "Battery critical", "Battery emergency", "Crash", "Rebooted",
                  "Landed, disarmed", "Takeoff complete", "Arming denied: battery", "Arming denied: crashed")
"""Texts the flight must have produced: every failsafe and the transitions that end a mode."""


def flight_params(**over) -> dict[str, float]:
    """sitl-quad's parameters (T = 0.02 s, the ground plane) with the failsafes switched on:
    link loss returns, a low battery returns at critical and lands at emergency, offboard loss lands."""
    return params.with_overrides(params.defaults(), {
        "dt": 0.02, "ground": 1, "noise_acc": 0.05, "dll_act": 2, "dl_loss_t": 3.0, "bat_act": 3,
        "obl_act": 4, **over})


class Pilot:
    """What a ground station does around the vehicle: heartbeats while `gcs` is on."""

    def __init__(self, v: Vehicle):
        self.v = v
        self.gcs = True
        self.period = 0
        self.refused: list[tuple[int, str]] = []

    def tick(self) -> None:
        """Once per period, before the vehicle's step."""
        if self.gcs and self.period % HEARTBEAT_PERIODS == 0:
            self.v.gcs_heartbeat()
        self.period += 1

    def expect_refused(self, command: Callable[[], None], starts: str) -> None:
        try:
            command()
        except Refused as why:
            if not str(why).startswith(starts):
                raise AssertionError(f"refused for another reason: {why}") from None
            self.refused.append((self.period, str(why)))
            self.v.say(4, str(why))  # as commands.execute does with a refusal
            return
        raise AssertionError(f"not refused: expected {starts!r}")


def wait(periods: int) -> Iterator[None]:
    for _ in range(periods):
        yield


def until(what: str, cond: Callable[[], bool], limit_s: float, dt: float = 0.02) -> Iterator[None]:
    """Yield periods until cond() holds; AssertionError naming `what` after limit_s of simulated time."""
    for _ in range(int(round(limit_s / dt))):
        if cond():
            return
        yield
    raise AssertionError(f"not reached within {limit_s} s: {what}")


def _mission_plan() -> mission.Plan:
    """Takeoff, a square leg flown twice (DO_JUMP repeat 1), a speed change, a loiter, then return."""
    K = mission.Kind
    items = [
        mission.Item(K.TAKEOFF, np.array([0.0, 0.0, 2.0])),
        mission.Item(K.WAYPOINT, np.array([3.0, 0.0, 2.0]), radius_m=0.5),
        mission.Item(K.CHANGE_SPEED, speed_m_s=1.5),
        mission.Item(K.WAYPOINT, np.array([3.0, 3.0, 2.5]), psi_rad=0.5, radius_m=0.5),
        mission.Item(K.JUMP, jump_to=1, repeat=1),
        mission.Item(K.LOITER_TIME, np.array([0.0, 3.0, 2.0]), radius_m=0.5, hold_s=1.0),
        mission.Item(K.RETURN),
    ]
    return mission.check_plan(items)


def flight(v: Vehicle, pilot: Pilot) -> Iterator[None]:
    """The whole flight; one yield per control period. Asserts that each stage is reached."""
    dt = v.p["dt"]

    def on(what, cond, limit_s):
        return until(what, cond, limit_s, dt)

    yield from wait(10)
    # refusals on the ground, then arm (READY -> HOLD), take off, hold
    assert v.mode is Mode.READY
    pilot.expect_refused(v.land, "Land denied: disarmed")
    pilot.expect_refused(v.offboard, "Offboard denied: no setpoint")
    pilot.expect_refused(v.start_mission, "Mission denied: no mission loaded")
    pilot.expect_refused(lambda: v.takeoff(200.0), "Takeoff denied: altitude")
    v.arm()
    assert v.mode is Mode.HOLD and v.landed
    yield from wait(25)
    v.takeoff(2.0)
    assert v.mode is Mode.TAKEOFF
    yield from on("takeoff complete", lambda: v.mode is Mode.HOLD, 10.0)
    pilot.expect_refused(v.reboot, "Reboot denied: armed")
    pilot.expect_refused(v.disarm, "Disarming denied: not landed")
    pilot.expect_refused(lambda: v.set_mission_current(3), "Mission item 3 not in the mission")
    yield from wait(50)
    # offboard: position setpoints, then velocity with a yaw rate, then the stream stops (loss: land)
    sp = Setpoint(np.array([1.0, -1.0, 2.5]), np.full(3, np.nan), psi_rad=0.3)
    v.setpoint(sp)
    v.offboard()
    assert v.mode is Mode.OFFBOARD
    for _ in range(150):
        v.setpoint(sp)
        yield
    vel = Setpoint(np.full(3, np.nan), np.array([0.5, 0.2, 0.0]), psi_rate_rad_s=0.2)
    for _ in range(100):
        v.setpoint(vel)
        yield
    yield from on("offboard loss: land", lambda: v.mode is Mode.LAND, 2.0)
    yield from wait(40)
    # HOLD in the middle of the landing, a reposition, then LAND to touchdown
    v.hold()
    assert v.mode is Mode.HOLD
    yield from wait(50)
    v.reposition(np.array([0.5, 0.5, 1.5]), None)
    yield from wait(150)
    v.land()
    assert v.mode is Mode.LAND
    yield from on("landed, disarmed", lambda: not v.armed, 15.0)
    assert v.mode is Mode.READY
    yield from wait(20)
    # the mission (takeoff, DO_JUMP, CHANGE_SPEED, LOITER_TIME, RETURN -> LAND -> disarmed)
    v.load_mission(_mission_plan())
    v.start_mission()
    assert v.mode is Mode.MISSION and not v.armed
    yield from wait(10)
    v.arm()
    yield from on("mission's return", lambda: v.mode is Mode.RETURN, 80.0)
    assert [r.seq for r in v.mission.reached] == [0, 1, 2, 3, 1, 2, 3, 5, 6], v.mission.reached
    yield from on("return's landing", lambda: v.mode is Mode.LAND, 30.0)
    yield from on("landed after the return", lambda: not v.armed, 15.0)
    yield from wait(20)
    # RETURN on command, interrupted by HOLD, then resumed
    v.arm()
    v.takeoff(None)
    yield from wait(100)
    v.reposition(np.array([2.0, -2.0, 3.0]), 1.0)
    yield from wait(150)
    v.return_home()
    assert v.mode is Mode.RETURN
    yield from wait(60)
    v.hold()
    assert v.mode is Mode.HOLD
    yield from wait(50)
    v.return_home()
    yield from on("commanded return lands", lambda: v.mode is Mode.LAND, 30.0)
    yield from on("landed after the commanded return", lambda: not v.armed, 15.0)
    yield from wait(20)
    # data link lost in flight: return (NAV_DLL_ACT 2); regained on the next heartbeat
    v.arm()
    v.takeoff(1.5)
    yield from on("takeoff before the link loss", lambda: v.mode is Mode.HOLD, 10.0)
    v.reposition(np.array([-1.0, 1.0, 1.5]), None)
    pilot.gcs = False
    yield from on("link loss: return", lambda: v.mode is Mode.RETURN and v.failsafe.gcs_lost, 6.0)
    yield from wait(60)
    pilot.gcs = True
    yield from on("link regained", lambda: not v.failsafe.gcs_lost, 2.0)
    yield from on("landed after the link loss", lambda: not v.armed, 30.0)
    yield from wait(20)
    # the battery drains fast: LOW warns, CRITICAL returns, EMERGENCY lands; arming is then refused
    v.arm()
    v.takeoff(3.0)
    yield from on("takeoff before the battery", lambda: v.mode is Mode.HOLD, 10.0)
    v.reposition(np.array([4.0, 0.0, 3.0]), None)
    v.p["bat_drain_mult"] = 100.0
    v.params_changed()
    yield from on("battery low", lambda: v.battery_warning >= 1, 30.0)
    assert v.mode is Mode.HOLD
    yield from on("nearly critical", lambda: v.battery_reading.remaining < 0.075, 30.0)
    v.p["bat_drain_mult"] = 10.0  # slower from here: the return flies a while before the emergency
    v.params_changed()
    yield from on("battery critical: return", lambda: v.mode is Mode.RETURN, 30.0)
    yield from on("battery emergency: land", lambda: v.mode is Mode.LAND, 60.0)
    yield from on("landed on an empty battery", lambda: not v.armed, 30.0)
    pilot.expect_refused(v.arm, "Arming denied: battery")
    yield from wait(20)
    # a reboot gives a full battery; the gains are made to diverge in flight: a crash; reboot again
    v.p["bat_drain_mult"] = 1.0
    v.params_changed()
    v.reboot()
    v.params_changed()
    yield from wait(10)
    v.arm()
    v.takeoff(2.0)
    yield from on("takeoff before the crash", lambda: v.mode is Mode.HOLD, 10.0)
    saved = {key: v.p[key] for key in CRASH_GAINS}
    v.p.update(CRASH_GAINS)
    v.params_changed()
    yield from on("crash", lambda: v.crashed is not None, 30.0)
    assert not v.armed and v.mode is Mode.READY
    yield from wait(10)
    pilot.expect_refused(v.arm, "Arming denied: crashed")
    v.p.update(saved)
    v.params_changed()
    v.reboot()
    v.params_changed()
    assert v.crashed is None
    yield from wait(10)
    v.arm()
    v.takeoff(1.0)
    yield from on("flies again after the reboot", lambda: v.mode is Mode.HOLD, 10.0)
    v.land()
    yield from on("last landing", lambda: not v.armed, 15.0)
    yield from wait(10)


CRASH_GAINS = {"c3": 0.03, "c7": 0.03}
"""Live gains that make the attitude loop diverge at T = 0.02 s within a few periods (a crash, not an exception)."""


# ----- the trace -----------------------------------------------------------------------------------
FLOAT_GROUPS = ("time", "truth", "estimate", "filter", "measurement", "control", "reference", "target",
                "battery")
INT_FIELDS = ("mode", "armed", "warning", "crashed", "fault", "offboard_lost", "gcs_lost", "landed",
              "on_ground", "return_leg", "mission_current", "mission_state", "reached", "messages")


def floats(v: Vehicle) -> dict[str, np.ndarray]:
    """This period's numbers by group, float64 (after the step: the state is the next period's)."""
    s, smp = v.state, v.last_sample
    load = v.battery_load if v.battery_load is not None else (math.nan, math.nan)
    bat = v.battery
    reading = v.battery_reading
    tg = v.target
    return {
        "time": np.array([v.t, v.last_sample_t]),
        "truth": np.concatenate([s.x, smp.truth, smp.truth_acc]),
        "estimate": np.concatenate([smp.est, s.xh.ravel(), s.P.ravel(), v.estimate]),
        "filter": np.concatenate([smp.nu, smp.S, smp.q, smp.r, s.ad.ravel()]),
        "measurement": np.array(smp.y, dtype=float),  # a copy: the sample is valid until the next period
        "control": np.concatenate([smp.u, smp.s, s.omega, s.acc_cmd]),
        "reference": np.concatenate([v.ref.pos, v.ref.vel, v.ref.acc]),
        "target": np.concatenate([tg.pos_m, [tg.psi_rad, tg.speed_m_s, v.nav.touchdown_s]]),
        "battery": np.array([bat.charge_c, bat.energy_j, load[0], load[1], reading.voltage_v, reading.current_a,
                             reading.remaining]),
    }


def ints(v: Vehicle, messages: int) -> dict[str, int]:
    """This period's discrete state (mode by name, MODE_CODES)."""
    return {
        "mode": MODE_CODES[v.mode.name], "armed": int(v.armed), "warning": int(v.battery.warning),
        "crashed": int(v.crashed is not None), "fault": int(v.controller_fault), "offboard_lost": int(v.failsafe.offboard_lost),
        "gcs_lost": int(v.failsafe.gcs_lost), "landed": int(v.landed), "on_ground": int(v.on_ground),
        "return_leg": LEG_CODES[v.nav.return_leg.value], "mission_current": v.mission.current,
        "mission_state": STATE_CODES[v.mission.state.value], "reached": len(v.mission.reached), "messages": messages,
    }


class Recorder:
    """Per period: the float groups and the discrete fields; the texts said, with their period."""

    def __init__(self, v: Vehicle):
        self.v = v
        self.rows: list[dict[str, np.ndarray]] = []
        self.discrete: list[dict[str, int]] = []
        self.texts: list[tuple[int, int, str]] = []

    def record(self) -> None:
        k = len(self.rows)
        while self.v.messages:
            severity, text = self.v.messages.popleft()
            self.texts.append((k, severity, text))
        self.rows.append(floats(self.v))
        self.discrete.append(ints(self.v, len(self.texts)))

    def group(self, name: str) -> np.ndarray:
        """(periods, width) of one float group."""
        return np.stack([row[name] for row in self.rows])

    def column(self, name: str) -> np.ndarray:
        return np.array([row[name] for row in self.discrete], dtype=np.int64)


def fly_paper(name: str, seed: int, seconds: float) -> Recorder:
    """A paper scenario (`sitl-quad --paper NAME`: PAPER mode, its noise and filter) for `seconds`."""
    p = scenarios.scenario_params(flight_params(), scenarios.SCENARIOS[name])
    v = Vehicle(p, np.random.default_rng(seed), paper=name)
    rec = Recorder(v)
    for _ in range(int(round(seconds / p["dt"]))):
        v.advance()
        rec.record()
    return rec


def fly_single(seed: int, periods: int | None = None, **over) -> tuple[Recorder, Pilot]:
    """The flight on one Vehicle, advanced by itself: whole, or its first `periods`."""
    v = Vehicle(flight_params(**over), np.random.default_rng(seed))
    pilot, rec = Pilot(v), Recorder(v)
    for _ in flight(v, pilot):
        if periods is not None and len(rec.rows) >= periods:
            break
        pilot.tick()
        v.advance()
        rec.record()
    return rec, pilot

"""The vehicle: the facade sitl.mav uses over the commander (arming, modes), the navigator (targets),
the failsafes and position control, on its row of a fleet (sitl.flight.rows). A vehicle made on
its own is a fleet of one; `fleet_of` makes n that step together.

Paper frame (x North, y West, z Up; m, rad, s) and simulated time; the MAVLink handlers convert
frames before they call in. No I/O, no clock: a driver calls `advance()` (or `Fleet.step()`)
once per control period. Commands raise `Refused` with the reason. Failsafe actions never raise:
an action that makes no sense in the arming state (land while disarmed) is a no-op.
"""

from __future__ import annotations

import logging
import math
import operator
from collections import deque
from typing import Sequence

import numpy as np

from sitl import battery, loop, params, plant, scenarios, sensors, smc
from sitl.flight import failsafe
from sitl.flight.commander import Commander
from sitl.flight.envelope import ENVELOPE_POS_M, envelope_breach
from sitl.flight.navigator import Navigator
from sitl.flight.position import PositionControl
from sitl.flight.rows import IDLE, RESTING, Fleet, Row
from sitl.flight.types import (ARRIVED_M, GROUND_REF_M, LANDED_ALT_M, LANDED_SPEED_M_S, MAX_QUEUED_TEXTS,
                               NOTICE_INTERVAL_S, Mode, Refused, Setpoint)

log = logging.getLogger(__name__)
_noise_key = operator.itemgetter("noise_pos", "noise_ang", "noise_acc")
_FLYING = (Mode.TAKEOFF, Mode.LAND, Mode.MISSION, Mode.RETURN)
"""The modes in which the navigator makes progress."""


def _commander(name: str) -> property:
    """The commander's command `name`, as the vehicle's own (v.arm() is v.commander.arm())."""
    return property(lambda self: getattr(self.commander, name), doc=getattr(Commander, name).__doc__)


class Vehicle(Row):
    """One simulated vehicle. p: the live parameter mapping (symbols of sitl.params), shared with
    the parameter protocol; a change takes effect at the next period after `params_changed()`.
    rng: its random generator. fleet: the rows it steps in (None: a fleet of one of its own)."""

    def __init__(self, p: dict[str, float], rng: np.random.Generator, paper: str | None = None,
                 fleet: Fleet | None = None):
        self.p, self.rng = p, rng
        fleet = Fleet(1, p["dt"]) if fleet is None else fleet
        super().__init__(fleet, fleet.attach(self))
        self._ref_rows = (fleet.ref_pos[self.index], fleet.ref_vel[self.index], fleet.ref_acc[self.index])
        """Views of this vehicle's reference rows in the fleet (PositionControl.idle_in_rows)."""
        self.messages: deque[tuple[int, str]] = deque(maxlen=MAX_QUEUED_TEXTS)
        """(MAV_SEVERITY, text) waiting to go out as STATUSTEXT."""
        self._noticed_at: dict[str, float] = {}
        self._noise_params: tuple[tuple | None, sensors.NoiseModel | None] = (None, None)
        self.paper: scenarios.Scenario | None = None
        self.pending_params: dict[str, float] = {}
        """Stored parameter values not yet in force (symbol -> value): they apply at reboot, or
        (params.Applies.START) at the next start of sitl-quad."""
        self.commander, self.nav = Commander(self), Navigator()
        self.boots = 0
        """Reboots so far (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN): a flight log from boot starts a new file."""
        self._reset()
        if paper is not None:
            self.start_paper(scenarios.SCENARIOS[paper])

    def _reset(self) -> None:
        """At rest at home, disarmed, filter restarted; simulated time goes on."""
        self.state = loop.initial_state(self.p)
        self.forget_sample()
        self.commander.reset()
        self.nav.reset()
        self.position = PositionControl()
        self.period_noise = self.noise()
        """The noise of the period prepare() prepared last (sitl.sensors.NoiseModel)."""
        self.last_setpoint: Setpoint | None = None
        self.last_setpoint_t: float | None = None
        """Simulated time (s) of the last valid offboard setpoint, None before the first."""
        self.failsafe = failsafe.FailsafeState()
        self.battery = battery.BatteryState()
        """A reboot puts in a full battery, as a restarted PX4 SITL."""
        self.params_changed()

    # ----- what the wire reports ------------------------------------------------------------------
    armed = property(lambda self: self.commander.armed)
    mode = property(lambda self: self.commander.mode)
    crashed = property(lambda self: self.commander.crashed, doc="Why the vehicle crashed, None while it has not.")
    terminated = property(lambda self: self.commander.terminated, doc="Why the flight was terminated, or None.")
    mission = property(lambda self: self.nav.mission, doc="The loaded mission (sitl.mission.Executor).")
    target = property(lambda self: self.nav.target, doc="Where the current mode wants the vehicle.")
    ref = property(lambda self: self.position.ref, doc="This period's controller reference (smc.Reference).")

    # ----- commands: the commander's (each raises Refused with the reason) ------------------------
    arm = _commander("arm")
    disarm = _commander("disarm")
    takeoff = _commander("takeoff")
    hold = _commander("hold")
    land = _commander("land")
    return_home = _commander("return_home")
    offboard = _commander("offboard")
    start_mission = _commander("start_mission")
    load_mission = _commander("load_mission")
    set_mission_current = _commander("set_mission_current")
    reposition = _commander("reposition")

    @property
    def estimate(self) -> np.ndarray:
        """The filter's estimate (12,) in the plant-state layout (last x(k|k))."""
        return loop.estimate_vector(self.state.xh)

    @property
    def on_ground(self) -> bool:
        """The estimate rests on the ground: low and not moving vertically."""
        z_m, vz_m_s = self.state.xh[2].tolist()
        return z_m < LANDED_ALT_M and abs(vz_m_s) < LANDED_SPEED_M_S

    @property
    def landed(self) -> bool:
        """On the ground as far as the vehicle knows, or disarmed. Armed on the ground with the
        reference on the ground (before a takeoff) counts as landed, as PX4's land detector has it
        (MAVSDK's in_air() is false then); in LAND only the touchdown does."""
        if not self.armed:
            return True
        if self.mode in (Mode.TAKEOFF, Mode.RETURN, Mode.PAPER):
            return False
        if self.mode == Mode.LAND or self.nav.mission_landing(self.mode):
            return self.on_ground
        return bool(self.ref.pos[2] <= GROUND_REF_M and self.state.xh[2, 0] < GROUND_REF_M + ARRIVED_M)

    @property
    def battery_reading(self) -> battery.Reading:
        """The battery's reading after the last period (unloaded before the first)."""
        return battery.reading_after(self.battery, self.battery_load, self.p)

    def truth_accelerations(self) -> np.ndarray:
        """The true accelerations (6,) at the last sample: Eqs. 1-2 on the truth, with the
        command the rotors delivered (m/s^2, rad/s^2; the process noise not included)."""
        s = self.last_sample
        if s is None:
            return np.zeros(6)
        if s.truth_acc is not None:
            return s.truth_acc
        delivered, omega = plant.applied_input(s.u, self.p)
        return plant.accelerations(s.truth, delivered, omega, self.p)

    def say(self, severity: int, text: str) -> None:
        self.messages.append((severity, text))
        log.info("%s", text)

    def notice(self, cause: str, severity: int, text: str) -> None:
        """say() at most once per NOTICE_INTERVAL_S of simulated time for one cause."""
        last = self._noticed_at.get(cause)
        if last is not None and self.t - last < NOTICE_INTERVAL_S:
            return
        self._noticed_at[cause] = self.t
        self.say(severity, text)

    def reboot(self) -> None:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: back at home, disarmed, the filter and any crash,
        termination or controller fault cleared, as a restarted PX4 SITL (parameters are kept, and
        the stored ones that apply at reboot come into force; simulated time goes on)."""
        if self.armed:
            raise Refused("Reboot denied: armed")
        params.apply_at_reboot(self.p, self.pending_params)
        self.boots += 1
        self._reset()
        self.paper = None
        self.say(6, "Rebooted: at home, disarmed")

    def setpoint(self, sp: Setpoint) -> None:
        """An offboard setpoint (paper frame, finite, checked by the caller). Every one is proof
        of life; it moves the target only in OFFBOARD (the last one is kept for when OFFBOARD
        starts)."""
        self.last_setpoint, self.last_setpoint_t = sp, self.t
        self.failsafe.offboard_lost = False

    def setpoint_fresh(self) -> bool:
        """A valid setpoint arrived within COM_OF_LOSS_T of simulated time (at least one period)."""
        if self.last_setpoint_t is None:
            return False
        return self.t - self.last_setpoint_t <= max(self.p["of_loss_t"], self.p["dt"]) + 1e-9

    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT arrived now."""
        if self.failsafe.gcs_lost:
            self.say(6, "Data link regained")
        self.failsafe.gcs_heartbeat_t, self.failsafe.gcs_lost = self.t, False

    def start_paper(self, scenario: scenarios.Scenario) -> None:
        """Section 4 live: armed, the fixed reference, the scenario's noise (from t = 10 s)."""
        self.paper = scenario
        self.commander.start_paper()
        self.position.ref = smc.hold(np.array(scenario.ref_pos))

    def params_changed(self) -> None:
        """The parameters changed (PARAM_SET, reboot): this vehicle's row is rebuilt before the next step."""
        self.fleet.params_changed(self.index)

    # ----- one control period ---------------------------------------------------------------------
    def noise(self) -> sensors.NoiseModel:
        """The noise of the period at self.t: the paper scenario's at that time (qstep switches its
        process noise on mid-run), else SIM_NOISE_POS / _ANG / _ACC from the start."""
        if self.paper is not None:
            return scenarios.noise_at(self.paper, self.t)
        key = _noise_key(self.p)
        if key != self._noise_params[0]:  # the same object while the parameters are unchanged
            self._noise_params = (key, sensors.NoiseModel(*key, 0.0))
        return self._noise_params[1]

    def advance(self) -> loop.Sample:
        """One control period of a vehicle made on its own (a fleet of one): Fleet.step."""
        if self.fleet.n != 1:
            raise RuntimeError("a vehicle of a fleet advances with its fleet (Fleet.step)")
        self.fleet.step()
        return self.last_sample

    def prepare(self) -> int:
        """The mode logic before a period's step: failsafes, navigation, this period's reference
        (self.ref) and noise (self.period_noise). Run for every vehicle of a fleet every period
        (but see RESTING): the commander's state is read from it directly (before each detector,
        after the last action), not through the properties. Returns IDLE when the vehicle is
        disarmed (not in PAPER) after it: its reference is then the estimate's position and
        heading at rest, which the fleet writes into its rows for all such vehicles at once
        (PositionControl.idle_in_rows); RESTING when, besides, nothing else ran (no detector,
        no navigation, the noise unchanged); else 0."""
        commander = self.commander
        if commander.mode is not Mode.PAPER:
            resting = self.paper is None and commander.mode not in _FLYING
            if not failsafe.quiet(self, commander.mode, commander.armed):
                resting = False
                for detect in failsafe.DETECTORS:
                    trigger = detect(self, commander.mode, commander.armed)
                    if trigger is not None:
                        done = "" if trigger.action is None else f", {commander.act(trigger.action)}"
                        if trigger.inside is not None:
                            self.nav.keep_inside(*trigger.inside)
                        self.say(trigger.severity, trigger.text + done)
            if commander.mode in _FLYING:
                commander.navigate()
            if not commander.armed:
                self.position.idle_in_rows(self._ref_rows, self.fleet)
                noise = self.noise()
                resting = resting and noise is self.period_noise
                self.period_noise = noise
                return RESTING if resting else IDLE
            self._position(commander.mode)
        self.period_noise = self.noise()
        return 0

    def check_envelope(self) -> None:
        """Crash when the state has left the flight envelope: motors off, disarmed, the wreck at
        rest on the ground below the last finite position inside the envelope; the filter
        restarted there so that everything reported stays finite."""
        cause = envelope_breach(self.state.x)
        if cause is None:
            return
        last_x = self.last_sample.truth
        where = np.clip(np.where(np.isfinite(last_x[0:2]), last_x[0:2], 0.0), -ENVELOPE_POS_M, ENVELOPE_POS_M)
        psi = float(last_x[5]) if math.isfinite(last_x[5]) else 0.0
        wreck = np.zeros(12)
        wreck[0:2], wreck[5] = where, math.remainder(psi, 2.0 * math.pi)
        xh, P = loop.initial_state(self.p, x0=wreck)[2:4]
        xh[:, 0] = wreck[plant.DOF_POS]
        self.state = self.state._replace(x=wreck, xh=xh, P=P, acc_cmd=np.zeros(6), omega=np.zeros(4))
        self.commander.crash(cause)
        self.paper = None
        self.position.ref = smc.hold(wreck[plant.DOF_POS])
        self.say(2, f"Crash: {cause}; motors off. Reboot to restart")

    # ----- the modes' parts -----------------------------------------------------------------------
    def _position(self, mode: Mode) -> None:
        """This period's reference from the target while armed (sitl.flight.position; disarmed,
        the fleet writes it: PositionControl.idle_in_rows)."""
        if mode is Mode.OFFBOARD and self.last_setpoint is not None:
            self.nav.target = self.position.follow(self.last_setpoint, self.p)
        else:
            mission = mode is Mode.MISSION
            self.position.update(self.nav.target, mode, mission,
                                 mode is Mode.LAND or (mission and self.nav.mission_landing(mode)), self.p)


def fleet_of(ps: Sequence[dict], rngs: Sequence[np.random.Generator],
             papers: Sequence[str | None] | None = None) -> Fleet:
    """n vehicles (each its parameter mapping, generator and paper scenario or None) as one fleet
    (all with the same control period); `fleet.vehicles[i]` is vehicle i."""
    if len(ps) < 1 or len(rngs) != len(ps):
        raise ValueError(f"a fleet needs one parameter mapping and one generator per vehicle, "
                         f"got {len(ps)} and {len(rngs)}")
    fleet = Fleet(len(ps), ps[0]["dt"])
    for i, (p, rng) in enumerate(zip(ps, rngs)):
        Vehicle(p, rng, None if papers is None else papers[i], fleet=fleet)
    return fleet

"""Flight modes, commands and failsafes of the SITL vehicle, around the one step function.

Everything here is in the paper's frame (x North, y West, z Up; m, rad, s) and on simulated
time; the MAVLink handlers convert frames before they call in. No I/O, no clock: a driver calls
`advance()` once per control period.

Modes (reported with PX4's custom_mode by the wire code):
READY (on the ground, disarmed or idle), TAKEOFF (climb to the takeoff altitude, then HOLD),
HOLD (keep the position where the mode was entered), OFFBOARD (track streamed setpoints),
LAND (descend at MPC_LAND_SPEED, disarm on touchdown), RETURN (climb to RTL_RETURN_ALT, fly
home, land), MISSION (fly the loaded mission, sitl.mission.Executor; it keeps its place when
the mode changes and resumes there), PAPER (the paper's experiment: the fixed reference of
Section 4, no failsafes).

Commands raise `Refused` with the reason. Failsafe actions never raise: an action that makes
no sense in the arming state (land while disarmed) is a no-op.
"""

from __future__ import annotations

import enum
import logging
import math
import operator
from collections import deque
from typing import NamedTuple

import numpy as np
from numba import njit

from sitl import battery, loop, mission, params, plant, scenarios, sensors, smc

log = logging.getLogger(__name__)

CLIMB_SPEED_M_S = 1.0
"""Vertical speed of the reference in TAKEOFF and RETURN (m/s)."""
CRUISE_SPEED_M_S = 2.0
"""Horizontal speed of the reference in RETURN and DO_REPOSITION (m/s)."""
ARRIVED_M = 0.1
"""Distance at which a TAKEOFF or a RETURN leg counts as reached (m)."""
TOUCHDOWN_HOLD_S = 0.5
"""How long the estimate must rest on the ground before LAND disarms (s)."""
LANDED_ALT_M = 0.05
"""Estimated height below which the vehicle may count as landed (m)."""
LANDED_SPEED_M_S = 0.2
"""Estimated vertical speed below which the vehicle may count as landed (m/s)."""
GROUND_REF_M = 0.15
"""A reference at most this high (m) with the estimate near it is "on the ground" while armed."""
MISSION_DECEL_M_S2 = 1.0
"""Horizontal deceleration of the reference as it nears a mission item (m/s^2)."""
MISSION_MIN_SPEED_M_S = 0.1
"""The reference's horizontal speed never brakes below this on the way to a mission item (m/s)."""
NOTICE_INTERVAL_S = 1.0
"""A rate-limited STATUSTEXT (one cause) goes out at most once per this much simulated time."""
MAX_QUEUED_TEXTS = 64
"""STATUSTEXTs waiting for the wire beyond this are dropped (oldest first)."""

ENVELOPE_POS_M = 10_000.0
"""|x|, |y| or z beyond this (m) leaves the flight envelope (a crash)."""
ENVELOPE_SPEED_M_S = 150.0
"""Any velocity component beyond this (m/s) is a crash."""
ENVELOPE_TILT_RAD = 0.5 * math.pi
"""|phi| or |theta| at or beyond 90 deg (inverted; the Euler angles are singular there) is a crash."""
ENVELOPE_RATE_RAD_S = 60.0
"""Any Euler-angle rate beyond this (rad/s) is a crash."""


_ZEROS6 = [0.0] * 6


class Mode(enum.Enum):
    READY = "READY"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"
    OFFBOARD = "OFFBOARD"
    LAND = "LAND"
    RETURN = "RETURN"
    PAPER = "PAPER"
    MISSION = "MISSION"


class ReturnLeg(enum.Enum):
    """Where RETURN is: climbing to RTL_RETURN_ALT, then flying home at that altitude (then LAND)."""

    CLIMB = "climb"
    HOME = "home"


class FailsafeAction(enum.Enum):
    """What a failsafe does (COM_OBL_RC_ACT, NAV_DLL_ACT are mapped onto these)."""

    NONE = "none"
    HOLD = "hold"
    RETURN = "return"
    LAND = "land"


OFFBOARD_LOSS_ACTIONS = {0: FailsafeAction.HOLD, 1: FailsafeAction.HOLD, 2: FailsafeAction.HOLD,
                         3: FailsafeAction.RETURN, 4: FailsafeAction.LAND, 5: FailsafeAction.HOLD}
"""COM_OBL_RC_ACT (PX4: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold): with no RC
here, the RC-piloted modes hold."""
LINK_LOSS_ACTIONS = {0: FailsafeAction.NONE, 1: FailsafeAction.HOLD, 2: FailsafeAction.RETURN,
                     3: FailsafeAction.LAND}
"""NAV_DLL_ACT (PX4: 0 disabled, 1 hold, 2 return, 3 land)."""
_W = battery.BatteryWarning
BATTERY_ACTIONS = {
    (0, _W.CRITICAL): FailsafeAction.NONE, (0, _W.EMERGENCY): FailsafeAction.NONE,
    (1, _W.CRITICAL): FailsafeAction.RETURN, (1, _W.EMERGENCY): FailsafeAction.RETURN,
    (2, _W.CRITICAL): FailsafeAction.LAND, (2, _W.EMERGENCY): FailsafeAction.LAND,
    (3, _W.CRITICAL): FailsafeAction.RETURN, (3, _W.EMERGENCY): FailsafeAction.LAND,
}
"""(COM_LOW_BAT_ACT, warning level) -> action, as PX4's Failsafe::fromBatteryWarningActParam
(0 warning, 1 return, 2 land, 3 return at critical and land at emergency); LOW only warns."""


class Target(NamedTuple):
    """Where the current mode wants the vehicle: position (3,) paper frame (m), heading (rad) and
    the horizontal speed of the reference on the way (m/s)."""

    pos_m: np.ndarray
    psi_rad: float
    speed_m_s: float = CRUISE_SPEED_M_S


class Setpoint(NamedTuple):
    """One offboard setpoint in the paper frame, per axis: NaN where an axis is not given.

    pos_m (3,) m, vel_m_s (3,) m/s; psi_rad (heading) or psi_rate_rad_s, None when not given.
    An axis with a position tracks it (with the velocity as feed-forward where given); an axis with
    only a velocity moves at that velocity; an axis with neither holds where it is.
    """

    pos_m: np.ndarray
    vel_m_s: np.ndarray
    psi_rad: float | None = None
    psi_rate_rad_s: float | None = None


class Refused(Exception):
    """A command the vehicle will not carry out now; the message says why."""


_battery_key = operator.itemgetter(*battery.ROW_SYMBOLS)
_noise_key = operator.itemgetter("noise_pos", "noise_ang", "noise_acc")


class Breach(enum.IntEnum):
    """How a plant state left the flight envelope (NONE: it has not)."""

    NONE = 0
    NOT_FINITE = 1
    POSITION = 2
    SPEED = 3
    ATTITUDE = 4
    RATE = 5


BREACH_TEXT = {Breach.NOT_FINITE: "state not finite", Breach.POSITION: f"position beyond {ENVELOPE_POS_M:g} m",
               Breach.SPEED: f"speed beyond {ENVELOPE_SPEED_M_S:g} m/s",
               Breach.ATTITUDE: "attitude beyond 90 deg (inverted)",
               Breach.RATE: f"angular rate beyond {ENVELOPE_RATE_RAD_S:g} rad/s"}


@njit(cache=True, nogil=True)
def breach_code(x):
    """The Breach (as its int) of one plant state x (12,) (paper frame), checked in that order."""
    for i in range(12):
        if not math.isfinite(x[i]):
            return 1
    if max(abs(x[0]), abs(x[1]), abs(x[2])) > ENVELOPE_POS_M:
        return 2
    if max(abs(x[6]), abs(x[7]), abs(x[8])) > ENVELOPE_SPEED_M_S:
        return 3
    if max(abs(x[3]), abs(x[4])) >= ENVELOPE_TILT_RAD:
        return 4
    if max(abs(x[9]), abs(x[10]), abs(x[11])) > ENVELOPE_RATE_RAD_S:
        return 5
    return 0


@njit(cache=True, nogil=True)
def breach_rows(x, out):
    """breach_code of every row of x (n, 12) into out (n,)."""
    for i in range(x.shape[0]):
        out[i] = breach_code(x[i])


def envelope_breach(x: np.ndarray) -> str | None:
    """Why the plant state x (12,) (paper frame) is outside the flight envelope, or None."""
    code = breach_code(np.ascontiguousarray(x, dtype=np.float64))
    return None if code == 0 else BREACH_TEXT[Breach(code)]


class Vehicle:
    """One simulated vehicle: the onboard loop's state plus mode logic.

    p: the live parameter mapping (symbols of sitl.params), shared with the parameter protocol,
    so that a changed gain takes effect at the next period. rng: the one random generator.
    """

    def __init__(self, p: dict[str, float], rng: np.random.Generator, paper: str | None = None):
        self.p = p
        self.rng = rng
        self.messages: deque[tuple[int, str]] = deque(maxlen=MAX_QUEUED_TEXTS)
        """(MAV_SEVERITY, text) waiting to go out as STATUSTEXT."""
        self._noticed_at: dict[str, float] = {}
        self._noise_params: tuple[tuple | None, sensors.NoiseModel | None] = (None, None)
        """(SIM_NOISE_POS, _ANG, _ACC values, the NoiseModel built from them) of noise()."""
        self.paper: scenarios.Scenario | None = None
        self.mission = mission.Executor()
        """The loaded mission (kept across mode changes and reboots, as PX4 keeps it in storage)."""
        self.pending_params: dict[str, float] = {}
        """Stored parameter values not yet in force (symbol -> value): they apply at reboot, or
        (params.Applies.START) at the next start of sitl-quad."""
        self._reset(k=0)
        if paper is not None:
            self.start_paper(scenarios.SCENARIOS[paper])

    def _reset(self, k: int) -> None:
        """At rest at home, disarmed, filter restarted; simulated time continues from period k."""
        self.state = loop.initial_state(self.p)._replace(k=k)
        self.armed = False
        self.mode = Mode.READY
        self.last_sample: loop.Sample | None = None
        self.target = Target(np.zeros(3), 0.0)
        self.ref = smc.hold(np.zeros(6))
        self.period_noise = self.noise()
        """The noise of the period prepare() prepared last (sitl.sensors.NoiseModel)."""
        self._built_ref: tuple[list[float], list[float], smc.Reference] | None = None
        """(pos, vel, the reference) that _reference_from built last."""
        self._settled: tuple[Target, smc.Reference, Mode] | None = None
        """(target, reference, mode) where the reference stopped changing: nothing to compute."""
        self.last_setpoint: Setpoint | None = None
        self.last_setpoint_t: float | None = None
        """Simulated time (s) of the last valid offboard setpoint, None before the first."""
        self.offboard_lost = False
        self.return_leg = ReturnLeg.CLIMB
        self.touchdown_s = 0.0
        self.crashed: str | None = None
        """Why the vehicle crashed (left the envelope), None while it has not."""
        self.gcs_heartbeat_t: float | None = None
        """Simulated time (s) of the last ground-station HEARTBEAT, None before the first."""
        self.gcs_lost = False
        self.target_action = mission.Action.FLY
        """What the mission executor asked for last (MISSION only)."""
        self.battery = battery.BatteryState()
        """The battery (a reboot puts in a full one, as a restarted PX4 SITL)."""
        self._battery_row_key: tuple | None = None
        """The values of battery.ROW_SYMBOLS that _battery_row was built from (a PARAM_SET is
        seen at the next period, as sitl.packing does)."""
        self._battery_row = battery.row_array(self.p)
        self.battery_load: tuple[float, float] | None = None
        """(terminal voltage V, current A) of the last period, None before the first."""
        self.battery_announced = battery.BatteryWarning.NONE
        """The worst battery level already announced (and acted on)."""

    # ----- what the wire reports ----------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time of the next sample (s)."""
        return self.state.k * self.p["dt"]

    @property
    def last_sample_t(self) -> float:
        """Simulated time of the last sample (s; 0 before the first)."""
        return 0.0 if self.last_sample is None else self.last_sample.t

    @property
    def estimate(self) -> np.ndarray:
        """The filter's estimate (12,) in the plant-state layout (last x(k|k))."""
        return loop.estimate_vector(self.state.xh)

    @property
    def controller_fault(self) -> bool:
        """True once the controller produced a non-finite command (sticky until reboot)."""
        return bool(self.state.fault)  # one vehicle's flag: a 0-d array or a numpy bool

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
        if self.mode == Mode.LAND or self._mission_landing:
            return self.on_ground
        return bool(self.ref.pos[2] <= GROUND_REF_M and self.state.xh[2, 0] < GROUND_REF_M + ARRIVED_M)

    @property
    def battery_warning(self) -> battery.BatteryWarning:
        """The worst battery level reached (read by the failsafes every period)."""
        return self.battery.warning

    @property
    def battery_reading(self) -> battery.Reading:
        """The battery's reading after the last period (unloaded before the first)."""
        return battery.reading_after(self.battery, self.battery_load, self.p)

    def truth_accelerations(self) -> np.ndarray:
        """The true accelerations (6,) at the last sample: Eqs. 1-2 on the truth, with the
        command the rotors delivered (m/s^2, rad/s^2; the process noise not included)."""
        if self.last_sample is None:
            return np.zeros(6)
        if self.last_sample.truth_acc is not None:
            return self.last_sample.truth_acc
        delivered, omega = plant.applied_input(self.last_sample.u, self.p)
        return plant.accelerations(self.last_sample.truth, delivered, omega, self.p)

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

    # ----- commands (each raises Refused with the reason) -----------------------------------------
    def arm(self) -> None:
        if self.armed:
            return
        if self.crashed:
            raise Refused(f"Arming denied: crashed ({self.crashed}), reboot required")
        if self.controller_fault:
            raise Refused("Arming denied: controller fault, reboot required")
        if self.battery.warning >= battery.BatteryWarning.CRITICAL:
            raise Refused(f"Arming denied: battery {self.battery.warning.name.lower()} "
                          f"({100 * self.battery_reading.remaining:.0f}% left)")
        if self.mode not in (Mode.READY, Mode.TAKEOFF, Mode.OFFBOARD, Mode.HOLD, Mode.MISSION):
            raise Refused(f"Arming denied: not in a mode that can arm ({self.mode.value})")
        if self.mode == Mode.OFFBOARD and not self.setpoint_fresh():
            raise Refused("Arming denied: no offboard setpoint within COM_OF_LOSS_T")
        self.armed = True
        if self.mode == Mode.READY:
            self._hold_here()
            self.mode = Mode.HOLD
        elif self.mode == Mode.MISSION:
            self._resume_mission()
        self.say(6, "Armed")

    def disarm(self, force: bool = False) -> None:
        if not self.armed:
            return
        if not (force or self.landed or self.estimate[2] < LANDED_ALT_M):
            raise Refused("Disarming denied: not landed")
        self._disarm_now("Disarmed")

    def takeoff(self, altitude_m: float | None) -> None:
        """Climb to altitude_m above home (None: MIS_TAKEOFF_ALT). Accepted while disarmed."""
        alt = self.p["takeoff_alt"] if altitude_m is None else float(altitude_m)
        if not 0.1 <= alt <= 100.0:
            raise Refused(f"Takeoff denied: altitude {alt:.2f} m outside [0.1, 100] m")
        self._need_not_paper("Takeoff")
        pos = self.estimate[0:3]
        self.target = Target(np.array([pos[0], pos[1], alt]), float(self.estimate[5]))
        self.mode = Mode.TAKEOFF
        self.say(6, f"Takeoff to {alt:.2f} m")

    def hold(self) -> None:
        """HOLD; accepted on the ground while disarmed (the vehicle then stays READY, which
        reports as HOLD, as a disarmed PX4 does)."""
        self._need_not_paper("Hold")
        if not self.armed:
            self.mode = Mode.READY
            return
        self._hold_here()
        self.mode = Mode.HOLD

    def land(self) -> None:
        self._need_armed("Land")
        self._land()

    def return_home(self) -> None:
        self._need_armed("Return")
        self._return()

    def offboard(self) -> None:
        """OFFBOARD, accepted when a setpoint arrived within COM_OF_LOSS_T (PX4); the last
        setpoint takes effect at once."""
        self._need_not_paper("Offboard")
        if not self.setpoint_fresh():
            raise Refused("Offboard denied: no setpoint within COM_OF_LOSS_T")
        self.mode = Mode.OFFBOARD
        self.offboard_lost = False
        self.say(6, "Offboard")

    def start_mission(self) -> None:
        """AUTO.MISSION: fly the loaded mission from its current item (accepted disarmed too: it
        starts when armed, as PX4)."""
        self._need_not_paper("Mission")
        if self.mission.count == 0:
            raise Refused("Mission denied: no mission loaded")
        if self.crashed:
            raise Refused(f"Mission denied: crashed ({self.crashed}), reboot required")
        self.mode = Mode.MISSION
        if self.armed:
            self._resume_mission()
        self.say(6, "Mission started" if self.mission.state is not mission.State.ACTIVE else "Mission resumed")

    def load_mission(self, plan: mission.Plan) -> None:
        """A new mission (paper frame, checked); in MISSION it is flown from its current item at once.
        An empty plan clears the mission (in MISSION the vehicle then holds)."""
        self.mission = mission.Executor(plan)
        if self.mode == Mode.MISSION:
            if not plan.items:
                self._hold_here()
                self.mode = Mode.HOLD if self.armed else Mode.READY
            elif self.armed:
                self._resume_mission()

    def set_mission_current(self, seq: int) -> None:
        """DO_SET_MISSION_CURRENT: continue from item seq (flown at once in MISSION)."""
        try:
            self.mission.set_current(seq)
        except ValueError as why:
            raise Refused(str(why)) from None
        if self.mode == Mode.MISSION and self.armed:
            self._resume_mission()

    def reposition(self, pos: np.ndarray, psi: float | None) -> None:
        """DO_REPOSITION: fly to paper [x, y, z] and hold there."""
        self._need_armed("Reposition")
        self.target = Target(np.array(pos[0:3], dtype=float), self.target.psi_rad if psi is None else psi)
        self.mode = Mode.HOLD

    def reboot(self) -> None:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: back at home, disarmed, the filter and any crash or
        controller fault cleared, as a restarted PX4 SITL (parameters are kept, and the stored ones
        that apply at reboot come into force; simulated time goes on, so that time stamps never run
        backwards)."""
        if self.armed:
            raise Refused("Reboot denied: armed")
        params.apply_at_reboot(self.p, self.pending_params)
        self._reset(k=self.state.k)
        self.paper = None
        self.say(6, "Rebooted: at home, disarmed")

    def setpoint(self, sp: Setpoint) -> None:
        """An offboard setpoint (paper frame, finite, checked by the caller). Every one is proof
        of life; it moves the target only in OFFBOARD (the last one is kept for when OFFBOARD
        starts)."""
        self.last_setpoint = sp
        self.last_setpoint_t = self.t
        self.offboard_lost = False

    def setpoint_fresh(self) -> bool:
        """A valid setpoint arrived within COM_OF_LOSS_T of simulated time (at least one period)."""
        if self.last_setpoint_t is None:
            return False
        return self.t - self.last_setpoint_t <= max(self.p["of_loss_t"], self.p["dt"]) + 1e-9

    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT arrived now."""
        if self.gcs_lost:
            self.say(6, "Data link regained")
        self.gcs_heartbeat_t = self.t
        self.gcs_lost = False

    def start_paper(self, scenario: scenarios.Scenario) -> None:
        """Section 4 live: armed, the fixed reference, the scenario's noise (from t = 10 s)."""
        self.paper = scenario
        self.armed = True
        self.mode = Mode.PAPER
        self.ref = smc.hold(np.array(scenario.ref_pos))

    def params_changed(self) -> None:
        """The parameters changed (PARAM_SET, reboot). Nothing to do for a single vehicle: its packed
        parameters are keyed on their values (sitl.packing); a fleet vehicle rebuilds its row."""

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
        """One control period: prepare(), one period of the onboard loop, finish()."""
        self.prepare()
        self.state, sample = loop.step(self.state, self.ref, self.p, self.period_noise, self.rng, self.armed)
        self.finish(sample)
        return sample

    def prepare(self) -> None:
        """The mode logic before a period's step: failsafes, mode progress, this period's reference
        (self.ref) and noise (self.period_noise). A fleet (sitl.fleet) prepares every vehicle, then
        steps them all at once with what each prepared."""
        if self.mode != Mode.PAPER:
            self._failsafes()
            self._progress()
            self.ref = self._reference()
        self.period_noise = self.noise()

    def finish(self, sample: loop.Sample) -> None:
        """After the step (self.state is the next state): keep the record, check the envelope."""
        self.last_sample = sample
        self.discharge()
        self.check_envelope()

    def discharge(self) -> None:
        """The battery after this period's step, from the rotor speeds (battery.discharged_by_rotors)."""
        key = _battery_key(self.p)
        if key != self._battery_row_key:
            self._battery_row, self._battery_row_key = battery.row_array(self.p), key
        self.battery, *load = battery.discharged_by_rotors(self.battery, self.state.omega, self.p["dt"],
                                                           self._battery_row)
        self.battery_load = tuple(load)

    def check_envelope(self) -> None:
        """Crash (see _crash) when the state has left the flight envelope."""
        breach = envelope_breach(self.state.x)
        if breach is not None:
            self._crash(breach, self.last_sample.truth)

    def _crash(self, cause: str, last_x: np.ndarray) -> None:
        """Motors off, disarmed, the wreck at rest on the ground below the last finite position
        inside the envelope; the filter restarted there so that everything reported stays finite."""
        where = np.where(np.isfinite(last_x[0:2]), last_x[0:2], 0.0)
        where = np.clip(where, -ENVELOPE_POS_M, ENVELOPE_POS_M)
        psi = float(last_x[5]) if math.isfinite(last_x[5]) else 0.0
        wreck = np.zeros(12)
        wreck[0:2], wreck[5] = where, math.remainder(psi, 2.0 * math.pi)
        xh, P = loop.initial_state(self.p, x0=wreck)[2:4]
        xh[:, 0] = wreck[plant.DOF_POS]
        self.state = self.state._replace(x=wreck, xh=xh, P=P, acc_cmd=np.zeros(6), omega=np.zeros(4))
        self.crashed = cause
        self.armed = False
        self.mode = Mode.READY
        self.paper = None
        self.ref = smc.hold(wreck[plant.DOF_POS])
        self.say(2, f"Crash: {cause}; motors off. Reboot to restart")

    def _failsafes(self) -> None:
        if self.mode == Mode.OFFBOARD and not self.offboard_lost and not self.setpoint_fresh():
            self.offboard_lost = True
            action = OFFBOARD_LOSS_ACTIONS.get(int(self.p["obl_act"]), FailsafeAction.HOLD)
            self.say(4, f"Failsafe: offboard setpoints lost, {self._act(action)}")
        if self.armed and not self.gcs_lost and self.gcs_heartbeat_t is not None \
                and self.t - self.gcs_heartbeat_t > self.p["dl_loss_t"]:
            link_action = LINK_LOSS_ACTIONS.get(int(self.p["dll_act"]), FailsafeAction.NONE)
            if link_action is not FailsafeAction.NONE:
                self.gcs_lost = True
                self.say(4, f"Failsafe: data link lost, {self._act(link_action)}")
        warning = self.battery_warning
        if warning > self.battery_announced:
            self.battery_announced = warning
            self._battery_failsafe(warning)

    def _battery_failsafe(self, level: battery.BatteryWarning) -> None:
        """PX4's battery failsafe: LOW warns; CRITICAL and EMERGENCY act on COM_LOW_BAT_ACT (never
        turning a landing back into a return, nor repeating the mode the vehicle is already in)."""
        pct = 100.0 * self.battery_reading.remaining
        if level is battery.BatteryWarning.LOW:
            self.say(4, f"Low battery: {pct:.0f}% left, return advised")
            return
        action = BATTERY_ACTIONS.get((int(self.p["bat_act"]), level), FailsafeAction.NONE)
        what = f"Battery {level.name.lower()}: {pct:.0f}% left"  # + the action: <= 50 chars
        if action is FailsafeAction.NONE or not self.armed:
            self.say(2, f"{what}, {'land now' if self.armed else 'disarmed'}")
        elif self.mode == Mode.LAND or (action is FailsafeAction.RETURN and self.mode == Mode.RETURN):
            self.say(2, f"{what}, already {'landing' if self.mode == Mode.LAND else 'returning'}")
        else:
            self.say(2, f"{what}, {self._act(action)}")

    def _act(self, action: FailsafeAction) -> str:
        """Carry out a failsafe action whatever the arming state; returns what was done."""
        if not self.armed:
            if self.mode == Mode.OFFBOARD:
                self.mode = Mode.READY
            return "disarmed: nothing to do"
        if action is FailsafeAction.LAND:
            self._land()
            return "landing"
        if action is FailsafeAction.RETURN:
            self._return()
            return "returning"
        if action is FailsafeAction.HOLD:
            self._hold_here()
            self.mode = Mode.HOLD
            return "holding"
        return "no action"

    def _land(self) -> None:
        est = self.estimate
        self.target = Target(np.array([est[0], est[1], -0.2]), float(est[5]))
        self.mode = Mode.LAND
        self.touchdown_s = 0.0
        self.say(6, "Landing")

    def _return(self) -> None:
        self.return_leg = ReturnLeg.CLIMB
        est = self.estimate
        alt = max(self.p["rtl_alt"], est[2])
        self.target = Target(np.array([est[0], est[1], alt]), self.target.psi_rad)
        self.mode = Mode.RETURN
        self.say(6, "Returning to launch")

    def _disarm_now(self, text: str) -> None:
        self.armed = False
        self.mode = Mode.READY
        self.say(6, text)

    def _progress(self) -> None:
        mode = self.mode
        if mode not in (Mode.TAKEOFF, Mode.LAND, Mode.MISSION, Mode.RETURN):
            return
        est = self.estimate
        if mode == Mode.TAKEOFF and self.armed and abs(est[2] - self.target.pos_m[2]) < ARRIVED_M:
            self.mode = Mode.HOLD
            self.say(6, "Takeoff complete, holding")
        elif mode == Mode.LAND:
            self._touchdown()
        elif mode == Mode.MISSION and self.armed:
            self._mission_progress()
        elif mode == Mode.RETURN:
            if self.return_leg is ReturnLeg.CLIMB and abs(est[2] - self.target.pos_m[2]) < ARRIVED_M:
                self.target = Target(np.array([0.0, 0.0, self.target.pos_m[2]]), self.target.psi_rad)
                self.return_leg = ReturnLeg.HOME
            elif self.return_leg is ReturnLeg.HOME and math.hypot(est[0], est[1]) < ARRIVED_M:
                self._land()

    def _touchdown(self) -> bool:
        """Count time resting on the ground while landing; disarm after TOUCHDOWN_HOLD_S (True then)."""
        est = self.estimate
        resting = est[2] < LANDED_ALT_M and abs(est[8]) < LANDED_SPEED_M_S
        self.touchdown_s = self.touchdown_s + self.p["dt"] if resting else 0.0
        if self.touchdown_s >= TOUCHDOWN_HOLD_S:
            self._disarm_now("Landed, disarmed")
            return True
        return False

    @property
    def _mission_limits(self) -> mission.Limits:
        return mission.Limits(self.p["acc_rad"], self.p["alt_rad"], self.p["takeoff_alt"],
                              min(self.p["xy_cruise"], self.p["xy_vel_max"]))

    @property
    def _mission_landing(self) -> bool:
        return self.mode == Mode.MISSION and self.target_action is mission.Action.LAND

    def _resume_mission(self) -> None:
        est = self.estimate
        self.mission.resume(est[0:3], float(est[5]), self.landed or self.estimate[2] < GROUND_REF_M,
                            self._mission_limits)
        self.target_action = mission.Action.FLY
        self.touchdown_s = 0.0

    def _mission_progress(self) -> None:
        """One period of AUTO.MISSION: the executor's guidance becomes the target; its landing is
        LAND's touchdown rule; its return is RETURN."""
        est = self.estimate
        g = self.mission.update(self.t, est[0:3], float(est[5]), self._mission_limits)
        self.target_action = g.action
        if g.action is mission.Action.RETURN:
            self._return()
            return
        self.target = Target(np.array(g.pos_m, dtype=float), g.psi_rad, min(g.speed_m_s, self.p["xy_vel_max"]))
        if g.action is mission.Action.LAND and self._touchdown():
            self.mission.touched_down(self.t, est[0:3])

    def _reference(self) -> smc.Reference:
        """The reference for this period: the previous one moved toward the target, at most at
        the climb and cruise speeds; in OFFBOARD each axis follows the setpoint, at most at
        MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / MPC_Z_VEL_MAX_DN (as PX4's position controller).
        On Python floats (the same IEEE operations as numpy's, a fraction of the overhead: a fleet
        runs this for every vehicle every period); an unchanged reference is returned as it is."""
        if not self.armed:
            (x, _), (y, _), (z, _), _, _, (psi, _) = self.state.xh.tolist()
            return self._reference_from([x, y, z, 0.0, 0.0, psi], _ZEROS6)
        if self.mode == Mode.OFFBOARD and self.last_setpoint is not None:
            return self._offboard_reference(self.last_setpoint)
        settled = self._settled
        if settled is not None and settled[0] is self.target and settled[1] is self.ref and settled[2] is self.mode:
            return self.ref  # at the target: the same target and reference give the same reference
        T = self.p["dt"]
        px, py, pz = self.ref.pos[0:3].tolist()
        tx, ty, tz = self.target.pos_m.tolist()
        sx, sy, sz = tx - px, ty - py, tz - pz
        horiz = math.hypot(sx, sy)
        speed = self.target.speed_m_s
        if self.mode == Mode.MISSION:  # brake toward each mission item: v <= sqrt(2 a d)
            speed = min(speed, max(MISSION_MIN_SPEED_M_S, math.sqrt(2.0 * MISSION_DECEL_M_S2 * horiz)))
        limit = speed * T
        if horiz > limit:
            sx, sy = sx * (limit / horiz), sy * (limit / horiz)
        sz = min(max(sz, -max(CLIMB_SPEED_M_S, self.p["land_speed"]) * T), CLIMB_SPEED_M_S * T)
        if self.mode == Mode.LAND or self._mission_landing:
            sz = max(sz, -self.p["land_speed"] * T)
        ref = self._reference_from([px + sx, py + sy, pz + sz, 0.0, 0.0, self.target.psi_rad],
                                   [sx / T, sy / T, sz / T, 0.0, 0.0, 0.0])
        self._settled = (self.target, ref, self.mode) if ref is self.ref else None
        return ref

    def _reference_from(self, pos: list[float], vel: list[float]) -> smc.Reference:
        """smc.Reference(pos, vel, 0), or the current reference when it already is that."""
        built = self._built_ref
        if built is not None and built[2] is self.ref and built[0] == pos and built[1] == vel:
            return self.ref
        ref = smc.Reference(np.array(pos), np.array(vel), np.zeros(6))
        self._built_ref = (pos, vel, ref)
        return ref

    def _offboard_reference(self, sp: Setpoint) -> smc.Reference:
        T = self.p["dt"]
        prev = self.ref.pos
        has_pos, has_vel = np.isfinite(sp.pos_m), np.isfinite(sp.vel_m_s)
        vel = np.where(has_vel, sp.vel_m_s, 0.0)
        wanted = np.where(has_pos, sp.pos_m, prev[0:3] + vel * T)
        raw = wanted - prev[0:3]
        step = raw.copy()
        horiz = math.hypot(step[0], step[1])
        limit = self.p["xy_vel_max"] * T
        if horiz > limit:
            step[0:2] *= limit / horiz
        step[2] = np.clip(step[2], -self.p["z_vel_max_dn"] * T, self.p["z_vel_max_up"] * T)
        pos = prev[0:3] + step
        ff = np.where(step != raw, step / T, vel)  # feed-forward: the setpoint's, or the limit's
        psi, psi_rate = prev[5], 0.0
        if sp.psi_rad is not None:
            psi = sp.psi_rad
        elif sp.psi_rate_rad_s is not None:
            psi, psi_rate = prev[5] + sp.psi_rate_rad_s * T, sp.psi_rate_rad_s
        self.target = Target(pos, float(psi))
        goal = np.array([pos[0], pos[1], pos[2], 0.0, 0.0, psi])
        rates = np.array([ff[0], ff[1], ff[2], 0.0, 0.0, psi_rate])
        return smc.Reference(goal, rates, np.zeros(6))

    def _hold_here(self) -> None:
        est = self.estimate
        self.target = Target(np.array([est[0], est[1], max(est[2], 0.0)]), float(est[5]))

    def _need_not_paper(self, what: str) -> None:
        if self.mode == Mode.PAPER:
            raise Refused(f"{what} denied: paper experiment running")

    def _need_armed(self, what: str) -> None:
        if not self.armed:
            raise Refused(f"{what} denied: disarmed")
        self._need_not_paper(what)

"""Flight modes, commands and failsafes of the SITL vehicle, around the one step function.

Everything here is in the paper's frame (x North, y West, z Up; m, rad, s) and on simulated
time; the MAVLink handlers convert frames before they call in. No I/O, no clock: a driver calls
`advance()` once per control period.

Modes (reported with PX4's custom_mode by the wire code):
READY (on the ground, disarmed or idle), TAKEOFF (climb to the takeoff altitude, then HOLD),
HOLD (keep the position where the mode was entered), OFFBOARD (track streamed setpoints),
LAND (descend at MPC_LAND_SPEED, disarm on touchdown), RETURN (climb to RTL_RETURN_ALT, fly
home, land), PAPER (the paper's experiment: the fixed reference of Section 4, no failsafes).
"""

from __future__ import annotations

import enum
import logging
from collections import deque
import numpy as np

from sitl import loop, plant, scenarios, sensors, smc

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
SETPOINT_WINDOW_S = 1.0
"""Offboard needs setpoints at >= OFFBOARD_MIN_RATE_HZ over this window (s)."""
OFFBOARD_MIN_RATE_HZ = 2.0


class Mode(enum.Enum):
    READY = "READY"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"
    OFFBOARD = "OFFBOARD"
    LAND = "LAND"
    RETURN = "RETURN"
    PAPER = "PAPER"


class Refused(Exception):
    """A command the vehicle will not carry out now; the message says why."""


class Vehicle:
    """One simulated vehicle: the onboard loop's state plus mode logic.

    p: the live parameter mapping (symbols of sitl.params), shared with the parameter protocol,
    so that a changed gain takes effect at the next period. rng: the one random generator.
    """

    def __init__(self, p: dict[str, float], rng: np.random.Generator, paper: str | None = None):
        self.p = p
        self.rng = rng
        self.state = loop.initial_state(p)
        self.armed = False
        self.mode = Mode.READY
        self.messages: deque[tuple[int, str]] = deque()
        """(MAV_SEVERITY, text) waiting to go out as STATUSTEXT."""
        self.last_sample: loop.Sample | None = None
        self.setpoint_times: deque[float] = deque()
        self.target = np.zeros(4)
        """Where the current mode wants to be: paper [x, y, z, psi] (m, rad)."""
        self.target_vel: np.ndarray | None = None
        """Offboard velocity setpoint (feed-forward with a position, or alone), paper [x', y', z']
        (m/s), or None."""
        self.velocity_only = False
        """True when the offboard setpoint gives a velocity and no position: the target moves."""
        self.ref = smc.hold(np.zeros(6))
        self.return_leg = 0
        self.touchdown_s = 0.0
        self.paper: scenarios.Scenario | None = None
        if paper is not None:
            self.start_paper(scenarios.SCENARIOS[paper])

    # ----- what the wire reports ----------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time of the next sample (s)."""
        return self.state.k * self.p["dt"]

    @property
    def estimate(self) -> np.ndarray:
        """The filter's estimate (12,) in the plant-state layout (last x(k|k))."""
        return loop.estimate_vector(self.state.xh)

    @property
    def landed(self) -> bool:
        """On the ground as far as the vehicle knows (its estimate), or disarmed."""
        return (not self.armed) or (self.estimate[2] < LANDED_ALT_M and self.mode in (Mode.READY, Mode.LAND)
                                    and abs(self.estimate[8]) < 0.2)

    def truth_accelerations(self) -> np.ndarray:
        """The true accelerations (6,) at the last sample: Eqs. 1-2 on the truth, with the
        command the rotors delivered (m/s^2, rad/s^2; the process noise not included)."""
        if self.last_sample is None:
            return np.zeros(6)
        delivered, omega = plant.applied_input(self.last_sample.u, self.p)
        return plant.accelerations(self.last_sample.truth, delivered, omega, self.p)

    def say(self, severity: int, text: str) -> None:
        self.messages.append((severity, text))
        log.info("%s", text)

    # ----- commands (each raises Refused with the reason) -----------------------------------------
    def arm(self) -> None:
        if self.armed:
            return
        if self.mode not in (Mode.READY, Mode.TAKEOFF, Mode.OFFBOARD, Mode.HOLD):
            raise Refused(f"Arming denied: not in a mode that can arm ({self.mode.value})")
        if self.mode == Mode.OFFBOARD and not self.setpoints_fresh():
            raise Refused("Arming denied: offboard setpoints not streaming")
        self.armed = True
        if self.mode == Mode.READY:
            self._hold_here()
            self.mode = Mode.HOLD
        self.say(6, "Armed")

    def disarm(self, force: bool = False) -> None:
        if not self.armed:
            return
        if not (force or self.landed or self.estimate[2] < LANDED_ALT_M):
            raise Refused("Disarming denied: not landed")
        self.armed = False
        self.mode = Mode.READY
        self.say(6, "Disarmed")

    def takeoff(self, altitude_m: float | None) -> None:
        """Climb to altitude_m above home (None: MIS_TAKEOFF_ALT). Accepted while disarmed."""
        alt = self.p["takeoff_alt"] if altitude_m is None else float(altitude_m)
        if not 0.1 <= alt <= 100.0:
            raise Refused(f"Takeoff denied: altitude {alt:.2f} m outside [0.1, 100] m")
        if self.mode == Mode.PAPER:
            raise Refused("Takeoff denied: paper experiment running")
        pos = self.estimate[0:3]
        self.target = np.array([pos[0], pos[1], alt, self.estimate[5]])
        self.mode = Mode.TAKEOFF
        self.say(6, f"Takeoff to {alt:.2f} m")

    def hold(self) -> None:
        self._need_armed("Hold")
        self._hold_here()
        self.mode = Mode.HOLD

    def land(self) -> None:
        self._need_armed("Land")
        pos = self.estimate
        self.target = np.array([pos[0], pos[1], -0.2, pos[5]])
        self.mode = Mode.LAND
        self.touchdown_s = 0.0
        self.say(6, "Landing")

    def return_home(self) -> None:
        self._need_armed("Return")
        self.return_leg = 0
        self.mode = Mode.RETURN
        self.say(6, "Returning to launch")

    def offboard(self) -> None:
        if not self.setpoints_fresh():
            raise Refused("Offboard denied: setpoints not streaming at >= 2 Hz")
        self.mode = Mode.OFFBOARD
        self.say(6, "Offboard")

    def reposition(self, pos: np.ndarray, psi: float | None) -> None:
        """DO_REPOSITION: fly to paper [x, y, z] and hold there."""
        self._need_armed("Reposition")
        self.target = np.array([pos[0], pos[1], pos[2], self.target[3] if psi is None else psi])
        self.mode = Mode.HOLD

    def setpoint(self, pos: np.ndarray | None, vel: np.ndarray | None, psi: float | None) -> None:
        """An offboard setpoint (paper frame, finite, checked by the caller); counts as proof of
        life at any time but moves the target only in OFFBOARD."""
        self.setpoint_times.append(self.t)
        if self.mode != Mode.OFFBOARD:
            return
        if pos is not None:
            self.target[0:3] = pos
        elif not self.velocity_only:
            self.target[0:3] = self.ref.pos[0:3]
        self.target_vel = vel
        self.velocity_only = pos is None
        if psi is not None:
            self.target[3] = psi

    def setpoints_fresh(self) -> bool:
        """Setpoints arrived at >= 2 Hz during the last second of simulated time."""
        while self.setpoint_times and self.setpoint_times[0] < self.t - SETPOINT_WINDOW_S:
            self.setpoint_times.popleft()
        return len(self.setpoint_times) >= OFFBOARD_MIN_RATE_HZ * SETPOINT_WINDOW_S

    def start_paper(self, scenario: scenarios.Scenario) -> None:
        """Section 4 live: armed, the fixed reference, the scenario's noise (from t = 10 s)."""
        self.paper = scenario
        self.armed = True
        self.mode = Mode.PAPER
        self.ref = smc.hold(np.array(scenario.ref_pos))

    # ----- one control period ---------------------------------------------------------------------
    def noise(self) -> sensors.NoiseModel:
        if self.paper is not None:
            return self.paper.noise
        return sensors.NoiseModel(self.p["noise_pos"], self.p["noise_ang"], self.p["noise_acc"], 0.0)

    def advance(self) -> loop.Sample:
        """Mode logic, then one period of the onboard loop."""
        if self.mode != Mode.PAPER:
            self._failsafes()
            self._progress()
            self.ref = self._reference()
        self.state, sample = loop.step(self.state, self.ref, self.p, self.noise(), self.rng, self.armed)
        self.last_sample = sample
        return sample

    def _failsafes(self) -> None:
        if self.mode == Mode.OFFBOARD and self.setpoint_times and \
                self.t - self.setpoint_times[-1] > self.p["of_loss_t"]:
            if int(self.p["obl_act"]) == 4:
                self.land()
                self.say(4, "Failsafe: offboard setpoints lost, landing")
            else:
                self._hold_here()
                self.mode = Mode.HOLD
                self.say(4, "Failsafe: offboard setpoints lost, holding")

    def _progress(self) -> None:
        est = self.estimate
        if self.mode == Mode.TAKEOFF and self.armed and abs(est[2] - self.target[2]) < ARRIVED_M:
            self.mode = Mode.HOLD
            self.say(6, "Takeoff complete, holding")
        elif self.mode == Mode.LAND:
            resting = est[2] < LANDED_ALT_M and abs(est[8]) < 0.2
            self.touchdown_s = self.touchdown_s + self.p["dt"] if resting else 0.0
            if self.touchdown_s >= TOUCHDOWN_HOLD_S:
                self.armed = False
                self.mode = Mode.READY
                self.say(6, "Landed, disarmed")
        elif self.mode == Mode.RETURN:
            self._return_leg(est)

    def _return_leg(self, est: np.ndarray) -> None:
        alt = max(self.p["rtl_alt"], est[2])
        legs = (np.array([est[0], est[1], alt]), np.array([0.0, 0.0, alt]))
        if self.return_leg == 0:
            self.target = np.append(legs[0], self.target[3])
            self.return_leg = 1
        elif self.return_leg == 1 and abs(est[2] - self.target[2]) < ARRIVED_M:
            self.target[0:2] = 0.0
            self.return_leg = 2
        elif self.return_leg == 2 and np.hypot(est[0], est[1]) < ARRIVED_M:
            self.land()

    def _reference(self) -> smc.Reference:
        """The reference for this period: the previous one moved toward the target, at most at
        the climb and cruise speeds (offboard position setpoints are tracked directly)."""
        T = self.p["dt"]
        if not self.armed:
            est = self.estimate
            return smc.hold(np.array([est[0], est[1], est[2], 0.0, 0.0, est[5]]))
        prev = self.ref.pos
        goal = np.array([self.target[0], self.target[1], self.target[2], 0.0, 0.0, self.target[3]])
        vel = np.zeros(6)
        if self.mode == Mode.OFFBOARD and self.target_vel is not None:
            vel[0:3] = self.target_vel
            if self.velocity_only:
                goal[0:3] = prev[0:3] + self.target_vel * T
                self.target[0:3] = goal[0:3]
        elif self.mode != Mode.OFFBOARD:
            step = goal[0:3] - prev[0:3]
            horiz = np.hypot(step[0], step[1])
            limit = CRUISE_SPEED_M_S * T
            if horiz > limit:
                step[0:2] *= limit / horiz
            step[2] = np.clip(step[2], -max(CLIMB_SPEED_M_S, self.p["land_speed"]) * T, CLIMB_SPEED_M_S * T)
            if self.mode == Mode.LAND:
                step[2] = max(step[2], -self.p["land_speed"] * T)
            goal[0:3] = prev[0:3] + step
            vel[0:3] = step / T
        return smc.Reference(goal, vel, np.zeros(6))

    def _hold_here(self) -> None:
        est = self.estimate
        self.target = np.array([est[0], est[1], max(est[2], 0.0), est[5]])
        self.target_vel = None
        self.velocity_only = False

    def _need_armed(self, what: str) -> None:
        if not self.armed:
            raise Refused(f"{what} denied: disarmed")
        if self.mode == Mode.PAPER:
            raise Refused(f"{what} denied: paper experiment running")
